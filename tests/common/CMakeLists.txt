haustra_add_test(NAME common_test SOURCES camera_test.cc geometry_test.cc heap_test.cc travel_test.cc LIBS haustra::common opencv_calib3d)
