# Image stages (lumen, fold contours): image_stages_test. Geometric stages (depth, flow,
# registry, motion) and the assembled pipelines: pipeline_test.
haustra_add_test(NAME image_stages_test SOURCES image_stages_test.cc LIBS haustra::pipeline haustra::synth)
haustra_add_test(NAME pipeline_test SOURCES pipeline_test.cc LIBS haustra::pipeline haustra::synth haustra::eval)
