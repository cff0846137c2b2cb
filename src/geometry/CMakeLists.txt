add_library(dgmap_geometry INTERFACE)
target_include_directories(dgmap_geometry INTERFACE ${PROJECT_SOURCE_DIR}/src)
dgmap_test(geometry_test SOURCES pose_test.cc LIBS dgmap_geometry)
