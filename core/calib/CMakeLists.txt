# haustra::calib: checkerboard calibration (cv::fisheye Kannala-Brandt or pinhole) -> Camera.
add_library(haustra_calib calibrate.cc calibrate.h)
add_library(haustra::calib ALIAS haustra_calib)
haustra_target_defaults(haustra_calib)
target_link_libraries(haustra_calib PUBLIC haustra::common haustra::io opencv_calib3d
  PRIVATE opencv_imgcodecs opencv_imgproc absl::strings absl::str_format)
