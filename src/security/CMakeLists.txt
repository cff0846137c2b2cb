# (layer: security) CURVE keys on disk, the allow-list of peers' public keys, and the ZAP handler
# (RFC 27) that checks every peer of a CURVE server socket. The transport's link layer makes its
# sockets through it; `dgmap keygen` writes the keys. Depends on nothing of dgmap.
find_package(cppzmq REQUIRED)
find_package(spdlog REQUIRED)

add_library(dgmap_security curve_keys.cc link_security.cc peer_quota.cc zap_authenticator.cc)
target_link_libraries(dgmap_security
  PUBLIC cppzmq Threads::Threads
  PRIVATE spdlog::spdlog dgmap_warnings)
target_link_libraries(dgmap_app_libraries INTERFACE dgmap_security)

dgmap_test(security_test SOURCES curve_keys_test.cc link_security_test.cc peer_quota_test.cc
  zap_authenticator_test.cc
  LIBS dgmap_security spdlog::spdlog)
