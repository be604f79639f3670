# The pipeline: value types and the Reconstructor interface, the per-frame stages (lumen,
# contours, depth), flow, registry, motion (3D-3D registration, epipolar), fusion, feature
# tracks, and the pipelines built on them (bam, single-frame).
add_library(haustra_pipeline
  reconstructor.cc
  types.cc
  lumen.cc
  contours.cc
  depth.cc
  frame_stages.cc
  flow.cc
  flow_field.cc
  registry.cc
  registration.cc
  epipolar.cc
  fusion.cc
  pose_smoother.cc
  tracks.cc
  bam.cc
  single_frame.cc
  pipelines.cc
)
add_library(haustra::pipeline ALIAS haustra_pipeline)
haustra_target_defaults(haustra_pipeline)
haustra_core_precompiled_headers(haustra_pipeline)
target_link_libraries(haustra_pipeline PUBLIC haustra::common opencv_video opencv_optflow)
