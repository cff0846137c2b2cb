#pragma once
// The ROS node's view of the SLAM core, in plain C++17. ROS 1's generated message headers do not
// compile as C++20 (std::allocator<void>::rebind is gone) and the core needs C++20, so the ROS glue
// (dgmap_node.cc, C++17) and the core (slam_bridge.cc, C++20) meet only through this header, which
// must stay C++17 and free of ROS and dgmap core types.

#include <array>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace dgmap::rosnode {

struct Pose2D {
  double x = 0.0;
  double y = 0.0;
  double theta = 0.0;
};

// The laser in the robot's base frame, projected onto the plane.
struct LaserMount {
  Pose2D pose;
  bool upside_down = false;  // rolled by π: beam angles are mirrored
};

// The parts of a sensor_msgs/LaserScan SLAM uses.
struct ScanInput {
  double stamp = 0.0;  // header.stamp, seconds
  float angle_min = 0.0f;
  float angle_increment = 0.0f;  // may be negative
  float range_min = 0.0f;
  float range_max = 0.0f;
  std::vector<float> ranges;
};

// One parameter in its text form; `origin` says where it came from, for error messages.
struct Parameter {
  std::string name;
  std::string value;
  std::string origin;
};

// slam_gmapping's node options after the parameters were applied.
struct NodeSettings {
  std::string base_frame;
  std::string map_frame;
  std::string odom_frame;
  double map_update_interval = 0.0;
  int throttle_scans = 1;
  double transform_publish_period = 0.0;
  double tf_delay = 0.0;
  int scan_queue_size = 100;  // scans waiting for the filter before the oldest is dropped
};

// What the node sets besides the parameters SlamBridge shares with `dgmap run`.
struct BridgeOptions {
  int spawn_workers = 0;       // worker processes to start on 127.0.0.1 (as --spawn-workers)
  std::string worker_program;  // the `dgmap` program they run; empty: $DGMAP_WORKER_PROGRAM
};

struct StepReport {
  bool processed = false;  // the filter updated on this scan
  bool resampled = false;
  double neff = 0.0;
  // Entropy −Σ w log w of the normalised weights (processed scans only; 0 otherwise).
  double entropy = 0.0;
  // map → odom from the best particle (processed scans only; unchanged otherwise).
  Pose2D map_to_odom;
  std::uint64_t processed_scans = 0;
  // What the scan's data made the filter set aside (an odometry jump taken as a reset, readings
  // beyond a kilometre taken as no return), one sentence each; usually none.
  std::vector<std::string> warnings;
};

// A nav_msgs/OccupancyGrid's info and data: row-major, row 0 = min y, values −1 / 0 / 100.
struct MapMessage {
  int width = 0;
  int height = 0;
  double resolution = 0.0;
  double origin_x = 0.0;
  double origin_y = 0.0;
  double stamp = 0.0;  // of the last scan the map includes
  std::vector<std::int8_t> data;
};

// What one map build needs, immutable once taken, so it can be built on any thread while the
// filter goes on. Defined in slam_bridge.cc.
class MapSnapshot;

// Raised for a laser tilted out of the base plane (it does not scan the plane the map is of).
class MountError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The laser mount from the tf transform base_frame → laser frame (translation, quaternion x y z w).
// Handles any yaw (rear-facing lasers) and a roll of π (upside down); throws MountError when the
// laser's axis is more than 10° away from the base's vertical.
LaserMount MountFromTransform(const std::array<double, 3>& translation,
                              const std::array<double, 4>& rotation_xyzw);

// The SLAM session of the node. Not thread-safe: one thread adds scans; map snapshots it hands out
// may be built on others.
class SlamBridge {
 public:
  // Applies the parameters in order, by slam_gmapping's names (config::SetParameter), and creates
  // the matching back end. Throws std::runtime_error for an unknown name or a bad value, naming
  // the parameter and its origin.
  explicit SlamBridge(const std::vector<Parameter>& parameters, const BridgeOptions& options = {});
  ~SlamBridge();
  SlamBridge(const SlamBridge&) = delete;
  SlamBridge& operator=(const SlamBridge&) = delete;

  // Every parameter name SlamBridge accepts.
  static std::vector<std::string> ParameterNames();

  const NodeSettings& settings() const;
  // The effective parameters as JSON text, for the start-up log.
  std::string ParametersJson() const;

  // One scan with the odometry pose odom_frame → base_frame at its stamp. Scans must come in
  // stamp order (equal stamps are fine).
  StepReport Add(const ScanInput& scan, const LaserMount& mount, const Pose2D& odometry);
  // A scan the queue dropped (the filter was busy): its odometry at its stamp still moves the
  // particles, and it gets a pose in the trajectory, but it cannot update the filter.
  StepReport AddOdometry(double stamp, const Pose2D& odometry);

  std::uint64_t frames() const;
  std::uint64_t processed_scans() const;
  // Where the matching runs, traffic and worker loads (stats.json's "distributed"), as JSON text;
  // "{}" in classical mode.
  std::string DistributedJson() const;

  // The best trajectory and the processed scans so far (cheap: the scans are shared, not copied).
  std::shared_ptr<const MapSnapshot> TakeMapSnapshot() const;

  // One pose per scan added, as `dgmap run` writes trajectory.tum. Throws std::runtime_error when
  // the file cannot be written.
  void WriteTrajectory(const std::string& path) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The map as slam_gmapping publishes it (the scans ray-traced along the best trajectory,
// classified with occ_thresh), cropped to the visited cells. Safe to call on any thread.
MapMessage BuildMap(const MapSnapshot& snapshot);

// −Σ w log w over the weights (terms with w = 0 count 0).
double WeightEntropy(const std::vector<double>& normalized_weights);

}  // namespace dgmap::rosnode
