add_library(dgmap_filter particle_filter.cc matching_backend.cc slam_session.cc laser_odometry.cc between_updates.cc
  thread_pool.cc threads_backend.cc)
target_link_libraries(dgmap_filter PUBLIC dgmap_matching Threads::Threads PRIVATE dgmap_warnings)
target_link_libraries(dgmap_app_libraries INTERFACE dgmap_filter)
dgmap_test(filter_test
  SOURCES particle_filter_test.cc motion_model_test.cc slam_session_test.cc laser_odometry_test.cc
    thread_pool_test.cc
  LIBS dgmap_filter)
