# Test support shared by the layers' tests (headers, and the fault-injection library), and the
# tests of that support.
# The fault-injection helper (network_namespaces.h): root only, skipped otherwise.
dgmap_test(testing_support_test SOURCES network_namespaces_test.cc LIBS Threads::Threads)

# Only in sanitizer builds (DGMAP_SANITIZE): a canary that proves the sanitizer reports errors.
if(DGMAP_SANITIZE STREQUAL "address")
  dgmap_test(sanitizer_canary_test SOURCES sanitizer_canary_test.cc LIBS Threads::Threads)
  target_compile_definitions(sanitizer_canary_test PRIVATE DGMAP_CANARY_ADDRESS)
elseif(DGMAP_SANITIZE STREQUAL "thread")
  dgmap_test(sanitizer_canary_test SOURCES sanitizer_canary_test.cc LIBS Threads::Threads)
  target_compile_definitions(sanitizer_canary_test PRIVATE DGMAP_CANARY_THREAD)
endif()

# Faults without root: a TCP relay that delays (D ± J), holds and cuts links; process faults.
add_library(dgmap_fault_injection STATIC tcp_relay.cc)
target_include_directories(dgmap_fault_injection PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(dgmap_fault_injection PUBLIC Threads::Threads PRIVATE dgmap_warnings)
dgmap_test(fault_injection_test SOURCES tcp_relay_test.cc LIBS dgmap_fault_injection)
