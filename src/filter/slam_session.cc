#include "filter/slam_session.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdio>
#include <optional>

namespace dgmap::filter {

SlamSession::SlamSession(const SlamOptions& options, MatchingBackend& backend) : filter_(options, backend) {
  if (options.laser_odometry.enabled)
    laser_odometry_.emplace(options.laser_odometry, options.motion, options.matcher, options.grid);
}

StepOutcome SlamSession::Add(const geometry::SensorFrame& input) {
  // The odometry the filter and the outputs see: the input's, re-anchored after every jump.
  const Reanchoring odometry = Reanchor(input.odometry);
  std::optional<geometry::SensorFrame> reanchored;
  if (odometry.pose != input.odometry) {
    reanchored.emplace(input);
    reanchored->odometry = odometry.pose;
  }
  std::optional<matching::Matrix3> motion_covariance;
  if (laser_odometry_) {
    // The filter takes the front end's pose as its odometry, with the front end's noise.
    const LaserOdometryStep step = laser_odometry_->Add(reanchored ? *reanchored : input);
    if (!reanchored) reanchored.emplace(input);
    reanchored->odometry = step.pose;
    motion_covariance = step.increment_covariance;
  }
  const geometry::SensorFrame& frame = reanchored ? *reanchored : input;
  StepOutcome outcome = filter_.ProcessScan(frame, motion_covariance);
  outcome.odometry_jump = odometry.jump;
  outcome.implausible_ranges = frame.scan.implausible_count();
  stamps_.push_back(frame.scan.stamp);
  odometry_.push_back(frame.odometry);
  if (outcome.processed) {
    processed_scans_.push_back(frame.scan);
    processed_frames_.push_back(odometry_.size() - 1);
  }
  if (filter_.options().trajectory.between_updates == BetweenUpdates::kMatched)
    between_scans_.push_back(outcome.processed ? geometry::LaserScan{} : frame.scan);
  return outcome;
}

SlamSession::Reanchoring SlamSession::Reanchor(const geometry::Pose2& raw) {
  const std::optional<geometry::Pose2> previous = last_raw_odometry_;
  last_raw_odometry_ = raw;
  if (previous) {
    const double step = std::hypot(raw.x - previous->x, raw.y - previous->y);
    // Also catches the non-finite step of a sample at ±1e308.
    if (!(step <= kOdometryJumpLimit)) {
      // From here on offset ⊕ raw continues from the last frame's pose, as if it had not moved.
      // This frame gets that pose exactly (offset ⊕ raw would round at a raw value like 1e308).
      odometry_offset_ = geometry::Compose(*last_reanchored_, geometry::Inverse(raw));
      return {*last_reanchored_, step};
    }
  }
  last_reanchored_ = odometry_offset_ == geometry::Pose2{} ? raw : geometry::Compose(odometry_offset_, raw);
  return {*last_reanchored_, 0.0};
}

std::string SlamSession::OdometryJumpWarning(double metres, double stamp) {
  char line[200];
  std::snprintf(line, sizeof line,
                "the odometry jumps %.6g m between two scans (stamp %.6f), more than %.0f m: taken "
                "as a reset, the robot did not move",
                metres, stamp, kOdometryJumpLimit);
  return line;
}

namespace {

// How much the robot's position can have drifted on one odometry step, in the motion model's
// terms: its translational noise grows by srr per metre and str per radian.
double DriftWeight(const geometry::Pose2& step, const MotionModelOptions& motion) {
  return motion.srr * std::hypot(step.x, step.y) + motion.str * std::abs(step.theta);
}

}  // namespace

std::vector<StampedFramePose> SlamSession::BestTrajectory() const {
  std::vector<StampedFramePose> poses;
  if (stamps_.empty()) return poses;
  const std::vector<TrajectoryPoint> corrected = filter_.BestTrajectory();
  poses.reserve(stamps_.size());
  std::size_t next = 0;
  geometry::Pose2 anchor_pose, anchor_odometry;
  for (std::size_t frame = 0; frame < stamps_.size(); ++frame) {
    StampedFramePose pose{stamps_[frame], {}, false};
    if (next < corrected.size() && corrected[next].frame == frame) {
      anchor_pose = corrected[next].pose;
      anchor_odometry = odometry_[frame];
      pose.processed = true;
      ++next;
    }
    // The first frame is always processed, so every frame has an anchor.
    pose.pose = geometry::Compose(anchor_pose, geometry::Relative(anchor_odometry, odometry_[frame]));
    poses.push_back(pose);
  }
  const BetweenUpdates mode = filter_.options().trajectory.between_updates;
  if (mode != BetweenUpdates::kOdometry) SpreadCorrections(corrected, poses);
  if (mode == BetweenUpdates::kMatched) MatchBetweenUpdates(corrected, poses);
  return poses;
}

void SlamSession::SpreadCorrections(const std::vector<TrajectoryPoint>& corrected,
                                    std::vector<StampedFramePose>& poses) const {
  // Between updates k and k + 1 the odometry drifts; update k + 1 corrects the drift at once. Here
  // a frame in between moves from "update k ⊕ odometry" towards "update k + 1 ⊖ odometry" by the
  // share of the drift accumulated up to it, so the correction is spread instead of a jump.
  const MotionModelOptions& motion = filter_.options().motion;
  for (std::size_t k = 0; k + 1 < corrected.size(); ++k) {
    const std::size_t first = corrected[k].frame, last = corrected[k + 1].frame;
    if (last - first < 2) continue;
    std::vector<double> drift(last - first + 1, 0.0);  // drift[i]: accumulated up to first + i
    for (std::size_t frame = first + 1; frame <= last; ++frame)
      drift[frame - first] =
          drift[frame - first - 1] +
          DriftWeight(geometry::Relative(odometry_[frame - 1], odometry_[frame]), motion);
    const double total = drift.back();
    for (std::size_t frame = first + 1; frame < last; ++frame) {
      // Without motion there is no drift to share: then by the frame count.
      const double share =
          total > 0.0 ? drift[frame - first] / total
                      : static_cast<double>(frame - first) / static_cast<double>(last - first);
      const geometry::Pose2 from_next = geometry::Compose(
          corrected[k + 1].pose, geometry::Relative(odometry_[last], odometry_[frame]));
      poses[frame].pose = geometry::Interpolate(poses[frame].pose, from_next, share);
    }
  }
}

void SlamSession::MatchBetweenUpdates(const std::vector<TrajectoryPoint>& corrected,
                                      std::vector<StampedFramePose>& poses) const {
  // Each frame between updates is matched, with GMapping's hill climbing, against a map of the
  // processed scans around it registered at the best trajectory's poses (endpoints only, like a
  // particle map), starting from its spread pose. Only the best trajectory's nearby scans: far
  // ones may belong to a loop the filter closed imperfectly.
  const SlamOptions& options = filter_.options();
  // Each processed scan joins up to 2 · kMatchWindow + 2 local maps: prepared once.
  std::vector<matching::PreparedScan> processed;
  processed.reserve(processed_scans_.size());
  for (const geometry::LaserScan& scan : processed_scans_)
    processed.push_back(matching::PrepareScan(scan, options.matcher));
  std::optional<grid::OccupancyGrid> local;
  std::size_t updates_seen = 0;  // the first frame is always an update
  for (std::size_t frame = 0; frame < poses.size(); ++frame) {
    if (poses[frame].processed) {
      ++updates_seen;
      local.reset();  // the frames after this update match against a map around it
      continue;
    }
    if (!local) {
      const std::size_t anchor = updates_seen - 1;  // index into `corrected` of the last update
      local.emplace(options.grid);
      const std::size_t from = anchor >= kMatchWindow ? anchor - kMatchWindow : 0;
      const std::size_t to = std::min(corrected.size(), anchor + kMatchWindow + 2);
      for (std::size_t k = from; k < to; ++k)
        matching::IntegrateScan(*local, corrected[k].pose, processed[k]);
    }
    const matching::PreparedScan prepared =
        matching::PrepareScan(between_scans_[frame], options.matcher);
    const matching::MatchResult match =
        matching::HillClimb(*local, poses[frame].pose, prepared, options.matcher);
    if (match.score > options.matcher.minimumScore) poses[frame].pose = match.pose;
  }
}

grid::OccupancyGrid SlamSession::BuildMap() const {
  const SlamOptions& options = filter_.options();
  grid::OccupancyGrid map(options.grid);
  const std::vector<TrajectoryPoint> corrected = filter_.BestTrajectory();
  assert(corrected.size() == processed_scans_.size());
  for (std::size_t i = 0; i < corrected.size(); ++i) {
    const matching::PreparedScan prepared = matching::PrepareScan(processed_scans_[i], options.matcher);
    matching::IntegrateScanWithFreeSpace(map, corrected[i].pose, prepared);
  }
  return map;
}

}  // namespace dgmap::filter
