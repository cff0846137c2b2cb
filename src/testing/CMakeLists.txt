# Test support shared by the layers' tests (headers), and the tests of that support.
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
