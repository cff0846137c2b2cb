add_library(dgmap_grid occupancy_grid.cc)
target_link_libraries(dgmap_grid PUBLIC dgmap_geometry PRIVATE dgmap_warnings)
dgmap_test(grid_test SOURCES occupancy_grid_test.cc LIBS dgmap_grid)
