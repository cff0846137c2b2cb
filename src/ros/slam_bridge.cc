// Compiled as C++20 with the core; see slam_bridge.h for why the ROS glue only sees that header.
#include "ros/slam_bridge.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "apps/backend_factory.h"
#include "config/parameters.h"
#include "eval/trajectory_io.h"
#include "filter/slam_session.h"
#include "io/beam_layout.h"
#include "io/map_writer.h"
#include "matching/scan_matcher.h"

namespace dgmap::rosnode {

// The same tolerance as the bag reader's: beyond it the scan is not of the map's plane.
constexpr double kMaxLaserTilt = 10.0 * std::numbers::pi / 180.0;

class MapSnapshot {
 public:
  std::vector<filter::TrajectoryPoint> trajectory;  // one corrected pose per processed scan
  std::vector<std::shared_ptr<const geometry::LaserScan>> scans;  // in processing order
  matching::MatcherOptions matcher;
  grid::GridOptions grid;
  double occ_thresh = 0.25;
  double stamp = 0.0;
};

LaserMount MountFromTransform(const std::array<double, 3>& translation,
                              const std::array<double, 4>& rotation_xyzw) {
  auto [x, y, z, w] = rotation_xyzw;
  const double norm = std::sqrt(x * x + y * y + z * z + w * w);
  if (!(norm > 0.0)) throw MountError("the laser's rotation is not a quaternion (all zero)");
  x /= norm, y /= norm, z /= norm, w /= norm;
  // The columns of the rotation matrix are the laser's axes in the base frame; only the x axis
  // (yaw) and the z component of the z axis (tilt, upside down) matter for a planar scan.
  const double xx = 1 - 2 * (y * y + z * z);
  const double xy = 2 * (x * y + w * z);
  const double zz = 1 - 2 * (x * x + y * y);
  const double tilt = std::acos(std::min(1.0, std::abs(zz)));
  if (tilt > kMaxLaserTilt) {
    throw MountError("the laser is tilted by " + std::to_string(tilt * 180.0 / std::numbers::pi) +
                     " degrees against the base plane: not a planar scan");
  }
  LaserMount mount;
  mount.pose = {translation[0], translation[1], std::atan2(xy, xx)};
  mount.upside_down = zz < 0.0;
  return mount;
}

double WeightEntropy(const std::vector<double>& normalized_weights) {
  double entropy = 0.0;
  for (const double w : normalized_weights) {
    if (w > 0.0) entropy -= w * std::log(w);
  }
  return entropy;
}

struct SlamBridge::Impl {
  config::Parameters parameters;
  NodeSettings settings;
  apps::BackendHandle backend;
  std::unique_ptr<filter::SlamSession> session;
  // The processed scans once more, shared, so that map snapshots need not copy them and can be
  // built while the session goes on (the session's own copies are private to it).
  std::vector<std::shared_ptr<const geometry::LaserScan>> processed_scans;
  double last_stamp = 0.0;
  Pose2D map_to_odom;
  bool warned_guessed_layout = false;  // the first scan laid out by the FLASER rule was reported
};

SlamBridge::SlamBridge(const std::vector<Parameter>& parameters, const BridgeOptions& options)
    : impl_(std::make_unique<Impl>()) {
  for (const Parameter& parameter : parameters) {
    config::SetParameter(impl_->parameters, parameter.name, parameter.value, parameter.origin);
  }
  const config::NodeOptions& node = impl_->parameters.node;
  impl_->settings = {node.base_frame,     node.map_frame,
                     node.odom_frame,     node.map_update_interval,
                     node.throttle_scans, node.transform_publish_period,
                     node.tf_delay,       node.scan_queue_size};
  impl_->backend =
      apps::MakeBackend(impl_->parameters, options.spawn_workers, options.worker_program);
  impl_->session =
      std::make_unique<filter::SlamSession>(impl_->parameters.slam, *impl_->backend.backend);
}

SlamBridge::~SlamBridge() = default;

std::vector<std::string> SlamBridge::ParameterNames() { return config::ParameterNames(); }

const NodeSettings& SlamBridge::settings() const { return impl_->settings; }

std::string SlamBridge::ParametersJson() const { return config::ToJson(impl_->parameters).dump(); }

StepReport SlamBridge::Add(const ScanInput& input, const LaserMount& mount,
                           const Pose2D& odometry) {
  geometry::SensorFrame frame;
  geometry::LaserScan& scan = frame.scan;
  scan.stamp = input.stamp;
  scan.angle_min = input.angle_min;
  scan.angle_increment = input.angle_increment;
  scan.range_min = input.range_min;
  scan.range_max = input.range_max;
  scan.ranges = input.ranges;
  // A converted CARMEN log's guess, as the bag reader lays it out (io::IsConvertersHalfCircleGuess).
  const bool guessed =
      !impl_->parameters.node.keep_scan_angles && io::IsConvertersHalfCircleGuess(scan);
  if (guessed) io::ApplyBeamLayout(scan, {io::BeamLayoutOverride::Kind::kHalfCircle, 0.0});
  scan.mount = {mount.pose.x, mount.pose.y, mount.pose.theta};
  if (mount.upside_down) geometry::MirrorUpsideDown(scan);
  frame.odometry = {odometry.x, odometry.y, odometry.theta};

  const filter::StepOutcome outcome = impl_->session->Add(frame);
  impl_->last_stamp = input.stamp;
  StepReport report;
  if (guessed && !impl_->warned_guessed_layout) {
    impl_->warned_guessed_layout = true;
    report.warnings.push_back(
        "the scans declare " + std::to_string(input.ranges.size()) +
        " beams over exactly 180°, which no scanner reads (a 180° scanner has an odd count): taken "
        "as a log converted from CARMEN FLASER lines and laid out as such a scanner's (180°/" +
        std::to_string(input.ranges.size()) + " apart, centred); keep_scan_angles keeps them");
  }
  report.processed = outcome.processed;
  report.resampled = outcome.resampled;
  report.neff = outcome.neff;
  if (outcome.odometry_jump > 0.0) {
    report.warnings.push_back(
        filter::SlamSession::OdometryJumpWarning(outcome.odometry_jump, input.stamp));
  }
  if (outcome.implausible_ranges > 0) {
    report.warnings.push_back(std::to_string(outcome.implausible_ranges) + " readings beyond " +
                              std::to_string(static_cast<int>(geometry::kMaxPlausibleRange)) +
                              " m taken as no return (stamp " + std::to_string(input.stamp) + ")");
  }
  if (outcome.processed) {
    impl_->processed_scans.push_back(std::make_shared<const geometry::LaserScan>(std::move(scan)));
    const filter::ParticleFilter& filter = impl_->session->filter();
    report.entropy = WeightEntropy(filter.normalized_weights());
    // map → odom = map → base ⊕ (odom → base)⁻¹, from the best particle's corrected pose.
    const geometry::Pose2& best =
        filter.particles()[static_cast<std::size_t>(filter.best_particle())].pose;
    const geometry::Pose2 map_to_odom = geometry::Compose(best, geometry::Inverse(frame.odometry));
    impl_->map_to_odom = {map_to_odom.x, map_to_odom.y, map_to_odom.theta};
  }
  report.map_to_odom = impl_->map_to_odom;
  report.processed_scans = impl_->session->filter().processed_scans();
  return report;
}

StepReport SlamBridge::AddOdometry(double stamp, const Pose2D& odometry) {
  const filter::StepOutcome outcome =
      impl_->session->AddOdometry(stamp, {odometry.x, odometry.y, odometry.theta});
  impl_->last_stamp = stamp;
  StepReport report;
  if (outcome.odometry_jump > 0.0) {
    report.warnings.push_back(
        filter::SlamSession::OdometryJumpWarning(outcome.odometry_jump, stamp));
  }
  report.map_to_odom = impl_->map_to_odom;
  report.processed_scans = impl_->session->filter().processed_scans();
  return report;
}

std::string SlamBridge::DistributedJson() const {
  return impl_->backend.accounting ? impl_->backend.accounting().dump() : "{}";
}

std::uint64_t SlamBridge::frames() const { return impl_->session->frames(); }

std::uint64_t SlamBridge::processed_scans() const {
  return impl_->session->filter().processed_scans();
}

std::shared_ptr<const MapSnapshot> SlamBridge::TakeMapSnapshot() const {
  auto snapshot = std::make_shared<MapSnapshot>();
  snapshot->trajectory = impl_->session->filter().BestTrajectory();
  snapshot->scans = impl_->processed_scans;
  snapshot->matcher = impl_->parameters.slam.matcher;
  snapshot->grid = impl_->parameters.slam.grid;
  snapshot->occ_thresh = impl_->parameters.node.occ_thresh;
  snapshot->stamp = impl_->last_stamp;
  return snapshot;
}

void SlamBridge::WriteTrajectory(const std::string& path) const {
  std::vector<io::StampedPose> trajectory;
  for (const filter::StampedFramePose& pose : impl_->session->BestTrajectory()) {
    trajectory.push_back({pose.stamp, pose.pose});
  }
  eval::WriteTum(path, trajectory);
}

MapMessage BuildMap(const MapSnapshot& snapshot) {
  // What SlamSession::BuildMap does, on data that no longer changes.
  grid::OccupancyGrid grid(snapshot.grid);
  const std::size_t count = std::min(snapshot.trajectory.size(), snapshot.scans.size());
  for (std::size_t i = 0; i < count; ++i) {
    const matching::PreparedScan prepared =
        matching::PrepareScan(*snapshot.scans[i], snapshot.matcher);
    matching::IntegrateScanWithFreeSpace(grid, snapshot.trajectory[i].pose, prepared);
  }
  io::MapWriteOptions options;
  options.occ_thresh = snapshot.occ_thresh;
  io::ClassifiedMap classified = io::ClassifyMap(grid, options);
  MapMessage message;
  message.width = classified.width;
  message.height = classified.height;
  message.resolution = classified.resolution;
  message.origin_x = classified.origin.x;
  message.origin_y = classified.origin.y;
  message.stamp = snapshot.stamp;
  message.data = std::move(classified.occupancy);
  return message;
}

}  // namespace dgmap::rosnode
