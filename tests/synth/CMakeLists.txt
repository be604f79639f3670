haustra_add_test(NAME synth_test SOURCES synth_test.cc
  LIBS haustra::synth haustra::io haustra::eval opencv_imgproc)
