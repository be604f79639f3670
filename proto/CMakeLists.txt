# haustra.v1: the service definition (haustra::proto, generated C++ only) and the one place
# where proto messages meet core types (haustra::proto_convert).
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)

set(HAUSTRA_PROTO_FILE ${CMAKE_CURRENT_SOURCE_DIR}/haustra/v1/haustra.proto)
set(HAUSTRA_PROTO_FILE ${HAUSTRA_PROTO_FILE} PARENT_SCOPE)
set(HAUSTRA_PROTO_DIR ${CMAKE_CURRENT_SOURCE_DIR} PARENT_SCOPE)

add_library(haustra_proto ${HAUSTRA_PROTO_FILE})
add_library(haustra::proto ALIAS haustra_proto)
target_compile_features(haustra_proto PUBLIC cxx_std_20)
file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/haustra/v1)
protobuf_generate(TARGET haustra_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET haustra_proto LANGUAGE grpc
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR}
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>")
# Generated code: include as "haustra/v1/haustra.pb.h"; no warnings of ours applied to it.
target_include_directories(haustra_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(haustra_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# proto <-> core conversion.
add_library(haustra_proto_convert convert/convert.cc convert/convert.h)
add_library(haustra::proto_convert ALIAS haustra_proto_convert)
haustra_target_defaults(haustra_proto_convert)
target_link_libraries(haustra_proto_convert
  PUBLIC haustra::proto haustra::common haustra::pipeline
  PRIVATE opencv_imgcodecs absl::strings)

# gRPC's own health service (grpc.health.v1) for clients: `haustra health` and the tests.
# libgrpc++ implements the server side without protobuf classes, so these do not clash.
set(HAUSTRA_HEALTH_PROTO_DIR /usr/share/grpc-proto CACHE PATH
    "folder holding grpc/health/v1/health.proto (Debian package grpc-proto)")
set(_health_out ${CMAKE_CURRENT_BINARY_DIR}/health_gen)
set(_health_srcs ${_health_out}/grpc/health/v1/health.pb.cc ${_health_out}/grpc/health/v1/health.grpc.pb.cc)
set(_health_hdrs ${_health_out}/grpc/health/v1/health.pb.h ${_health_out}/grpc/health/v1/health.grpc.pb.h)
add_custom_command(
  OUTPUT ${_health_srcs} ${_health_hdrs}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${_health_out}
  COMMAND protobuf::protoc -I ${HAUSTRA_HEALTH_PROTO_DIR} --cpp_out=${_health_out} --grpc_out=${_health_out}
          --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
          ${HAUSTRA_HEALTH_PROTO_DIR}/grpc/health/v1/health.proto
  DEPENDS ${HAUSTRA_HEALTH_PROTO_DIR}/grpc/health/v1/health.proto
  COMMENT "Generating C++ for grpc.health.v1")
add_library(haustra_health_proto ${_health_srcs} ${_health_hdrs})
add_library(haustra::health_proto ALIAS haustra_health_proto)
target_compile_features(haustra_health_proto PUBLIC cxx_std_20)
target_include_directories(haustra_health_proto SYSTEM PUBLIC ${_health_out})
target_link_libraries(haustra_health_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
