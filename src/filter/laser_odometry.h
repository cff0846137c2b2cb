#pragma once
// The laser-odometry front end (ours; KISS-ICP and Cartographer's local SLAM are the models): every
// scan is matched against a small local map of the recent scans, starting from the wheel
// odometry's increment and fused with it per direction, so that a drifting odometry heading never
// reaches the filter, while along a featureless corridor the wheels still say how far the robot
// went. Deterministic main-robot work; memory bounded by two small maps.

#include <array>
#include <cstdint>
#include <optional>

#include "geometry/laser_scan.h"
#include "filter/motion_model.h"
#include "geometry/pose.h"
#include "grid/occupancy_grid.h"
#include "matching/pose_gaussian.h"
#include "matching/scan_matcher.h"

namespace dgmap::filter {

struct LaserOdometryOptions {
  bool enabled = false;          // parameter laser_odometry
  double keyframe_distance = 0.1;  // m travelled before a scan joins the local map
  double keyframe_angle = 0.1;     // rad turned before a scan joins the local map
  // Scans per local map: two maps overlap by half, the older (fuller) one is matched against, and
  // when the newer one holds this many it replaces it.
  int keyframes_per_map = 30;

  friend bool operator==(const LaserOdometryOptions&, const LaserOdometryOptions&) = default;
};

struct LaserOdometryStep {
  geometry::Pose2 pose;  // the front end's pose, in its own frame (the first scan's odometry)
  // The covariance of the increment since the previous frame, in the previous pose's frame (x, y,
  // θ): what the match left of the wheel odometry's uncertainty, direction by direction.
  matching::Matrix3 increment_covariance{};
  bool matched = false;  // the scan was matched (not the first one, and the match held)
  int evaluations = 0;   // score evaluations spent
};

class LaserOdometry {
 public:
  // The motion model, matcher and grid options are the filter's.
  LaserOdometry(const LaserOdometryOptions& options, const MotionModelOptions& motion,
                const matching::MatcherOptions& matcher, const grid::GridOptions& grid);

  // The next scan with its wheel odometry, in stamp order.
  LaserOdometryStep Add(const geometry::SensorFrame& frame);
  // A frame whose scan was dropped (a real-time front end fell behind): the wheel odometry's
  // increment alone, as when a match fails. Empty before the first scan (the front end's frame is
  // then still the wheel odometry's).
  std::optional<LaserOdometryStep> AddOdometry(const geometry::Pose2& odometry);

 private:
  void Insert(const geometry::Pose2& pose, const matching::PreparedScan& scan);

  LaserOdometryOptions options_;
  MotionModelOptions motion_;
  matching::MatcherOptions matcher_;  // the filter's, with finer first steps (see the .cc)
  grid::GridOptions grid_;
  std::optional<geometry::Pose2> last_odometry_;
  matching::PoseGaussian pose_;       // the covariance relative to the local map
  std::optional<geometry::Pose2> last_keyframe_;
  // older_ is matched against; newer_ started when older_ was half full. Each map also counts its
  // scans.
  std::optional<grid::OccupancyGrid> older_, newer_;
  int older_count_ = 0, newer_count_ = 0;
};

}  // namespace dgmap::filter
