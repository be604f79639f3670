# One test file per core/io format; io_test_util.h holds their shared helpers.
haustra_add_test(NAME camera_yaml_test SOURCES camera_yaml_test.cc LIBS haustra::io opencv_imgproc)
haustra_add_test(NAME light_yaml_test SOURCES light_yaml_test.cc LIBS haustra::io opencv_imgproc)
haustra_add_test(NAME tum_test SOURCES tum_test.cc LIBS haustra::io opencv_imgproc)
haustra_add_test(NAME folds_json_test SOURCES folds_json_test.cc LIBS haustra::io opencv_imgproc)
haustra_add_test(NAME sequence_test SOURCES sequence_test.cc
  LIBS haustra::io opencv_imgcodecs opencv_imgproc)
