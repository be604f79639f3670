# One test file per stage or pipeline, named after it; one binary for the module.
haustra_add_test(NAME pipeline_test
  SOURCES
    lumen_test.cc contours_test.cc depth_test.cc flow_test.cc registry_test.cc
    registration_test.cc epipolar_test.cc tracks_test.cc fusion_test.cc
    pipelines_test.cc bam_test.cc single_frame_test.cc shared_sets_test.cc
  LIBS haustra::pipeline haustra::synth haustra::eval)
