# --- haustra_client_credentials (issue 5: TLS / mTLS / bearer token for clients) ------------
find_package(gRPC CONFIG REQUIRED)
add_library(haustra_client_credentials credentials.cc credentials.h credentials_flags.h)
add_library(haustra::client_credentials ALIAS haustra_client_credentials)
haustra_target_defaults(haustra_client_credentials)
target_include_directories(haustra_client_credentials PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(haustra_client_credentials
  PUBLIC gRPC::grpc++ absl::status absl::statusor absl::strings
  PRIVATE haustra::net)
# --- end haustra_client_credentials ---------------------------------------------------------

# --- haustra_results_writer: a session's results on disk (eval and replay share it) ----------
add_library(haustra_results_writer results_writer.cc results_writer.h)
add_library(haustra::results_writer ALIAS haustra_results_writer)
haustra_target_defaults(haustra_results_writer)
target_link_libraries(haustra_results_writer PUBLIC haustra::pipeline haustra::io
                      PRIVATE haustra::eval nlohmann_json::nlohmann_json haustra::proto_convert)
# --- end haustra_results_writer -------------------------------------------------------------

# --- haustra_net_client (issue 4: replay, bench, health over haustra.v1) ----------------------
add_library(haustra_net_client net_client.cc net_client.h net_commands.h net_replay.cc net_bench.cc)
add_library(haustra::net_client ALIAS haustra_net_client)
haustra_target_defaults(haustra_net_client)
target_link_libraries(haustra_net_client
  PUBLIC haustra::proto haustra::proto_convert haustra::client_credentials haustra::health_proto
  PRIVATE haustra::results_writer haustra::eval haustra::io haustra::synth opencv_videoio
          opencv_imgcodecs absl::strings absl::str_format)
add_subdirectory(python)
# --- end haustra_net_client -----------------------------------------------------------------

# The `haustra` CLI. Offline commands (synth, eval) use only core/; network commands use proto/.
add_executable(haustra
  main.cc
  synth_command.cc
  eval_command.cc
  replay_command.cc
  bench_command.cc
  health_command.cc
  calibrate_command.cc
)
haustra_target_defaults(haustra)
target_link_libraries(haustra PRIVATE haustra::core haustra::results_writer CLI11::CLI11
                      haustra::net_client)  # net_client: issue 4
