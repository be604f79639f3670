# Fails if anything under core/ includes gRPC or protobuf headers.
add_test(NAME layering.core_has_no_grpc_or_protobuf
  COMMAND ${CMAKE_COMMAND} -DCORE_DIR=${PROJECT_SOURCE_DIR}/core -P ${CMAKE_CURRENT_SOURCE_DIR}/check_core_layering.cmake)
