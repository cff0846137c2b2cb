#pragma once
// What a reader noticed but did not treat as an error, so a caller can log it or assert on it.

#include <cstddef>
#include <map>
#include <string>
#include <vector>

namespace dgmap::io {

struct ReadReport {
  // Messages not turned into frames or odometry, with counts: by CARMEN message type ("TRUEPOS",
  // "RAWLASER1 (not selected)", "PARAM robot_use_sonar") or by bag topic ("/imu
  // (sensor_msgs/Imu)").
  std::map<std::string, std::size_t> skipped;
  std::size_t comment_lines = 0;
  // Scans whose stamp lies before the first or after the last odometry sample: they got the
  // nearest sample's pose instead of an interpolated one.
  std::size_t odometry_clamped = 0;
  // Scans or odometry samples that were out of stamp order in the file (they were sorted).
  std::size_t reordered = 0;
  // Choices made on the caller's behalf, in plain words (applied PARAM lines, the mount used, …).
  std::vector<std::string> notes;
  // Choices that change what the input says and that a user should see (dgmap run prints them):
  // a bag's beam layout replaced by the FLASER rule (IsConvertersHalfCircleGuess).
  std::vector<std::string> warnings;
};

}  // namespace dgmap::io
