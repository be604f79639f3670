# One reader / writer pair per file format; sequence.h holds the value types they share.
add_library(haustra_io
  files.cc
  camera_yaml.cc
  light_yaml.cc
  tum.cc
  folds_json.cc
  lumen_csv.cc
  sequence_reader.cc
  sequence_writer.cc
)
add_library(haustra::io ALIAS haustra_io)
haustra_target_defaults(haustra_io)
haustra_core_precompiled_headers(haustra_io)
target_link_libraries(haustra_io PUBLIC haustra::common opencv_imgcodecs
  PRIVATE nlohmann_json::nlohmann_json absl::str_format absl::strings)
