# The reconstruction service with a fake pipeline: every RPC and error, in-process and loopback.
haustra_add_test(NAME server_test SOURCES server_test.cc
  LIBS haustra::server haustra::health_proto opencv_imgcodecs opencv_imgproc)
# The warm-up before the server listens, with a recording pipeline and the real one.
haustra_add_test(NAME warm_up_test SOURCES warm_up_test.cc LIBS haustra::server haustra::pipeline)

# --- security_test (issue 5): TLS / mTLS / tokens over real loopback servers; needs openssl ---
haustra_add_test(NAME security_test SOURCES security_test.cc
                 LIBS haustra::security haustra::client_credentials)
# The real binaries over (mutual) TLS: haustra-server + `haustra health`.
if(TARGET haustra-server AND TARGET haustra)
  add_test(NAME tls_cli_test
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tls_cli_test.sh
                   $<TARGET_FILE:haustra-server> $<TARGET_FILE:haustra>)
  set_tests_properties(tls_cli_test PROPERTIES TIMEOUT 300)
endif()
# --- end security_test ---
