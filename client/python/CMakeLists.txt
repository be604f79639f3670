# Python SDK: stubs generated from proto/haustra/v1/haustra.proto at build time into
# ${CMAKE_BINARY_DIR}/python (never committed) with the system protoc and grpc_python_plugin
# (Debian's grpc_tools bundles protoc 3.5, which rejects proto3 `optional`).
find_program(HAUSTRA_GRPC_PYTHON_PLUGIN grpc_python_plugin)
set(HAUSTRA_PYTHON_OUT ${CMAKE_BINARY_DIR}/python CACHE INTERNAL "generated Python SDK stubs")
if(HAUSTRA_GRPC_PYTHON_PLUGIN)
  set(_py_out ${HAUSTRA_PYTHON_OUT}/haustra/v1/haustra_pb2.py ${HAUSTRA_PYTHON_OUT}/haustra/v1/haustra_pb2_grpc.py)
  add_custom_command(
    OUTPUT ${_py_out}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${HAUSTRA_PYTHON_OUT}
    COMMAND protobuf::protoc -I ${HAUSTRA_PROTO_DIR} --python_out=${HAUSTRA_PYTHON_OUT}
            --grpc_out=${HAUSTRA_PYTHON_OUT} --plugin=protoc-gen-grpc=${HAUSTRA_GRPC_PYTHON_PLUGIN}
            ${HAUSTRA_PROTO_FILE}
    DEPENDS ${HAUSTRA_PROTO_FILE}
    COMMENT "Generating the Python SDK stubs for haustra.v1")
  add_custom_target(haustra_python_sdk ALL DEPENDS ${_py_out})
else()
  message(STATUS "grpc_python_plugin not found: no Python SDK stubs")
endif()
