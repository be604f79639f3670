# Benchmarks and development tools (built as targets, not run by ctest).
# bam_tune: accuracy loop over rendered phantom sequences (see its header comment).
add_executable(bam_tune bam_tune.cc)
haustra_target_defaults(bam_tune)
target_link_libraries(bam_tune PRIVATE haustra::pipeline haustra::synth haustra::io haustra::eval
                      haustra::results_writer opencv_imgcodecs absl::strings absl::str_format)

# pipeline_bench: Google Benchmark of the stages and whole frames (a build target; run by hand).
find_package(benchmark REQUIRED)
add_executable(pipeline_bench pipeline_bench.cc)
haustra_target_defaults(pipeline_bench)
target_link_libraries(pipeline_bench PRIVATE haustra::pipeline haustra::synth benchmark::benchmark)

# flow_probe: the dense flow's epipolar error against the true poses (see its header comment).
add_executable(flow_probe flow_probe.cc)
haustra_target_defaults(flow_probe)
target_link_libraries(flow_probe PRIVATE haustra::pipeline haustra::io absl::strings)

# lumen_probe: the lumen stage's choice and its score's terms on every frame (see its header).
add_executable(lumen_probe lumen_probe.cc)
haustra_target_defaults(lumen_probe)
target_link_libraries(lumen_probe PRIVATE haustra::pipeline haustra::io)

# model_bench: the session model's cost over long sessions (FoldMap, GetModel's chunks).
add_executable(model_bench model_bench.cc)
haustra_target_defaults(model_bench)
target_link_libraries(model_bench PRIVATE haustra::pipeline haustra::proto_convert benchmark::benchmark)
