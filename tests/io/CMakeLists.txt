# One test file per core/io format, one binary for the module; io_test_util.h holds their shared
# helpers.
haustra_add_test(NAME io_test
  SOURCES camera_yaml_test.cc light_yaml_test.cc tum_test.cc folds_json_test.cc lumen_csv_test.cc
          sequence_test.cc
  LIBS haustra::io opencv_imgcodecs opencv_imgproc)
