# (layer: transport) The wire format (Protocol Buffers + zstd), ZeroMQ sockets, the worker server
# and the distributed matching back ends, Stateless and Stateful.
# Depends on filter (the MatchingBackend interface and ProcessParticle) and below.
find_package(Protobuf REQUIRED)
find_package(cppzmq REQUIRED)
find_package(zstd REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json REQUIRED)

# Generated code is compiled without our -Werror and its headers are system headers for us; it
# is included as "transport/wire.pb.h".
set(DGMAP_PROTO_OUT ${PROJECT_BINARY_DIR}/generated/transport)
file(MAKE_DIRECTORY ${DGMAP_PROTO_OUT})
add_library(dgmap_wire_proto STATIC)
protobuf_generate(TARGET dgmap_wire_proto LANGUAGE cpp
  PROTOS ${CMAKE_CURRENT_SOURCE_DIR}/wire.proto
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${DGMAP_PROTO_OUT})
target_include_directories(dgmap_wire_proto SYSTEM PUBLIC ${PROJECT_BINARY_DIR}/generated)
target_link_libraries(dgmap_wire_proto PUBLIC protobuf::libprotobuf)

add_library(dgmap_transport
  accounting.cc
  codec.cc
  link.cc
  patch_sync.cc
  stateful.cc
  stateful_backend.cc
  stateless.cc
  stateless_backend.cc
  validate.cc
  worker_server.cc
  worker_session.cc)
target_link_libraries(dgmap_transport
  PUBLIC dgmap_filter dgmap_wire_proto dgmap_security dgmap_realtime cppzmq nlohmann_json::nlohmann_json
    Threads::Threads
  PRIVATE zstd::libzstd_shared spdlog::spdlog dgmap_warnings)
target_link_libraries(dgmap_app_libraries INTERFACE dgmap_transport)

# The shared back-end suite and the robustness tests start real `dgmap worker` processes.
dgmap_test(transport_test
  SOURCES backend_suite_test.cc budget_test.cc cli_test.cc codec_test.cc patch_sync_test.cc
    fault_test.cc flood_test.cc robustness_test.cc secure_test.cc stateful_test.cc stateless_test.cc
    worker_session_test.cc
  LIBS dgmap_transport dgmap_worker_process dgmap_io dgmap_fault_injection spdlog::spdlog)
add_dependencies(transport_test dgmap)
