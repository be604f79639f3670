# core/: the algorithm. No gRPC, no protobuf, no sockets (checked by tests/layering).
add_subdirectory(common)
add_subdirectory(io)
add_subdirectory(calib)
add_subdirectory(synth)
add_subdirectory(eval)
add_subdirectory(pipeline)

# haustra::core: the whole core as one target (every module above), for its users outside core/.
add_library(haustra_core INTERFACE)
add_library(haustra::core ALIAS haustra_core)
target_link_libraries(haustra_core INTERFACE
  haustra::common haustra::io haustra::calib haustra::synth haustra::eval haustra::pipeline)
