add_library(haustra_pipeline
  reconstructor.cc
  lumen.cc
  contours.cc
  depth.cc
  flow.cc
  registry.cc
  motion.cc
  tracks.cc
  bam.cc
  single_frame.cc
)
add_library(haustra::pipeline ALIAS haustra_pipeline)
haustra_target_defaults(haustra_pipeline)
target_link_libraries(haustra_pipeline PUBLIC haustra::core opencv_video opencv_optflow)
