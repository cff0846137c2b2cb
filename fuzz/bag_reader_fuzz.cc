// The bag reader on arbitrary bytes: CheckBagStructure walks the records rosbag_storage will walk,
// then rosbag_storage and our reader turn them into a log. Either that log has frames in stamp
// order with finite values, or the reader throws an InputError naming the file; a read past a
// buffer in rosbag_storage (not instrumented) shows as a crash. The seeds are bags of format 2.0
// (uncompressed, bz2, lz4), so the mutations start inside the structure that matters.

#include <cmath>
#include <string>

#include "fuzz/fuzz_target.h"
#include "fuzz/input_file.h"
#include "io/bag_reader.h"

DGMAP_FUZZ_TARGET(bag_reader) {
  const dgmap::fuzz::InputFile file(data, size);
  const std::string path = file.path();
  try {
    const dgmap::io::Log log = dgmap::io::ReadBag(path);
    for (std::size_t i = 0; i < log.frames.size(); ++i) {
      const dgmap::geometry::SensorFrame& frame = log.frames[i];
      FUZZ_CHECK(std::isfinite(frame.scan.stamp));
      FUZZ_CHECK(i == 0 || log.frames[i - 1].scan.stamp <= frame.scan.stamp);
      FUZZ_CHECK(std::isfinite(frame.odometry.x) && std::isfinite(frame.odometry.y) &&
                 std::isfinite(frame.odometry.theta));
    }
  } catch (const dgmap::io::InputError& error) {
    FUZZ_CHECK(std::string(error.what()).find(path) != std::string::npos);
  }
  return 0;
}
