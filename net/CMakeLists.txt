# Address rules shared by server/ and client/ (no gRPC here; core/ does not use it).
add_library(haustra_net address.cc address.h)
add_library(haustra::net ALIAS haustra_net)
haustra_target_defaults(haustra_net)
target_include_directories(haustra_net PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(haustra_net PUBLIC absl::strings)
