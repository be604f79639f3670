# core/: the algorithm. No gRPC, no protobuf, no sockets (checked by tests/layering).
add_subdirectory(common)
add_subdirectory(io)
add_subdirectory(calib)
add_subdirectory(synth)
add_subdirectory(eval)
add_subdirectory(pipeline)
