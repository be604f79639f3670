add_library(haustra_common
  camera.cc
  geometry.cc
  heap.cc
  light.cc
  statistics.cc
  travel.cc
)
add_library(haustra::common ALIAS haustra_common)
haustra_target_defaults(haustra_common)
haustra_core_precompiled_headers(haustra_common)
target_include_directories(haustra_common PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(haustra_common SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(haustra_common PUBLIC
  opencv_core opencv_imgproc opencv_calib3d
  Eigen3::Eigen
  absl::status absl::statusor absl::strings)
