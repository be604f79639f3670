# One test binary per stage, named after it; pipeline_test: motion, fusion and the assembled
# pipelines.
haustra_add_test(NAME lumen_test SOURCES lumen_test.cc LIBS haustra::pipeline)
haustra_add_test(NAME contours_test SOURCES contours_test.cc LIBS haustra::pipeline haustra::synth)
haustra_add_test(NAME depth_test SOURCES depth_test.cc LIBS haustra::pipeline)
haustra_add_test(NAME flow_test SOURCES flow_test.cc LIBS haustra::pipeline)
haustra_add_test(NAME registry_test SOURCES registry_test.cc LIBS haustra::pipeline)
haustra_add_test(NAME pipeline_test SOURCES pipeline_test.cc LIBS haustra::pipeline haustra::synth haustra::eval)
