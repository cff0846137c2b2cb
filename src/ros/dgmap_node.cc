// dgmap_node: a drop-in replacement for slam_gmapping (ROS 1). Same topics, service, tf frames and
// parameter names; the SLAM itself is dgmap's core, reached through slam_bridge.h because this
// file includes ROS headers and is therefore compiled as C++17.
//
// Threads: the ROS spinner runs the callbacks, and the laser callback only queues; a filter thread
// looks up tf and runs the particle filter; a map thread builds the published map from snapshots,
// so neither the callback nor the filter waits for a map rebuild (the original rebuilds inside the
// laser callback). tf2's listener spins its own thread.

#include <geometry_msgs/TransformStamped.h>
#include <nav_msgs/GetMap.h>
#include <nav_msgs/MapMetaData.h>
#include <nav_msgs/OccupancyGrid.h>
#include <ros/ros.h>
#include <sensor_msgs/LaserScan.h>
#include <std_msgs/Float64.h>
#include <std_msgs/UInt64.h>
#include <tf2/exceptions.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_broadcaster.h>
#include <tf2_ros/transform_listener.h>

#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <clocale>
#include <cmath>
#include <condition_variable>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include "realtime/scan_queue.h"
#include "ros/slam_bridge.h"

namespace dgmap::rosnode {
namespace {

// Queued scans may wait this long for the filter; tf must still hold their odometry then.
constexpr double kTfCacheSeconds = 120.0;

// Parameters of the node itself rather than of SLAM; SlamBridge does not know them.
struct NodeOnlyOptions {
  std::string trajectory_file;  // the final trajectory (TUM) is written here at shutdown
  double tf_timeout = 1.0;      // ROS-time seconds to wait for the odometry of a scan
  int spawn_workers = 0;        // `dgmap worker` processes to start on 127.0.0.1
  std::string worker_program;   // the `dgmap` they run; empty: the one beside this node
};

// What waits for the filter: the message, or once the queue dropped it, only its stamp (the
// odometry is in tf's buffer).
struct QueuedScan {
  sensor_msgs::LaserScan::ConstPtr message;
  ros::Time stamp;
};

// An integer parameter >= minimum, or an error naming it.
int IntegerParameter(const XmlRpc::XmlRpcValue& value, const std::string& full_name,
                     const std::string& text, int minimum) {
  XmlRpc::XmlRpcValue copy = value;  // XmlRpcValue's conversions are not const
  if (copy.getType() != XmlRpc::XmlRpcValue::TypeInt || static_cast<int>(copy) < minimum) {
    throw std::runtime_error("ROS parameter " + full_name + ": expected an integer >= " +
                             std::to_string(minimum) + ", got '" + text + "'");
  }
  return static_cast<int>(copy);
}

// The `dgmap` program that ~spawn_workers runs: ~worker_program, else $DGMAP_WORKER_PROGRAM (the
// back-end factory reads it), else the one beside this node (the build tree and the installed
// package both put it there).
std::string WorkerProgram(const NodeOnlyOptions& options) {
  if (!options.worker_program.empty()) return options.worker_program;
  if (const char* program = std::getenv("DGMAP_WORKER_PROGRAM"); program && *program) return "";
  char self[4096];
  const ssize_t length = readlink("/proc/self/exe", self, sizeof self - 1);
  if (length <= 0) return "dgmap";  // then execvp looks in PATH
  std::string path(self, static_cast<std::size_t>(length));
  return path.substr(0, path.rfind('/') + 1) + "dgmap";
}

// tf2 rejects frame ids with a leading slash, which pre-Hydro drivers and bags still send.
std::string FrameName(const std::string& frame) {
  return !frame.empty() && frame.front() == '/' ? frame.substr(1) : frame;
}

std::string ParameterText(const XmlRpc::XmlRpcValue& value, const std::string& name) {
  XmlRpc::XmlRpcValue copy = value;  // XmlRpcValue's conversions are not const
  switch (copy.getType()) {
    case XmlRpc::XmlRpcValue::TypeBoolean:
      return static_cast<bool>(copy) ? "true" : "false";
    case XmlRpc::XmlRpcValue::TypeInt:
      return std::to_string(static_cast<int>(copy));
    case XmlRpc::XmlRpcValue::TypeDouble: {
      // Shortest text that reads back to the same double, so YAML and ROS give identical runs.
      char buffer[64];
      const auto result = std::to_chars(buffer, buffer + sizeof buffer, static_cast<double>(copy));
      return std::string(buffer, result.ptr);
    }
    case XmlRpc::XmlRpcValue::TypeString:
      return static_cast<std::string>(copy);
    case XmlRpc::XmlRpcValue::TypeArray: {
      std::string joined;
      for (int i = 0; i < copy.size(); ++i) {
        joined += (i > 0 ? "," : "") + ParameterText(copy[i], name);
      }
      return joined;
    }
    default:
      throw std::runtime_error("ROS parameter " + name +
                               ": expected a number, a string, a bool or a list");
  }
}

// Every parameter in the node's private namespace: SLAM's (by slam_gmapping's names, applied by
// SlamBridge) and the node's own. An unknown name is an error, so a typo cannot go unnoticed.
std::vector<Parameter> ReadPrivateParameters(const ros::NodeHandle& private_nh,
                                             NodeOnlyOptions& node_only) {
  const std::vector<std::string> slam_names = SlamBridge::ParameterNames();
  const std::set<std::string> known(slam_names.begin(), slam_names.end());
  std::vector<std::string> all;
  if (!ros::param::getParamNames(all)) throw std::runtime_error("cannot list the ROS parameters");
  const std::string prefix = private_nh.getNamespace() + "/";
  std::vector<Parameter> parameters;
  for (const std::string& full_name : all) {
    if (full_name.compare(0, prefix.size(), prefix) != 0) continue;
    const std::string name = full_name.substr(prefix.size());
    XmlRpc::XmlRpcValue value;
    if (!private_nh.getParam(name, value)) continue;
    const std::string text = ParameterText(value, full_name);
    if (name == "trajectory_file") {
      node_only.trajectory_file = text;
    } else if (name == "spawn_workers") {
      node_only.spawn_workers = IntegerParameter(value, full_name, text, 0);
    } else if (name == "worker_program") {
      node_only.worker_program = text;
    } else if (name == "tf_timeout") {
      char* end = nullptr;
      const double seconds = std::strtod(text.c_str(), &end);
      if (end == text.c_str() || *end != '\0' || !(seconds >= 0.0)) {
        throw std::runtime_error("ROS parameter " + full_name + ": expected seconds >= 0, got '" +
                                 text + "'");
      }
      node_only.tf_timeout = seconds;
    } else if (known.count(name) != 0) {
      parameters.push_back({name, text, "ROS parameter " + full_name});
    } else {
      throw std::runtime_error(
          "unknown ROS parameter " + full_name +
          " (dgmap_node takes slam_gmapping's parameters, mode, workers, local_workers, "
          "heartbeat_ms, "
          "spawn_workers, split, secret_key, insecure, seed, trajectory_file, scan_queue_size, "
          "keep_scan_angles, "
          "tf_timeout, worker_program)");
    }
  }
  return parameters;
}

double Yaw(const geometry_msgs::Quaternion& q) {
  return std::atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z));
}

class DgmapNode {
 public:
  DgmapNode(SlamBridge& bridge, const NodeOnlyOptions& options)
      : private_nh_("~"),
        bridge_(bridge),
        settings_(bridge.settings()),
        options_(options),
        tf_buffer_(ros::Duration(kTfCacheSeconds)),
        tf_listener_(tf_buffer_),
        queue_(static_cast<std::size_t>(settings_.scan_queue_size),
               [](QueuedScan& scan) { scan.message.reset(); }) {
    settings_.base_frame = FrameName(settings_.base_frame);
    settings_.odom_frame = FrameName(settings_.odom_frame);
    settings_.map_frame = FrameName(settings_.map_frame);
    map_publisher_ = nh_.advertise<nav_msgs::OccupancyGrid>("map", 1, /*latch=*/true);
    metadata_publisher_ = nh_.advertise<nav_msgs::MapMetaData>("map_metadata", 1, true);
    entropy_publisher_ = private_nh_.advertise<std_msgs::Float64>("entropy", 10);
    dropped_publisher_ = private_nh_.advertise<std_msgs::UInt64>("dropped_scans", 1, true);
    map_service_ = nh_.advertiseService("dynamic_map", &DgmapNode::OnDynamicMap, this);
    filter_thread_ = std::thread(&DgmapNode::RunFilter, this);
    map_thread_ = std::thread(&DgmapNode::RunMapBuilder, this);
    if (settings_.transform_publish_period > 0.0) {
      transform_timer_ = nh_.createTimer(ros::Duration(settings_.transform_publish_period),
                                         &DgmapNode::OnTransformTimer, this);
    }
    PublishDropped();
    // Subscribed last: everything a scan needs exists by then.
    scan_subscriber_ = nh_.subscribe("scan", static_cast<std::uint32_t>(settings_.scan_queue_size),
                                     &DgmapNode::OnScan, this, ros::TransportHints().tcpNoDelay());
  }

  // On SIGINT/SIGTERM, while ROS is still up: processes what is queued (without waiting for more
  // tf), stops the threads, writes the trajectory and reports the counts (in the log and on
  // ~dropped_scans). Returns false if the trajectory could not be written.
  bool Finish() {
    scan_subscriber_.shutdown();
    transform_timer_.stop();
    stopping_ = true;
    queue_.Close();
    filter_thread_.join();
    {
      std::lock_guard<std::mutex> lock(map_mutex_);
      map_stop_ = true;
    }
    map_wanted_.notify_all();
    map_thread_.join();
    bool ok = true;
    if (!options_.trajectory_file.empty()) {
      try {
        bridge_.WriteTrajectory(options_.trajectory_file);
        FinalLog(false, "wrote the trajectory (" + std::to_string(bridge_.frames()) +
                            " poses) to " + options_.trajectory_file);
      } catch (const std::exception& error) {
        FinalLog(true, error.what());
        ok = false;
      }
    }
    PublishDropped();
    FinalLog(false, Summary());
    const std::string distributed = bridge_.DistributedJson();
    if (distributed != "{}") FinalLog(false, "distributed: " + distributed);
    return ok;
  }

 private:
  // The laser callback: counts and queues, nothing else (it must never wait for the filter).
  void OnScan(const sensor_msgs::LaserScan::ConstPtr& scan) {
    const std::uint64_t count = ++received_;
    // header.seq numbers a publisher's messages: the numbers in the range seen that never arrived
    // were lost before the node (or never sent). Arrivals out of order are fine.
    if (!have_seq_) first_seq_ = max_seq_ = scan->header.seq;
    max_seq_ = std::max(max_seq_, scan->header.seq);
    have_seq_ = true;
    const std::uint64_t expected = std::uint64_t{max_seq_} - first_seq_ + 1;
    missing_seq_ = expected > count ? expected - count : 0;
    // slam_gmapping's throttling: only the n-th, 2n-th, … scan goes on (n = throttle_scans).
    if (count % static_cast<std::uint64_t>(settings_.throttle_scans) != 0) {
      ++throttled_;
      return;
    }
    if (queue_.Push({scan, scan->header.stamp}))
      Dropped("the filter is busy: the scan queue is full (its odometry still reaches the filter)");
  }

  void RunFilter() {
    while (std::optional<realtime::ScanQueue<QueuedScan>::Entry> entry = queue_.Pop()) {
      try {
        if (entry->scan_dropped) {
          ProcessOdometryOf(entry->item.stamp);
        } else {
          Process(*entry->item.message);
        }
      } catch (const std::exception& error) {
        ++rejected_;
        Dropped(std::string("rejected: ") + error.what());
      }
    }
  }

  // A scan the queue dropped (already counted): the filter still gets its odometry, as `dgmap
  // run --realtime` gives it, unless tf no longer has it.
  void ProcessOdometryOf(const ros::Time& stamp) {
    if (stamp < last_stamp_) return;
    const std::optional<Pose2D> odometry = Odometry(stamp);
    if (!odometry) return;
    const StepReport report = bridge_.AddOdometry(stamp.toSec(), *odometry);
    last_stamp_ = stamp;
    ++added_;
    ++odometry_only_;
    for (const std::string& warning : report.warnings)
      ROS_WARN_THROTTLE(2.0, "dgmap_node: %s", warning.c_str());
  }

  void Process(const sensor_msgs::LaserScan& message) {
    const ros::Time stamp = message.header.stamp;
    if (stamp < last_stamp_) {
      ++out_of_order_;
      Dropped("its stamp is older than the previous scan's");
      return;
    }
    std::string laser_frame = FrameName(message.header.frame_id);
    if (laser_frame.empty()) laser_frame = settings_.base_frame;
    const std::optional<LaserMount> mount = Mount(laser_frame);
    if (!mount) {
      ++no_mount_;
      Dropped("no transform " + settings_.base_frame + " -> " + laser_frame);
      return;
    }
    const std::optional<Pose2D> odometry = Odometry(stamp);
    if (!odometry) {
      ++no_odometry_;
      Dropped("no odometry " + settings_.odom_frame + " -> " + settings_.base_frame +
              " at the scan's stamp");
      return;
    }
    ScanInput input;
    input.stamp = stamp.toSec();
    input.angle_min = message.angle_min;
    input.angle_increment = message.angle_increment;
    input.range_min = message.range_min;
    input.range_max = message.range_max;
    input.ranges = message.ranges;
    const StepReport report = bridge_.Add(input, *mount, *odometry);
    last_stamp_ = stamp;
    ++added_;
    for (const std::string& warning : report.warnings)
      ROS_WARN_THROTTLE(2.0, "dgmap_node: %s", warning.c_str());
    if (!report.processed) return;
    ++processed_;
    {
      std::lock_guard<std::mutex> lock(transform_mutex_);
      map_to_odom_ = report.map_to_odom;
      have_transform_ = true;
    }
    std_msgs::Float64 entropy;
    entropy.data = report.entropy;
    entropy_publisher_.publish(entropy);
    // slam_gmapping's rule: a new map on the first processed scan, then once map_update_interval
    // of scan time has passed.
    if (!map_requested_ || (stamp - last_map_request_).toSec() >= settings_.map_update_interval) {
      RequestMap(bridge_.TakeMapSnapshot());
      map_requested_ = true;
      last_map_request_ = stamp;
    }
  }

  // Waits (in ROS time, so a paused bag is not a timeout) until tf can give target ← source at
  // `time`. Once shutdown has begun it only checks what tf already holds.
  bool WaitForTransform(const std::string& target, const std::string& source,
                        const ros::Time& time) {
    const ros::Time start = ros::Time::now();
    while (!tf_buffer_.canTransform(target, source, time)) {
      const ros::Time now = ros::Time::now();
      if (stopping_ || !ros::ok() || now < start || (now - start).toSec() >= options_.tf_timeout) {
        return false;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    return true;
  }

  std::optional<LaserMount> Mount(const std::string& laser_frame) {
    if (laser_frame == settings_.base_frame) return LaserMount{};
    const auto known = mounts_.find(laser_frame);
    if (known != mounts_.end()) return known->second;
    // The mount is taken to be fixed (GMapping's assumption): looked up once, at the latest time.
    if (!WaitForTransform(settings_.base_frame, laser_frame, ros::Time(0))) return std::nullopt;
    try {
      const geometry_msgs::TransformStamped transform =
          tf_buffer_.lookupTransform(settings_.base_frame, laser_frame, ros::Time(0));
      const auto& t = transform.transform.translation;
      const auto& q = transform.transform.rotation;
      const LaserMount mount = MountFromTransform({t.x, t.y, t.z}, {q.x, q.y, q.z, q.w});
      ROS_INFO("dgmap_node: laser '%s' at x %.3f y %.3f yaw %.3f in '%s'%s", laser_frame.c_str(),
               mount.pose.x, mount.pose.y, mount.pose.theta, settings_.base_frame.c_str(),
               mount.upside_down ? " (upside down)" : "");
      mounts_.emplace(laser_frame, mount);
      return mount;
    } catch (const MountError& error) {
      ROS_ERROR_THROTTLE(10.0, "dgmap_node: laser frame '%s': %s", laser_frame.c_str(),
                         error.what());
    } catch (const tf2::TransformException& error) {
      ROS_WARN_THROTTLE(10.0, "dgmap_node: %s", error.what());
    }
    return std::nullopt;
  }

  std::optional<Pose2D> Odometry(const ros::Time& stamp) {
    if (!WaitForTransform(settings_.odom_frame, settings_.base_frame, stamp)) return std::nullopt;
    try {
      const geometry_msgs::TransformStamped transform =
          tf_buffer_.lookupTransform(settings_.odom_frame, settings_.base_frame, stamp);
      const auto& t = transform.transform.translation;
      return Pose2D{t.x, t.y, Yaw(transform.transform.rotation)};
    } catch (const tf2::TransformException& error) {
      ROS_WARN_THROTTLE(10.0, "dgmap_node: %s", error.what());
      return std::nullopt;
    }
  }

  // A newer snapshot replaces one the map thread has not started yet: only the latest map counts.
  void RequestMap(std::shared_ptr<const MapSnapshot> snapshot) {
    {
      std::lock_guard<std::mutex> lock(map_mutex_);
      pending_snapshot_ = std::move(snapshot);
    }
    map_wanted_.notify_one();
  }

  void RunMapBuilder() {
    for (;;) {
      std::shared_ptr<const MapSnapshot> snapshot;
      {
        std::unique_lock<std::mutex> lock(map_mutex_);
        map_wanted_.wait(lock, [this] { return map_stop_ || pending_snapshot_ != nullptr; });
        if (map_stop_) return;
        snapshot = std::move(pending_snapshot_);
        pending_snapshot_.reset();
      }
      const auto start = std::chrono::steady_clock::now();
      const MapMessage map = BuildMap(*snapshot);
      nav_msgs::GetMap::Response response;
      nav_msgs::OccupancyGrid& grid = response.map;
      grid.header.frame_id = settings_.map_frame;
      grid.header.stamp = ros::Time(map.stamp);
      grid.info.map_load_time = grid.header.stamp;
      grid.info.resolution = static_cast<float>(map.resolution);
      grid.info.width = static_cast<std::uint32_t>(map.width);
      grid.info.height = static_cast<std::uint32_t>(map.height);
      grid.info.origin.position.x = map.origin_x;
      grid.info.origin.position.y = map.origin_y;
      grid.info.origin.orientation.w = 1.0;
      grid.data = map.data;
      map_publisher_.publish(grid);
      metadata_publisher_.publish(grid.info);
      ROS_DEBUG("dgmap_node: map %dx%d built in %.3f s", map.width, map.height,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
      std::lock_guard<std::mutex> lock(served_map_mutex_);
      served_map_ = std::move(response);
      have_map_ = true;
    }
  }

  bool OnDynamicMap(nav_msgs::GetMap::Request&, nav_msgs::GetMap::Response& response) {
    std::lock_guard<std::mutex> lock(served_map_mutex_);
    if (!have_map_) return false;
    response = served_map_;
    return true;
  }

  // map → odom, future-dated by tf_delay as slam_gmapping does so that consumers can look up
  // "now". Not sent before the first processed scan, nor before simulated time has started.
  void OnTransformTimer(const ros::TimerEvent&) {
    geometry_msgs::TransformStamped transform;
    {
      std::lock_guard<std::mutex> lock(transform_mutex_);
      if (!have_transform_) return;
      transform.transform.translation.x = map_to_odom_.x;
      transform.transform.translation.y = map_to_odom_.y;
      transform.transform.rotation.z = std::sin(map_to_odom_.theta / 2.0);
      transform.transform.rotation.w = std::cos(map_to_odom_.theta / 2.0);
    }
    const ros::Time now = ros::Time::now();
    // With simulated time the timer can fire twice on one /clock tick; tf rejects (and warns
    // about) a repeated stamp.
    if (now.isZero() || now <= last_broadcast_) return;
    last_broadcast_ = now;
    transform.header.stamp = now + ros::Duration(settings_.tf_delay);
    transform.header.frame_id = settings_.map_frame;
    transform.child_frame_id = settings_.odom_frame;
    broadcaster_.sendTransform(transform);
  }

  std::uint64_t DroppedTotal() const {
    return queue_.dropped() + no_odometry_ + no_mount_ + out_of_order_ + rejected_;
  }

  void PublishDropped() {
    std::lock_guard<std::mutex> lock(dropped_mutex_);
    std_msgs::UInt64 message;
    message.data = DroppedTotal();
    dropped_publisher_.publish(message);
  }

  // Every drop is logged (throttled, with the running totals) and published on ~dropped_scans.
  void Dropped(const std::string& why) {
    ROS_WARN_THROTTLE(2.0, "dgmap_node: dropped a scan (%s); %s", why.c_str(), Summary().c_str());
    PublishDropped();
  }

  // ROS's logging is gone once ROS has shut down (e.g. `rosnode kill`); then stderr it is.
  static void FinalLog(bool error, const std::string& text) {
    if (!ros::ok()) {
      std::fprintf(stderr, "dgmap_node: %s\n", text.c_str());
    } else if (error) {
      ROS_ERROR("dgmap_node: %s", text.c_str());
    } else {
      ROS_INFO("dgmap_node: %s", text.c_str());
    }
  }

  std::string Summary() const {
    std::ostringstream text;
    text << received_ << " scans received, " << throttled_ << " skipped by throttle_scans, "
         << added_ << " added to the filter (" << processed_ << " processed, " << odometry_only_
         << " dropped ones as odometry only), " << DroppedTotal()
         << " dropped (queue full: " << queue_.dropped() << ", no odometry: " << no_odometry_
         << ", no laser mount: " << no_mount_ << ", out of order: " << out_of_order_
         << ", rejected: " << rejected_ << "), queue high water " << queue_.high_water() << " of "
         << queue_.capacity() << ", " << missing_seq_
         << " missing from the publisher's header.seq numbers";
    return text.str();
  }

  ros::NodeHandle nh_;
  ros::NodeHandle private_nh_;
  SlamBridge& bridge_;
  NodeSettings settings_;
  NodeOnlyOptions options_;
  tf2_ros::Buffer tf_buffer_;
  tf2_ros::TransformListener tf_listener_;
  tf2_ros::TransformBroadcaster broadcaster_;
  ros::Publisher map_publisher_;
  ros::Publisher metadata_publisher_;
  ros::Publisher entropy_publisher_;
  ros::Publisher dropped_publisher_;
  ros::ServiceServer map_service_;
  ros::Timer transform_timer_;
  ros::Subscriber scan_subscriber_;

  realtime::ScanQueue<QueuedScan> queue_;
  std::thread filter_thread_;
  std::thread map_thread_;

  // The callback's state (spinner thread only).
  std::uint32_t first_seq_ = 0;
  std::uint32_t max_seq_ = 0;
  bool have_seq_ = false;

  // The filter thread's state.
  ros::Time last_stamp_;
  std::map<std::string, LaserMount> mounts_;
  bool map_requested_ = false;
  ros::Time last_map_request_;

  std::atomic<bool> stopping_{false};

  std::mutex transform_mutex_;
  Pose2D map_to_odom_;
  bool have_transform_ = false;
  ros::Time last_broadcast_;  // timer callbacks only

  std::mutex map_mutex_;
  std::condition_variable map_wanted_;
  std::shared_ptr<const MapSnapshot> pending_snapshot_;
  bool map_stop_ = false;

  std::mutex served_map_mutex_;
  nav_msgs::GetMap::Response served_map_;
  bool have_map_ = false;

  // Counters, read by the summary from any thread.
  std::mutex dropped_mutex_;
  std::atomic<std::uint64_t> received_{0};
  std::atomic<std::uint64_t> throttled_{0};
  std::atomic<std::uint64_t> added_{0};
  std::atomic<std::uint64_t> processed_{0};
  std::atomic<std::uint64_t> odometry_only_{0};
  std::atomic<std::uint64_t> no_odometry_{0};
  std::atomic<std::uint64_t> no_mount_{0};
  std::atomic<std::uint64_t> out_of_order_{0};
  std::atomic<std::uint64_t> rejected_{0};
  std::atomic<std::uint64_t> missing_seq_{0};
};

// SIGINT (Ctrl-C, roslaunch) and SIGTERM (roslaunch's second try) end the node the same way. The
// node, not roscpp, handles them: roscpp's handler shuts ROS down at once, and then the final map
// counts could no longer be published nor logged.
// (C linkage ignores namespaces, hence the prefixed name.)
std::atomic<bool> stop_requested{false};
extern "C" void DgmapNodeRequestStop(int) { stop_requested = true; }

}  // namespace
}  // namespace dgmap::rosnode

int main(int argc, char** argv) {
  using namespace dgmap::rosnode;
  // slam_gmapping's node name, so that launch files, parameter files and tools keep working.
  // ROS's logging prints non-ASCII text (the core's messages have some) as '?' in the C locale.
  // Only the character type: numbers must keep their '.' in files and parameters.
  std::setlocale(LC_CTYPE, "");
  ros::init(argc, argv, "slam_gmapping", ros::init_options::NoSigintHandler);
  std::signal(SIGINT, DgmapNodeRequestStop);
  std::signal(SIGTERM, DgmapNodeRequestStop);
  ros::NodeHandle private_nh("~");
  NodeOnlyOptions node_only;
  std::unique_ptr<SlamBridge> bridge;
  try {
    const std::vector<Parameter> parameters = ReadPrivateParameters(private_nh, node_only);
    BridgeOptions options;
    options.spawn_workers = node_only.spawn_workers;
    if (options.spawn_workers > 0) options.worker_program = WorkerProgram(node_only);
    bridge = std::make_unique<SlamBridge>(parameters, options);
  } catch (const std::exception& error) {
    ROS_FATAL("dgmap_node: %s", error.what());
    return 2;
  }
  ROS_INFO("dgmap_node: parameters %s", bridge->ParametersJson().c_str());
  if (node_only.spawn_workers > 0) {
    ROS_INFO("dgmap_node: started %d worker process(es) on 127.0.0.1", node_only.spawn_workers);
  }
  DgmapNode node(*bridge, node_only);
  ros::AsyncSpinner spinner(1);
  spinner.start();
  while (!stop_requested && ros::ok()) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const bool ok = node.Finish();
  // The final counts (~dropped_scans) were just published: give them time to reach subscribers.
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  spinner.stop();
  ros::shutdown();
  return ok ? 0 : 1;
}
