haustra_add_test(NAME eval_test SOURCES eval_test.cc
  LIBS haustra::eval haustra::io nlohmann_json::nlohmann_json)
