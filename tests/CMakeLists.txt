find_package(GTest REQUIRED)
include(GoogleTest)

# Where the shared public data lives (tests skip with a message when it is absent).
set(HAUSTRA_SHARED_DATA_DIR "${PROJECT_SOURCE_DIR}/../shared/data" CACHE PATH "shared/data folder")

# haustra_add_test(NAME name SOURCES ... LIBS ...): one gtest binary per module (one source file per
# stage or format), registered with ctest.
function(haustra_add_test)
  cmake_parse_arguments(T "" "NAME" "SOURCES;LIBS" ${ARGN})
  add_executable(${T_NAME} ${T_SOURCES})
  haustra_target_defaults(${T_NAME})
  # Line tables only: a failing test's backtrace names its lines, at a fraction of the full debug
  # information's compile and link time.
  target_compile_options(${T_NAME} PRIVATE $<$<CONFIG:RelWithDebInfo>:-g1>)
  target_link_libraries(${T_NAME} PRIVATE ${T_LIBS} GTest::gtest GTest::gmock GTest::gtest_main)
  # A binary of several files (the core modules' tests, all on OpenCV and Eigen) parses the
  # headers every test includes once instead of once per file: the first such binary builds the
  # precompiled header and the others (same options and definitions) reuse it.
  list(LENGTH T_SOURCES n_sources)
  if(n_sources GREATER 1)
    get_property(pch_owner GLOBAL PROPERTY HAUSTRA_TEST_PCH_OWNER)
    if(pch_owner)
      target_precompile_headers(${T_NAME} REUSE_FROM ${pch_owner})
    else()
      target_precompile_headers(${T_NAME} PRIVATE <gtest/gtest.h> <gmock/gmock.h>
                                <opencv2/core.hpp> <Eigen/Core> <Eigen/Geometry> <string> <vector>)
      set_property(GLOBAL PROPERTY HAUSTRA_TEST_PCH_OWNER ${T_NAME})
    endif()
  endif()
  target_compile_definitions(${T_NAME} PRIVATE
    HAUSTRA_SHARED_DATA_DIR="${HAUSTRA_SHARED_DATA_DIR}"
    HAUSTRA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(${T_NAME} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

add_subdirectory(layering)
add_subdirectory(common)
add_subdirectory(io)
add_subdirectory(calib)
add_subdirectory(synth)
add_subdirectory(eval)
add_subdirectory(pipeline)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(bench)
add_subdirectory(deploy)
