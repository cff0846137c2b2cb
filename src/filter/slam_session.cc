#include "filter/slam_session.h"

#include <cassert>

namespace dgmap::filter {

SlamSession::SlamSession(const SlamOptions& options, MatchingBackend& backend) : filter_(options, backend) {}

StepOutcome SlamSession::Add(const geometry::SensorFrame& frame) {
  const StepOutcome outcome = filter_.ProcessScan(frame);
  stamps_.push_back(frame.scan.stamp);
  odometry_.push_back(frame.odometry);
  if (outcome.processed) {
    processed_scans_.push_back(frame.scan);
    processed_frames_.push_back(odometry_.size() - 1);
  }
  return outcome;
}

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
  return poses;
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
