#include "io/carmen_writer.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "io/atomic_file.h"
#include "io/beam_layout.h"

namespace dgmap::io {
namespace {

using geometry::LaserScan;
using geometry::Pose2;

constexpr std::string_view kHostname = "dgmap";
// Beam angles closer than this to the FLASER layout count as that layout: bag layouts are floats
// (error ~4e-8 rad on angle_min, ~4e-7 rad summed over 180 increments).
constexpr double kLayoutTolerance = 1e-6;
constexpr double kStampTolerance = 0.5e-6;

void AppendFixed(std::string& out, double value, int decimals) {
  char text[64];
  const auto result =
      std::to_chars(text, text + sizeof(text), value, std::chars_format::fixed, decimals);
  out.append(text, result.ptr);
}

// The shortest fixed-point text that reads back as the same value.
template <typename Number>
void AppendExact(std::string& out, Number value) {
  char text[512];  // fixed notation of a large double can be long
  const auto result = std::to_chars(text, text + sizeof(text), value, std::chars_format::fixed);
  out.append(text, result.ptr);
}

void AppendPose(std::string& out, const Pose2& pose) {
  AppendFixed(out, pose.x, 6);
  out += ' ';
  AppendFixed(out, pose.y, 6);
  out += ' ';
  AppendFixed(out, pose.theta, 6);
}

// "ipc_timestamp hostname logger_timestamp"; we have one clock, so both stamps are the same.
void AppendStamps(std::string& out, double stamp) {
  AppendFixed(out, stamp, 6);
  out += ' ';
  out += kHostname;
  out += ' ';
  AppendFixed(out, stamp, 6);
  out += '\n';
}

void AppendRanges(std::string& out, const LaserScan& scan) {
  for (const float range : scan.ranges) {
    out += ' ';
    if (std::isnan(range) || range == -std::numeric_limits<float>::infinity()) {
      out += '0';
    } else if (std::isinf(range)) {
      AppendExact(out, static_cast<float>(scan.range_max));
    } else {
      AppendExact(out, range);
    }
  }
}

// The one FLASER layout all frames share, if they do: field of view and range_max.
struct FlaserLayout {
  double fov = std::numbers::pi;
  double range_max = 0.0;
};

bool FitsFlaser(const LaserScan& scan, const FlaserLayout& layout) {
  const std::size_t beams = scan.beam_count();
  if (scan.range_max != layout.range_max || !(scan.mount == Pose2{})) return false;
  if (beams == 0) return true;
  if (beams == 1) return false;  // one beam has no increment to carry its layout
  const double last_angle = scan.beam_angle(beams - 1);
  return std::abs(scan.angle_min + layout.fov / 2.0) <= kLayoutTolerance &&
         std::abs(last_angle - layout.fov / 2.0) <= kLayoutTolerance;
}

std::optional<FlaserLayout> SharedFlaserLayout(const Log& log) {
  if (log.frames.empty()) return FlaserLayout{};
  FlaserLayout layout;
  layout.range_max = log.frames.front().scan.range_max;
  // PARAM robot_front_laser_max must be a positive number; others go per line in ROBOTLASER1.
  if (!std::isfinite(layout.range_max) || !(layout.range_max > 0.0)) return std::nullopt;
  // The field of view comes from the first scan with an increment; 180° if none has one.
  for (const geometry::SensorFrame& frame : log.frames) {
    const LaserScan& scan = frame.scan;
    if (scan.beam_count() < 2) continue;
    layout.fov = scan.angle_increment * static_cast<double>(scan.beam_count() - 1);
    break;
  }
  if (!(layout.fov > 0.0) || layout.fov > 2.0 * std::numbers::pi) return std::nullopt;
  for (const geometry::SensorFrame& frame : log.frames) {
    if (!FitsFlaser(frame.scan, layout)) return std::nullopt;
  }
  return layout;
}

// Whether the reader's layout for FLASER lines without a field of view (HalfCircleLayout) gives
// every frame this field of view: then no PARAM line needs to say it.
bool FitsHalfCircle(const Log& log, double fov) {
  for (const geometry::SensorFrame& frame : log.frames) {
    const std::size_t beams = frame.scan.beam_count();
    if (beams < 2) continue;
    const BeamAngles rule = HalfCircleLayout(beams);
    if (std::abs(rule.angle_increment * static_cast<double>(beams - 1) - fov) > 1e-12) return false;
  }
  return true;
}

void AppendParam(std::string& out, std::string_view name, double value, double stamp) {
  out += "PARAM ";
  out += name;
  out += ' ';
  AppendExact(out, value);
  out += ' ';
  AppendStamps(out, stamp);
}

void AppendOdom(std::string& out, const OdometrySample& sample) {
  out += "ODOM ";
  AppendPose(out, sample.pose);
  out += " 0.000000 0.000000 0.000000 ";  // tv rv accel: not kept in a Log
  AppendStamps(out, sample.stamp);
}

void AppendFlaser(std::string& out, const geometry::SensorFrame& frame, const Pose2& slot) {
  out += "FLASER ";
  out += std::to_string(frame.scan.beam_count());
  AppendRanges(out, frame.scan);
  out += ' ';
  AppendPose(out, slot);
  out += ' ';
  AppendPose(out, frame.odometry);
  out += ' ';
  AppendStamps(out, frame.scan.stamp);
}

void AppendRobotLaser(std::string& out, const geometry::SensorFrame& frame, const Pose2& robot) {
  const LaserScan& scan = frame.scan;
  const std::size_t beams = scan.beam_count();
  out += "ROBOTLASER1 0 ";  // laser_type 0: unknown/SICK, nothing reads it
  AppendExact(out, scan.angle_min);
  out += ' ';
  AppendExact(out, beams > 1 ? scan.angle_increment * static_cast<double>(beams - 1) : 0.0);
  out += ' ';
  AppendExact(out, scan.angle_increment);
  out += ' ';
  AppendExact(out, scan.range_max);
  out += " 0 0 ";  // accuracy, remission_mode
  out += std::to_string(beams);
  AppendRanges(out, scan);
  out += " 0 ";  // no remissions
  AppendPose(out, geometry::Compose(robot, scan.mount));
  out += ' ';
  AppendPose(out, robot);
  out += " 0 0 0 0 0 ";  // laser_tv laser_rv forward_safety_dist side_safety_dist turn_axis
  AppendStamps(out, scan.stamp);
}

// slot[i]: the pose for frame i's pose slot, or nullopt to leave the frame out. ROBOTLASER1 lines
// take the slot pose when robot_pose_from_slot, else the odometry.
void WriteLog(const std::filesystem::path& path, const Log& log,
              const std::vector<std::optional<Pose2>>& slot, bool robot_pose_from_slot) {
  const std::optional<FlaserLayout> flaser = SharedFlaserLayout(log);
  double first_stamp = log.frames.empty() ? 0.0 : log.frames.front().scan.stamp;
  if (!log.odometry.empty()) first_stamp = std::min(first_stamp, log.odometry.front().stamp);
  AtomicFile file(path, CompressionFor(path));
  std::string text = "# CARMEN log written by dgmap from ";
  text += log.source.empty() ? "memory" : log.source;
  text += '\n';
  if (flaser && !log.frames.empty()) {
    AppendParam(text, "robot_front_laser_max", flaser->range_max, first_stamp);
    if (!FitsHalfCircle(log, flaser->fov)) {
      AppendParam(text, "robot_front_laser_fov", flaser->fov * 180.0 / std::numbers::pi,
                  first_stamp);
    }
  }
  std::size_t next_odometry = 0;
  const auto append_odometry_until = [&](double stamp) {
    while (next_odometry < log.odometry.size() && log.odometry[next_odometry].stamp <= stamp) {
      AppendOdom(text, log.odometry[next_odometry++]);
    }
  };
  for (std::size_t i = 0; i < log.frames.size(); ++i) {
    const geometry::SensorFrame& frame = log.frames[i];
    append_odometry_until(frame.scan.stamp);
    if (slot[i]) {
      if (flaser) {
        AppendFlaser(text, frame, *slot[i]);
      } else {
        AppendRobotLaser(text, frame, robot_pose_from_slot ? *slot[i] : frame.odometry);
      }
    }
    if (text.size() > (1u << 16)) {
      file.Write(text);
      text.clear();
    }
  }
  append_odometry_until(std::numeric_limits<double>::infinity());
  file.Write(text);
  file.Commit();
}

}  // namespace

void WriteCarmenLog(const std::filesystem::path& path, const Log& log) {
  if (!log.logged_poses.empty() && log.logged_poses.size() != log.frames.size()) {
    throw std::invalid_argument(
        "WriteCarmenLog(" + path.string() + "): " + std::to_string(log.logged_poses.size()) +
        " logged poses for " + std::to_string(log.frames.size()) + " frames");
  }
  std::vector<std::optional<Pose2>> slot(log.frames.size());
  for (std::size_t i = 0; i < log.frames.size(); ++i) {
    slot[i] = log.logged_poses.empty() ? log.frames[i].odometry : log.logged_poses[i];
  }
  WriteLog(path, log, slot, false);
}

void WriteCorrectedCarmenLog(const std::filesystem::path& path, const Log& log,
                             std::span<const StampedPose> corrected) {
  std::vector<StampedPose> sorted(corrected.begin(), corrected.end());
  std::stable_sort(sorted.begin(), sorted.end(),
                   [](const StampedPose& a, const StampedPose& b) { return a.stamp < b.stamp; });
  std::vector<std::optional<Pose2>> slot(log.frames.size());
  std::vector<bool> used(sorted.size(), false);
  for (std::size_t i = 0; i < log.frames.size(); ++i) {
    const double stamp = log.frames[i].scan.stamp;
    auto match = std::lower_bound(sorted.begin(), sorted.end(), stamp - kStampTolerance,
                                  [](const StampedPose& pose, double t) { return pose.stamp < t; });
    if (match == sorted.end() || match->stamp > stamp + kStampTolerance) continue;
    // Frames sharing a stamp take the poses sharing it in order; extra frames reuse the first.
    auto unused = match;
    while (unused != sorted.end() && unused->stamp <= stamp + kStampTolerance &&
           used[static_cast<std::size_t>(unused - sorted.begin())]) {
      ++unused;
    }
    if (unused != sorted.end() && unused->stamp <= stamp + kStampTolerance) match = unused;
    slot[i] = match->pose;
    used[static_cast<std::size_t>(match - sorted.begin())] = true;
  }
  for (std::size_t i = 0; i < sorted.size(); ++i) {
    if (used[i]) continue;
    char stamp[64];
    std::snprintf(stamp, sizeof(stamp), "%.6f", sorted[i].stamp);
    throw std::invalid_argument("WriteCorrectedCarmenLog(" + path.string() +
                                "): the corrected pose at stamp " + stamp + " matches no scan");
  }
  WriteLog(path, log, slot, true);
}

}  // namespace dgmap::io
