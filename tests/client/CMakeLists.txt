# End-to-end tests of the binaries on loopback (Debian's python3 with python3-grpcio).
foreach(case sdk replay reconnect restart keepalive capacity reflection bench)
  add_test(NAME client.cli_${case}
    COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.py --case ${case}
            --server $<TARGET_FILE:haustra-server> --haustra $<TARGET_FILE:haustra>
            --stubs ${HAUSTRA_PYTHON_OUT} --sdk ${PROJECT_SOURCE_DIR}/client/python)
  set_tests_properties(client.cli_${case} PROPERTIES TIMEOUT 900)
endforeach()

# --- sdk_tls_test (issue 5): the Python SDK over TLS / mTLS / tokens against haustra-server ---
add_test(NAME client.sdk_tls
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/sdk_tls_test.py
          --server $<TARGET_FILE:haustra-server> --haustra $<TARGET_FILE:haustra>
          --stubs ${HAUSTRA_PYTHON_OUT} --sdk ${PROJECT_SOURCE_DIR}/client/python
          --certs ${PROJECT_SOURCE_DIR}/tests/server/make_test_certs.sh)
set_tests_properties(client.sdk_tls PROPERTIES TIMEOUT 600)
# --- end sdk_tls_test ---
