add_library(haustra_eval metrics.cc)
add_library(haustra::eval ALIAS haustra_eval)
haustra_target_defaults(haustra_eval)
target_link_libraries(haustra_eval PUBLIC haustra::core haustra::io PRIVATE nlohmann_json::nlohmann_json)
