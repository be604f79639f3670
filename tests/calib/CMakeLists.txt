haustra_add_test(NAME calib_test SOURCES calib_test.cc LIBS haustra::calib haustra::io opencv_imgcodecs opencv_calib3d)
