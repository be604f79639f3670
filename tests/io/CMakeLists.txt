haustra_add_test(NAME io_test SOURCES io_test.cc LIBS haustra::io opencv_imgcodecs opencv_imgproc)
