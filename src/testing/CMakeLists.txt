# Test support shared by the layers' tests (headers), and the tests of that support.
# The fault-injection helper (network_namespaces.h): root only, skipped otherwise.
dgmap_test(testing_support_test SOURCES network_namespaces_test.cc LIBS Threads::Threads)

