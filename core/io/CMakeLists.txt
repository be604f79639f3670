add_library(haustra_io sequence.cc)
add_library(haustra::io ALIAS haustra_io)
haustra_target_defaults(haustra_io)
target_link_libraries(haustra_io PUBLIC haustra::core opencv_imgcodecs
  PRIVATE nlohmann_json::nlohmann_json absl::str_format absl::strings)
