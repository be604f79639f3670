# deploy/ checks (issue 5). No Docker engine or cluster is needed: the Dockerfile, compose file
# and Kubernetes manifests are checked statically, install.sh against stand-in apt/dpkg tools,
# and the runtime package list against the libraries the built binaries really load.
find_program(HAUSTRA_SYSTEM_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)  # Debian's, with python3-yaml
if(NOT HAUSTRA_SYSTEM_PYTHON3)
  message(FATAL_ERROR "tests/deploy needs Debian's /usr/bin/python3 (deploy/install.sh installs it)")
endif()

foreach(part DockerfileTest ComposeTest KubernetesTest)
  add_test(NAME deploy_${part}
           COMMAND ${HAUSTRA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/check_deploy.py
                   ${PROJECT_SOURCE_DIR}/deploy ${part})
endforeach()

add_test(NAME deploy_install_script
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_script_test.sh
                 ${PROJECT_SOURCE_DIR}/deploy/install.sh)

# Every shared library of the shipped binaries must come with `install.sh --runtime`.
set(_haustra_runtime_binaries)
foreach(target haustra haustra-server)
  if(TARGET ${target})
    list(APPEND _haustra_runtime_binaries $<TARGET_FILE:${target}>)
  endif()
endforeach()
if(TARGET security_test)  # links gRPC + TLS like the server; present even before the server is
  list(APPEND _haustra_runtime_binaries $<TARGET_FILE:security_test>)
endif()
if(_haustra_runtime_binaries)
  add_test(NAME deploy_runtime_libraries
           COMMAND ${HAUSTRA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/check_runtime_libs.py
                   ${PROJECT_SOURCE_DIR}/deploy/install.sh ${_haustra_runtime_binaries})
endif()

# The check above on a made-up machine (stand-in ldd / dpkg / update-alternatives): a library
# that several packages provide (liblapack.so.3 from libatlas3-base through alternatives) is
# satisfied by any provider the runtime list brings; a package outside it still fails.
add_test(NAME deploy_runtime_libraries_providers
         COMMAND ${HAUSTRA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/runtime_libs_test.py
                 ${CMAKE_CURRENT_SOURCE_DIR}/check_runtime_libs.py)
