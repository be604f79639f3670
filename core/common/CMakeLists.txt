add_library(haustra_core
  camera.cc
  geometry.cc
  statistics.cc
)
add_library(haustra::core ALIAS haustra_core)
haustra_target_defaults(haustra_core)
haustra_core_precompiled_headers(haustra_core)
target_include_directories(haustra_core PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(haustra_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(haustra_core PUBLIC
  opencv_core opencv_imgproc opencv_calib3d
  Eigen3::Eigen
  absl::status absl::statusor absl::strings)
