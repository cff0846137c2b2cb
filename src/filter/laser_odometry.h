#pragma once
// The laser-odometry front end (ours; KISS-ICP and Cartographer's local SLAM are the models): every
// scan is matched against a small local map of the recent scans, starting from the wheel
// odometry's increment and fused with it per direction, so that a drifting odometry heading never
// reaches the filter, while along a featureless corridor the wheels still say how far the robot
// went. Deterministic main-robot work; memory bounded by two small maps.

#include <array>
#include <cstdint>
#include <deque>
#include <optional>

#include "geometry/laser_scan.h"
#include "filter/motion_model.h"
#include "geometry/pose.h"
#include "grid/occupancy_grid.h"
#include "matching/pose_gaussian.h"
#include "matching/scan_matcher.h"

namespace dgmap::filter {

struct LaserOdometryOptions {
  bool enabled = false;          // parameter laser_odometry: the filter always takes the front end
  // Parameter odometry_heading_check (on by default): the front end runs beside the filter, which
  // keeps the wheel odometry until the wheels' heading change over the last `check_distance`
  // metres of travel disagrees with the front end's by more than `check_sigmas` standard
  // deviations of the heading noise the motion model gives the particles over that stretch (the
  // per-frame σθ = stt·|Δθ| + srt·|Δxy|, their variances summed). From that frame on the filter
  // takes the front end, as with `enabled`. A heading that drifts with distance (a mis-set gyro,
  // unequal wheels) grows the disagreement linearly while the noise grows as its square root; the
  // front end's own errors, and an odometry within its noise model, stay a few σ. Where the scans
  // pin no heading (open space) the front end follows the wheels and the check stays quiet.
  bool check = true;
  // The travel between two filter updates at slam_gmapping's linearUpdate: the first window ends
  // soon after the first update, before more of the drift reaches the maps (2 m: 0.020–0.024 m
  // on the corridor world against 0.019–0.020 m at 1 m, seeds 0–2).
  double check_distance = 1.0;  // m, parameter odometry_heading_check_distance
  double check_sigmas = 5.0;    // parameter odometry_heading_check_sigmas
  // While only checking, a scan is matched once the wheels moved this far or turned this much
  // since the last matched one (every scan once engaged).
  double check_step_distance = 0.2;  // m
  double check_step_angle = 0.2;     // rad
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
  // What the filter takes: `pose` when `enabled` or once the heading check fired (continued from
  // the wheel odometry's pose at that frame), else the wheel odometry of the frame, unchanged.
  geometry::Pose2 filter_odometry;
  bool engaged = false;      // the filter takes the front end on this frame (`increment_covariance`)
  bool engaged_now = false;  // the heading check fired on this frame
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
  // Feeds the heading check with one frame (the wheels' increment, the front end's heading change
  // over it) and fills the step's filter odometry; `odometry` is the frame's wheel pose.
  void Check(const geometry::Pose2& increment, double front_end_turn, const geometry::Pose2& previous_pose,
             const geometry::Pose2& odometry, LaserOdometryStep& step);

  struct CheckFrame {
    double distance, disagreement, variance;
  };

  LaserOdometryOptions options_;
  MotionModelOptions motion_;
  matching::MatcherOptions matcher_;  // the filter's, with finer first steps (see the .cc)
  grid::GridOptions grid_;
  std::optional<geometry::Pose2> last_odometry_;
  geometry::Pose2 last_matched_odometry_;  // the wheel odometry of the last matched scan
  matching::PoseGaussian pose_;       // the covariance relative to the local map
  std::optional<geometry::Pose2> last_keyframe_;
  // older_ is matched against; newer_ started when older_ was half full. Each map also counts its
  // scans.
  std::optional<grid::OccupancyGrid> older_, newer_;
  int older_count_ = 0, newer_count_ = 0;
  // The heading check's window: the frames of the last check_distance metres and their sums.
  std::deque<CheckFrame> window_;
  double window_distance_ = 0.0, window_disagreement_ = 0.0, window_variance_ = 0.0;
  bool engaged_ = false;
  // Once engaged by the check: the filter's odometry is offset_ ⊕ the front end's pose.
  geometry::Pose2 offset_;
  geometry::Pose2 last_filter_odometry_;  // the previous frame's
};

}  // namespace dgmap::filter
