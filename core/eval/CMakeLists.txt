add_library(haustra_eval frame_records.cc metrics.cc report.cc)
add_library(haustra::eval ALIAS haustra_eval)
haustra_target_defaults(haustra_eval)
haustra_core_precompiled_headers(haustra_eval)
target_link_libraries(haustra_eval PUBLIC haustra::common haustra::io
  PRIVATE nlohmann_json::nlohmann_json absl::str_format absl::strings)
