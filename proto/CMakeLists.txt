# The public API (foresight/v1) and the vendored google.rpc error types, compiled to C++ with
# Debian's protoc and grpc_cpp_plugin. This file sits at the proto root on purpose:
# protobuf_generate (CMake's FindProtobuf) passes -I ${CMAKE_CURRENT_SOURCE_DIR}, so the import
# paths and the generated include paths are "foresight/v1/....pb.h".
set(FORESIGHT_PROTOS
  foresight/v1/geometry.proto
  foresight/v1/model_service.proto
  foresight/v1/planning_service.proto
  google/rpc/status.proto
  google/rpc/error_details.proto
)

# grpc.health.v1 for the health probe and the tests' clients (the server's own health service is
# built into grpc++). Debian ships the .proto in grpc-proto.
find_path(FORESIGHT_GRPC_PROTO_DIR grpc/health/v1/health.proto
  PATHS /usr/share/grpc-proto
  DOC "Directory holding grpc/health/v1/health.proto (Debian package grpc-proto)")
if(NOT FORESIGHT_GRPC_PROTO_DIR)
  message(FATAL_ERROR "grpc/health/v1/health.proto not found: install Debian's grpc-proto "
                      "or set FORESIGHT_GRPC_PROTO_DIR")
endif()
set(_health_proto ${FORESIGHT_GRPC_PROTO_DIR}/grpc/health/v1/health.proto)
set(_health_out ${CMAKE_CURRENT_BINARY_DIR}/grpc/health/v1)
set(_health_generated
  ${_health_out}/health.pb.h ${_health_out}/health.pb.cc
  ${_health_out}/health.grpc.pb.h ${_health_out}/health.grpc.pb.cc)
add_custom_command(
  OUTPUT ${_health_generated}
  COMMAND protobuf::protoc
  ARGS --cpp_out ${CMAKE_CURRENT_BINARY_DIR} --grpc_out ${CMAKE_CURRENT_BINARY_DIR}
       --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
       -I ${FORESIGHT_GRPC_PROTO_DIR} ${_health_proto}
  DEPENDS ${_health_proto} protobuf::protoc gRPC::grpc_cpp_plugin
  COMMENT "Generating C++ for grpc/health/v1/health.proto"
  VERBATIM)

add_library(foresight_proto STATIC ${FORESIGHT_PROTOS} ${_health_generated})
add_library(foresight::proto ALIAS foresight_proto)
target_link_libraries(foresight_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
# SYSTEM: warnings in generated headers are not ours to fix.
target_include_directories(foresight_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
# Generated sources are not held to the project's warning flags.
target_compile_options(foresight_proto PRIVATE -w)
set_target_properties(foresight_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)
protobuf_generate(TARGET foresight_proto LANGUAGE cpp)
protobuf_generate(TARGET foresight_proto LANGUAGE grpc
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>")

# Python stubs for client/python (Debian's protoc + grpc_python_plugin, not python3-grpc-tools,
# whose bundled protoc is from 2018). Generated into the build tree only, never committed:
#   ${FORESIGHT_PYTHON_STUB_DIR}/foresight/v1/*_pb2{,_grpc}.py
#   ${FORESIGHT_PYTHON_STUB_DIR}/google/rpc/*_pb2.py
#   ${FORESIGHT_PYTHON_STUB_DIR}/grpc_health/v1/health_pb2{,_grpc}.py
#   ${FORESIGHT_PYTHON_STUB_DIR}/grpc_reflection/v1alpha/reflection_pb2{,_grpc}.py
# Health goes under grpc_health/ (as PyPI's grpcio-health-checking does): a generated grpc/
# package would shadow the installed grpc module. Its wire names stay grpc.health.v1.
find_program(FORESIGHT_GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(FORESIGHT_GRPC_PYTHON_PLUGIN)
  set(FORESIGHT_PYTHON_STUB_DIR ${PROJECT_BINARY_DIR}/python CACHE INTERNAL
      "Where the generated Python stubs go")
  set(_py_out ${FORESIGHT_PYTHON_STUB_DIR})
  set(_py_grpc_root ${CMAKE_CURRENT_BINARY_DIR}/python_grpc_protos)
  configure_file(${_health_proto} ${_py_grpc_root}/grpc_health/v1/health.proto COPYONLY)
  # Reflection, for tests that check the server lists its services (same naming as PyPI's
  # grpcio-reflection).
  set(_reflection_proto ${FORESIGHT_GRPC_PROTO_DIR}/grpc/reflection/v1alpha/reflection.proto)
  configure_file(${_reflection_proto}
                 ${_py_grpc_root}/grpc_reflection/v1alpha/reflection.proto COPYONLY)
  set(_py_generated)
  set(_py_inputs)
  foreach(_proto ${FORESIGHT_PROTOS})
    string(REGEX REPLACE "\\.proto$" "" _stem ${_proto})
    list(APPEND _py_generated ${_py_out}/${_stem}_pb2.py)
    if(_proto MATCHES "_service\\.proto$")
      list(APPEND _py_generated ${_py_out}/${_stem}_pb2_grpc.py)
    endif()
    list(APPEND _py_inputs ${CMAKE_CURRENT_SOURCE_DIR}/${_proto})
  endforeach()
  list(APPEND _py_generated
    ${_py_out}/grpc_health/v1/health_pb2.py ${_py_out}/grpc_health/v1/health_pb2_grpc.py
    ${_py_out}/grpc_reflection/v1alpha/reflection_pb2.py
    ${_py_out}/grpc_reflection/v1alpha/reflection_pb2_grpc.py)
  add_custom_command(
    OUTPUT ${_py_generated}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${_py_out}
    COMMAND protobuf::protoc
      --python_out ${_py_out} --grpc_python_out ${_py_out}
      --plugin=protoc-gen-grpc_python=${FORESIGHT_GRPC_PYTHON_PLUGIN}
      -I ${CMAKE_CURRENT_SOURCE_DIR} ${_py_inputs}
    COMMAND protobuf::protoc
      --python_out ${_py_out} --grpc_python_out ${_py_out}
      --plugin=protoc-gen-grpc_python=${FORESIGHT_GRPC_PYTHON_PLUGIN}
      -I ${_py_grpc_root} ${_py_grpc_root}/grpc_health/v1/health.proto
         ${_py_grpc_root}/grpc_reflection/v1alpha/reflection.proto
    DEPENDS ${_py_inputs} ${_py_grpc_root}/grpc_health/v1/health.proto
            ${_py_grpc_root}/grpc_reflection/v1alpha/reflection.proto protobuf::protoc
    COMMENT "Generating Python stubs into ${_py_out}"
    VERBATIM)
  add_custom_target(foresight_python_stubs ALL DEPENDS ${_py_generated})
else()
  message(STATUS "grpc_python_plugin not found (Debian protobuf-compiler-grpc): no Python stubs")
endif()
