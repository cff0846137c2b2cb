// The CARMEN reader on arbitrary bytes (plain text or gzip): it reads them into a log whose frames
// are in stamp order with finite stamps, poses and layouts, or it throws an InputError that names
// the file. Each input is read twice: with the defaults, and with odometry from the ODOM lines
// (the last one at or before each scan) and PARAM lines ignored.

#include <cmath>
#include <string>

#include "fuzz/fuzz_target.h"
#include "fuzz/input_file.h"
#include "io/carmen_reader.h"

namespace {

bool Finite(const dgmap::geometry::Pose2& pose) {
  return std::isfinite(pose.x) && std::isfinite(pose.y) && std::isfinite(pose.theta);
}

void ReadOnce(const std::string& path, const dgmap::io::CarmenOptions& options) {
  try {
    const dgmap::io::Log log = dgmap::io::ReadCarmenLog(path, options);
    FUZZ_CHECK(!log.frames.empty());
    FUZZ_CHECK(log.logged_poses.empty() || log.logged_poses.size() == log.frames.size());
    for (std::size_t i = 0; i < log.frames.size(); ++i) {
      const dgmap::geometry::SensorFrame& frame = log.frames[i];
      FUZZ_CHECK(std::isfinite(frame.scan.stamp));
      FUZZ_CHECK(i == 0 || log.frames[i - 1].scan.stamp <= frame.scan.stamp);
      FUZZ_CHECK(Finite(frame.odometry));
      FUZZ_CHECK(Finite(frame.scan.mount));
      FUZZ_CHECK(std::isfinite(frame.scan.angle_min) && std::isfinite(frame.scan.angle_increment));
      FUZZ_CHECK(frame.scan.range_max > 0.0);
    }
    for (const dgmap::geometry::Pose2& pose : log.logged_poses) FUZZ_CHECK(Finite(pose));
    for (std::size_t i = 1; i < log.odometry.size(); ++i)
      FUZZ_CHECK(log.odometry[i - 1].stamp <= log.odometry[i].stamp);
  } catch (const dgmap::io::InputError& error) {
    // The documented failure: it must name the file.
    FUZZ_CHECK(std::string(error.what()).rfind(path, 0) == 0);
  }
}

}  // namespace

DGMAP_FUZZ_TARGET(carmen_reader) {
  const dgmap::fuzz::InputFile file(data, size);
  ReadOnce(file.path(), {});
  dgmap::io::CarmenOptions from_odom_lines;
  from_odom_lines.odometry_at_scan = dgmap::io::OdometryAtScan::kPrevious;
  from_odom_lines.use_params = false;
  ReadOnce(file.path(), from_odom_lines);
  return 0;
}
