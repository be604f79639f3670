cmake_minimum_required(VERSION 3.25)
project(haustra VERSION 0.1.0 LANGUAGES CXX)

# Everything comes from Debian 12 packages (see deploy/install.sh).
option(HAUSTRA_BUILD_TESTS "Build the unit tests and benchmarks" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

# Debug sections compressed (zlib) in every build type that has them: the build tree takes about
# a third of the disk, which matters on CI hosts with little free space; gdb reads them as before.
foreach(config DEBUG RELWITHDEBINFO)
  string(APPEND CMAKE_CXX_FLAGS_${config} " -gz")
  string(APPEND CMAKE_EXE_LINKER_FLAGS_${config} " -gz")
  string(APPEND CMAKE_SHARED_LINKER_FLAGS_${config} " -gz")
endforeach()

find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc imgcodecs video videoio calib3d optflow)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(absl CONFIG REQUIRED)
find_package(nlohmann_json 3.11 CONFIG REQUIRED)
find_package(CLI11 CONFIG REQUIRED)

# Per-target defaults: C++20 and warnings. Applied to each of our targets, never globally.
function(haustra_target_defaults target)
  target_compile_features(${target} PUBLIC cxx_std_20)
  set_target_properties(${target} PROPERTIES CXX_EXTENSIONS OFF)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wno-unused-parameter)
endfunction()

# The core's libraries (several files each, all on OpenCV, Eigen and Abseil's status types)
# parse those headers once: haustra_common builds the precompiled header and the others, with the
# same compile options, reuse it (one PCH of ~190 MB with debug information instead of five).
function(haustra_core_precompiled_headers target)
  if(target STREQUAL "haustra_common")
    target_precompile_headers(${target} PRIVATE <opencv2/core.hpp> <opencv2/imgproc.hpp>
                              <Eigen/Core> <Eigen/Geometry> <string> <vector>
                              <absl/status/statusor.h>)
  else()
    target_precompile_headers(${target} REUSE_FROM haustra_common)
  endif()
endfunction()

# Eigen and OpenCV as SYSTEM includes: GCC 12 false positives inside Eigen::umeyama.
set_target_properties(Eigen3::Eigen PROPERTIES SYSTEM TRUE)

add_subdirectory(core)
add_subdirectory(net)
add_subdirectory(proto)
add_subdirectory(server)
add_subdirectory(client)

if(HAUSTRA_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
