# The `haustra` CLI. Offline commands (synth, eval) use only core/; network commands use proto/.
add_executable(haustra
  main.cc
  synth_command.cc
  eval_command.cc
  replay_command.cc
  bench_command.cc
  health_command.cc
)
haustra_target_defaults(haustra)
target_link_libraries(haustra PRIVATE haustra::core haustra::io haustra::synth haustra::eval
                      haustra::pipeline CLI11::CLI11)
