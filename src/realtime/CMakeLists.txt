# (layer: realtime) What a sensor-driven front end needs besides the filter: the bounded scan queue
# of the ROS node and of `dgmap run --realtime`, and the background jobs of the distributed main
# robot. Header-only and C++17, since the ROS glue (C++17) includes it.
add_library(dgmap_realtime INTERFACE)
target_link_libraries(dgmap_realtime INTERFACE Threads::Threads)
target_link_libraries(dgmap_app_libraries INTERFACE dgmap_realtime)
dgmap_test(realtime_test SOURCES scan_queue_test.cc background_jobs_test.cc LIBS dgmap_realtime)
# Compiled as the ROS glue compiles it, so that the header stays C++17.
set_target_properties(realtime_test PROPERTIES CXX_STANDARD 17)
