#include "eval/trajectory_io.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>

#include "eval/text_input.h"

namespace dgmap::eval {
namespace {

// A count field (beams, remissions): a non-negative integer.
std::size_t ParseCount(std::string_view field, const LineReader& reader, std::string_view what) {
  const double value = ParseNumber(field, reader, what);
  if (value < 0.0 || value != std::floor(value) || value > 1e7) {
    throw io::InputError(reader.Where() + ": " + std::string(what) + ": '" + std::string(field) +
                         "' is not a count");
  }
  return static_cast<std::size_t>(value);
}

void RequireFields(std::span<const std::string_view> fields, std::size_t needed,
                   const LineReader& reader, std::string_view layout) {
  if (fields.size() < needed) {
    throw io::InputError(reader.Where() + ": " + std::string(fields[0]) + " line has " +
                         std::to_string(fields.size()) + " fields, needs at least " +
                         std::to_string(needed) + " (" + std::string(layout) + ")");
  }
}

geometry::Pose2 ParsePose(std::span<const std::string_view> fields, std::size_t first,
                          const LineReader& reader, std::string_view what) {
  const std::string name(what);
  return {ParseNumber(fields[first], reader, name + " x"),
          ParseNumber(fields[first + 1], reader, name + " y"),
          geometry::NormalizeAngle(ParseNumber(fields[first + 2], reader, name + " theta"))};
}

// What one CARMEN laser or odometry line carries for the evaluation.
struct CarmenLine {
  double stamp = 0.0;
  geometry::Pose2 robot_pose;  // the robot-pose slot (corrected in a corrected log)
  geometry::Pose2 odometry;    // FLASER only
};

constexpr std::string_view kFlaserLayout =
    "FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp";
constexpr std::string_view kRobotLaserLayout =
    "ROBOTLASER1 type start fov resolution max_range accuracy remission_mode n r1..rn m e1..em "
    "laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward side turn_axis "
    "ipc_timestamp host logger_timestamp";
constexpr std::string_view kOdomLayout =
    "ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp";

CarmenLine ParseFlaser(std::span<const std::string_view> fields, const LineReader& reader) {
  RequireFields(fields, 2, reader, kFlaserLayout);
  const std::size_t beams = ParseCount(fields[1], reader, "FLASER beam count");
  const std::size_t pose = 2 + beams;
  RequireFields(fields, pose + 7, reader, kFlaserLayout);
  return {ParseNumber(fields[pose + 6], reader, "FLASER ipc_timestamp"),
          ParsePose(fields, pose, reader, "FLASER"),
          ParsePose(fields, pose + 3, reader, "FLASER odom")};
}

CarmenLine ParseRobotLaser(std::span<const std::string_view> fields, const LineReader& reader) {
  RequireFields(fields, 9, reader, kRobotLaserLayout);
  const std::size_t beams = ParseCount(fields[8], reader, "ROBOTLASER1 beam count");
  RequireFields(fields, 10 + beams, reader, kRobotLaserLayout);
  const std::size_t remissions =
      ParseCount(fields[9 + beams], reader, "ROBOTLASER1 remission count");
  const std::size_t laser_pose = 10 + beams + remissions;
  RequireFields(fields, laser_pose + 12, reader, kRobotLaserLayout);
  const geometry::Pose2 robot = ParsePose(fields, laser_pose + 3, reader, "ROBOTLASER1 robot");
  return {ParseNumber(fields[laser_pose + 11], reader, "ROBOTLASER1 ipc_timestamp"), robot, robot};
}

CarmenLine ParseOdom(std::span<const std::string_view> fields, const LineReader& reader) {
  RequireFields(fields, 8, reader, kOdomLayout);
  const geometry::Pose2 odometry = ParsePose(fields, 1, reader, "ODOM");
  return {ParseNumber(fields[7], reader, "ODOM ipc_timestamp"), odometry, odometry};
}

io::StampedPose ParseTumLine(std::span<const std::string_view> fields, const LineReader& reader) {
  if (fields.size() != 8) {
    throw io::InputError(reader.Where() + ": TUM line has " + std::to_string(fields.size()) +
                         " fields, needs 8 (stamp x y z qx qy qz qw)");
  }
  const double stamp = ParseNumber(fields[0], reader, "TUM stamp");
  const double x = ParseNumber(fields[1], reader, "TUM x");
  const double y = ParseNumber(fields[2], reader, "TUM y");
  const double qx = ParseNumber(fields[4], reader, "TUM qx");
  const double qy = ParseNumber(fields[5], reader, "TUM qy");
  const double qz = ParseNumber(fields[6], reader, "TUM qz");
  const double qw = ParseNumber(fields[7], reader, "TUM qw");
  const double squared_norm = qx * qx + qy * qy + qz * qz + qw * qw;
  if (squared_norm < 1e-12) {
    throw io::InputError(reader.Where() + ": TUM quaternion is zero");
  }
  // Yaw of the quaternion; this homogeneous form needs no normalisation first.
  const double yaw = std::atan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz);
  return {stamp, {x, y, geometry::NormalizeAngle(yaw)}};
}

bool StartsWithNumber(std::string_view field) {
  const char first = field.front();
  return (first >= '0' && first <= '9') || first == '-' || first == '+' || first == '.';
}

// CARMEN message names are upper-case words (FLASER, ROBOTLASER1, PARAM…); anything else in a
// CARMEN file is a broken line, not a message to skip.
bool IsCarmenMessageName(std::string_view field) {
  return std::all_of(field.begin(), field.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
  });
}

}  // namespace

std::vector<io::StampedPose> ReadTrajectory(const std::filesystem::path& path) {
  LineReader reader(path);
  std::vector<io::StampedPose> trajectory;
  std::string line;
  enum class Format { kUnknown, kTum, kCarmen } format = Format::kUnknown;
  while (reader.Next(line)) {
    if (IsCommentOrBlank(line)) continue;
    const std::vector<std::string_view> fields = SplitFields(line);
    if (format == Format::kUnknown) {
      format = StartsWithNumber(fields[0]) ? Format::kTum : Format::kCarmen;
    }
    if (format == Format::kTum) {
      trajectory.push_back(ParseTumLine(fields, reader));
    } else if (fields[0] == "FLASER") {
      const CarmenLine scan = ParseFlaser(fields, reader);
      trajectory.push_back({scan.stamp, scan.robot_pose});
    } else if (fields[0] == "ROBOTLASER1") {
      const CarmenLine scan = ParseRobotLaser(fields, reader);
      trajectory.push_back({scan.stamp, scan.robot_pose});
    } else if (!IsCarmenMessageName(fields[0])) {
      throw io::InputError(reader.Where() + ": '" + std::string(fields[0]) +
                           "' starts neither a TUM pose nor a CARMEN message");
    }
    // Other CARMEN messages (ODOM, PARAM, SYNC, RAWLASER…) carry no corrected pose.
  }
  return trajectory;
}

std::vector<Relation> ReadRelations(const std::filesystem::path& path) {
  LineReader reader(path);
  std::vector<Relation> relations;
  std::string line;
  while (reader.Next(line)) {
    if (IsCommentOrBlank(line)) continue;
    const std::vector<std::string_view> fields = SplitFields(line);
    if (fields.size() != 8) {
      throw io::InputError(reader.Where() + ": relation has " + std::to_string(fields.size()) +
                           " fields, needs 8 (t1 t2 x y z roll pitch yaw)");
    }
    constexpr const char* kNames[] = {"relation t1",    "relation t2", "relation x",
                                      "relation y",     "relation z",  "relation roll",
                                      "relation pitch", "relation yaw"};
    double values[8];
    for (int i = 0; i < 8; ++i) values[i] = ParseNumber(fields[i], reader, kNames[i]);
    relations.push_back({values[0], values[1], {values[2], values[3], values[7]}});
  }
  return relations;
}

std::vector<io::OdometrySample> ReadOdometry(const std::filesystem::path& path) {
  LineReader reader(path);
  std::vector<io::OdometrySample> odom_lines, flaser_lines, robot_laser_lines;
  std::string line;
  while (reader.Next(line)) {
    if (IsCommentOrBlank(line)) continue;
    const std::vector<std::string_view> fields = SplitFields(line);
    if (fields[0] == "ODOM") {
      const CarmenLine odom = ParseOdom(fields, reader);
      odom_lines.push_back({odom.stamp, odom.odometry});
    } else if (fields[0] == "FLASER") {
      const CarmenLine scan = ParseFlaser(fields, reader);
      flaser_lines.push_back({scan.stamp, scan.odometry});
    } else if (fields[0] == "ROBOTLASER1") {
      const CarmenLine scan = ParseRobotLaser(fields, reader);
      robot_laser_lines.push_back({scan.stamp, scan.odometry});
    }
  }
  // One source only: the streams hold the same odometry, and mixing them would interleave
  // samples that were measured and samples that were interpolated by the logger.
  std::vector<io::OdometrySample> odometry = !odom_lines.empty()     ? std::move(odom_lines)
                                             : !flaser_lines.empty() ? std::move(flaser_lines)
                                                                     : std::move(robot_laser_lines);
  if (odometry.empty()) {
    throw io::InputError(path.string() + ": no ODOM, FLASER or ROBOTLASER1 lines: no odometry");
  }
  std::stable_sort(odometry.begin(), odometry.end(),
                   [](const auto& a, const auto& b) { return a.stamp < b.stamp; });
  return odometry;
}

void WriteTum(const std::filesystem::path& path, std::span<const io::StampedPose> trajectory) {
  const auto fail = [&path](const char* what) {
    throw std::runtime_error(path.string() + ": cannot " + what + ": " + std::strerror(errno));
  };
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> file(std::fopen(path.c_str(), "w"), &std::fclose);
  if (!file) fail("open for writing");
  std::fputs("# stamp x y z qx qy qz qw\n", file.get());
  for (const io::StampedPose& pose : trajectory) {
    const double half = 0.5 * pose.pose.theta;
    std::fprintf(file.get(), "%.6f %.6f %.6f 0 0 0 %.9f %.9f\n", pose.stamp, pose.pose.x,
                 pose.pose.y, std::sin(half), std::cos(half));
  }
  if (std::fflush(file.get()) != 0 || std::ferror(file.get()) != 0) fail("write");
  if (std::fclose(file.release()) != 0) fail("close");
}

}  // namespace dgmap::eval
