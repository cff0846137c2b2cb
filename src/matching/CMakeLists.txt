add_library(dgmap_matching scan_matcher.cc)
target_link_libraries(dgmap_matching PUBLIC dgmap_grid PRIVATE dgmap_warnings)
dgmap_test(matching_test SOURCES scan_matcher_test.cc LIBS dgmap_matching)
