#include "ros/slam_bridge.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <sstream>

#include "config/parameters.h"
#include "eval/trajectory_io.h"
#include "filter/slam_session.h"
#include "io/map_writer.h"
#include "testing/synthetic_room.h"
#include "testing/temporary_directory.h"

namespace dgmap::rosnode {
namespace {

using std::numbers::pi;

// One frame as the node hands it over (the scan layout in float, as sensor_msgs carries it) and as
// `dgmap run` would see the same message (the floats widened to double).
struct NodeFrame {
  ScanInput input;
  Pose2D odometry;
  geometry::SensorFrame frame;
};

// The floats are stored as floats on purpose: GCC 12 at -O2 drops a double → float → double round
// trip done in place on adjacent struct fields (its SLP vectorizer), so rounding a LaserScan's own
// double fields through float does not reliably round them.
std::vector<NodeFrame> NodeTour(int frames) {
  std::vector<NodeFrame> tour;
  for (const geometry::SensorFrame& frame : testing::RoomTour(frames)) {
    NodeFrame node;
    node.input.stamp = frame.scan.stamp;
    node.input.angle_min = static_cast<float>(frame.scan.angle_min);
    node.input.angle_increment = static_cast<float>(frame.scan.angle_increment);
    node.input.range_min = static_cast<float>(frame.scan.range_min);
    node.input.range_max = static_cast<float>(frame.scan.range_max);
    node.input.ranges = frame.scan.ranges;
    node.odometry = {frame.odometry.x, frame.odometry.y, frame.odometry.theta};
    node.frame.scan.stamp = node.input.stamp;
    node.frame.scan.angle_min = node.input.angle_min;
    node.frame.scan.angle_increment = node.input.angle_increment;
    node.frame.scan.range_min = node.input.range_min;
    node.frame.scan.range_max = node.input.range_max;
    node.frame.scan.ranges = node.input.ranges;
    node.frame.odometry = frame.odometry;
    tour.push_back(std::move(node));
  }
  return tour;
}

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

class TemporaryDirectory {
 public:
  TemporaryDirectory()
      : path_(::dgmap::testing::MakeTemporaryDirectory("dgmap_ros_bridge_test")) {}
  ~TemporaryDirectory() { std::filesystem::remove_all(path_); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

TEST(MountFromTransform, IdentityIsAPlainMount) {
  const LaserMount mount = MountFromTransform({0.2, -0.1, 0.3}, {0, 0, 0, 1});
  EXPECT_DOUBLE_EQ(mount.pose.x, 0.2);
  EXPECT_DOUBLE_EQ(mount.pose.y, -0.1);
  EXPECT_DOUBLE_EQ(mount.pose.theta, 0.0);
  EXPECT_FALSE(mount.upside_down);
}

TEST(MountFromTransform, RearFacingLaserHasYawPi) {
  const LaserMount mount = MountFromTransform({-0.3, 0, 0}, {0, 0, 1, 0});  // yaw π
  EXPECT_NEAR(std::abs(mount.pose.theta), pi, 1e-12);
  EXPECT_FALSE(mount.upside_down);
}

TEST(MountFromTransform, RolledByPiIsUpsideDown) {
  const LaserMount mount = MountFromTransform({0, 0, 0}, {1, 0, 0, 0});  // roll π
  EXPECT_NEAR(mount.pose.theta, 0.0, 1e-12);
  EXPECT_TRUE(mount.upside_down);
  // Roll π, then yaw π/2 about the base's z axis: still upside down, the x axis at +90°.
  const double h = std::sqrt(0.5);
  // q = yaw(π/2) ⊗ roll(π) = (cos π/4, 0, 0, sin π/4) ⊗ (0, 1, 0, 0) in (w, x, y, z).
  const LaserMount turned = MountFromTransform({0, 0, 0}, {h, h, 0, 0});
  EXPECT_NEAR(turned.pose.theta, pi / 2, 1e-12);
  EXPECT_TRUE(turned.upside_down);
}

TEST(MountFromTransform, TiltedLaserIsRejected) {
  const double half = 30.0 * pi / 180.0 / 2.0;  // pitch 30°
  EXPECT_THROW(MountFromTransform({0, 0, 0}, {0, std::sin(half), 0, std::cos(half)}), MountError);
  EXPECT_THROW(MountFromTransform({0, 0, 0}, {0, 0, 0, 0}), MountError);
  const double small = 5.0 * pi / 180.0 / 2.0;  // a 5° tilt is within tolerance
  EXPECT_NO_THROW(MountFromTransform({0, 0, 0}, {0, std::sin(small), 0, std::cos(small)}));
}

TEST(WeightEntropy, UniformAndDegenerate) {
  EXPECT_NEAR(WeightEntropy(std::vector<double>(30, 1.0 / 30)), std::log(30.0), 1e-12);
  EXPECT_EQ(WeightEntropy({1.0, 0.0, 0.0}), 0.0);
  EXPECT_NEAR(WeightEntropy({0.5, 0.5}), std::log(2.0), 1e-15);
}

TEST(SlamBridge, ParametersBySlamGmappingNames) {
  const SlamBridge bridge({{"base_frame", "base_footprint", "test"},
                           {"map_update_interval", "2.5", "test"},
                           {"throttle_scans", "3", "test"},
                           {"particles", "12", "test"}});
  EXPECT_EQ(bridge.settings().base_frame, "base_footprint");
  EXPECT_EQ(bridge.settings().odom_frame, "odom");
  EXPECT_DOUBLE_EQ(bridge.settings().map_update_interval, 2.5);
  EXPECT_EQ(bridge.settings().throttle_scans, 3);
  EXPECT_NE(bridge.ParametersJson().find("\"particles\":12"), std::string::npos);
}

TEST(SlamBridge, BadParametersNameTheirOrigin) {
  try {
    SlamBridge({{"particle", "30", "ROS parameter /slam_gmapping/particle"}});
    FAIL() << "an unknown name must throw";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("/slam_gmapping/particle"), std::string::npos);
  }
  EXPECT_THROW(SlamBridge({{"particles", "many", "x"}}), std::runtime_error);
  // A distributed mode without any worker or local thread to do the matching.
  EXPECT_THROW(SlamBridge({{"mode", "stateless", "x"}}), std::runtime_error);
}

// The node's parameters secret_key and insecure are the CLI's --secret-key and --insecure: a node
// with workers and neither refuses to start and says how to make keys.
TEST(SlamBridge, WorkersWithoutKeysOrInsecureAreRefused) {
  try {
    SlamBridge({{"mode", "stateless", "x"}, {"workers", "tcp://127.0.0.1:9", "y"}});
    FAIL() << "a node with workers but no keys must not start";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("dgmap keygen NAME"), std::string::npos)
        << error.what();
  }
  try {
    SlamBridge({{"mode", "stateless", "x"},
                {"workers", "tcp://127.0.0.1:9@/nonexistent/robot2.pub", "y"},
                {"secret_key", "/nonexistent/robot1.key", "z"}});
    FAIL() << "a missing key file must not start";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("/nonexistent/robot2.pub"), std::string::npos)
        << error.what();
  }
}

// The node must compute what `dgmap run` computes from the same frames: same trajectory file,
// byte for byte, and the same map.
TEST(SlamBridge, SameTrajectoryAndMapAsTheSession) {
  const std::vector<NodeFrame> tour = NodeTour(120);
  SlamBridge bridge({{"seed", "7", "test"}, {"particles", "10", "test"}});
  config::Parameters parameters;
  config::SetParameter(parameters, "seed", "7", "test");
  config::SetParameter(parameters, "particles", "10", "test");
  filter::InProcessBackend backend;
  filter::SlamSession session(parameters.slam, backend);
  int processed = 0;
  for (const auto& [input, odometry, frame] : tour) {
    const StepReport report = bridge.Add(input, {}, odometry);
    const filter::StepOutcome outcome = session.Add(frame);
    ASSERT_EQ(report.processed, outcome.processed);
    processed += outcome.processed ? 1 : 0;
    if (report.processed) {
      // map → odom composed with the odometry gives the best particle's pose.
      const filter::Particle& best = session.filter().particles()[session.filter().best_particle()];
      const geometry::Pose2 map_to_odom{report.map_to_odom.x, report.map_to_odom.y,
                                        report.map_to_odom.theta};
      const geometry::Pose2 pose = geometry::Compose(map_to_odom, frame.odometry);
      EXPECT_NEAR(pose.x, best.pose.x, 1e-9);
      EXPECT_NEAR(pose.y, best.pose.y, 1e-9);
      EXPECT_NEAR(geometry::NormalizeAngle(pose.theta - best.pose.theta), 0.0, 1e-9);
      EXPECT_NEAR(report.entropy, WeightEntropy(session.filter().normalized_weights()), 1e-12);
    }
  }
  ASSERT_GT(processed, 5);
  EXPECT_EQ(bridge.frames(), tour.size());
  EXPECT_EQ(bridge.processed_scans(), static_cast<std::uint64_t>(processed));

  TemporaryDirectory directory;
  bridge.WriteTrajectory(directory.path() / "bridge.tum");
  std::vector<io::StampedPose> expected;
  for (const filter::StampedFramePose& pose : session.BestTrajectory()) {
    expected.push_back({pose.stamp, pose.pose});
  }
  eval::WriteTum(directory.path() / "session.tum", expected);
  EXPECT_EQ(ReadFile(directory.path() / "bridge.tum"), ReadFile(directory.path() / "session.tum"));

  const MapMessage map = BuildMap(*bridge.TakeMapSnapshot());
  const io::ClassifiedMap classified = io::ClassifyMap(session.BuildMap());
  EXPECT_EQ(map.width, classified.width);
  EXPECT_EQ(map.height, classified.height);
  EXPECT_DOUBLE_EQ(map.resolution, 0.05);
  EXPECT_DOUBLE_EQ(map.origin_x, classified.origin.x);
  EXPECT_DOUBLE_EQ(map.origin_y, classified.origin.y);
  EXPECT_EQ(map.data, classified.occupancy);
  EXPECT_DOUBLE_EQ(map.stamp, tour.back().input.stamp);
}

// A snapshot is what the map thread builds while the filter goes on: later scans must not change
// it.
TEST(SlamBridge, SnapshotsDoNotChangeAfterwards) {
  const std::vector<NodeFrame> tour = NodeTour(160);
  SlamBridge bridge({{"particles", "8", "test"}});
  SlamBridge stopped({{"particles", "8", "test"}});
  std::shared_ptr<const MapSnapshot> early;
  for (std::size_t i = 0; i < tour.size(); ++i) {
    bridge.Add(tour[i].input, {}, tour[i].odometry);
    if (i < 80) stopped.Add(tour[i].input, {}, tour[i].odometry);
    if (i == 79) early = bridge.TakeMapSnapshot();
  }
  const MapMessage from_snapshot = BuildMap(*early);
  const MapMessage expected = BuildMap(*stopped.TakeMapSnapshot());
  EXPECT_EQ(from_snapshot.width, expected.width);
  EXPECT_EQ(from_snapshot.height, expected.height);
  EXPECT_EQ(from_snapshot.data, expected.data);
  EXPECT_NE(BuildMap(*bridge.TakeMapSnapshot()).data, expected.data);
}

// A tf glitch (one odometry pose 5 km off) and a reading of 3 km: the node hears of both from the
// step's report and goes on; the map stays the size of the room.
TEST(SlamBridge, OdometryJumpsAndImplausibleReadingsAreReported) {
  std::vector<NodeFrame> tour = NodeTour(60);
  tour[30].odometry.x += 5000.0;
  tour[40].input.range_max = 1e9f;
  tour[40].input.ranges[7] = 3000.0f;
  SlamBridge bridge({{"particles", "8", "test"}});
  std::vector<std::string> warnings;
  for (const NodeFrame& frame : tour) {
    const StepReport report = bridge.Add(frame.input, {}, frame.odometry);
    warnings.insert(warnings.end(), report.warnings.begin(), report.warnings.end());
  }
  ASSERT_EQ(warnings.size(), 3u);  // into the bad pose, back out of it, the reading
  EXPECT_NE(warnings[0].find("the odometry jumps 4999.9 m between two scans (stamp 3.000000)"),
            std::string::npos)
      << warnings[0];
  EXPECT_NE(warnings[2].find("1 readings beyond 1000 m"), std::string::npos) << warnings[2];
  const MapMessage map = BuildMap(*bridge.TakeMapSnapshot());
  EXPECT_LT(map.width * map.resolution, 50.0);
  EXPECT_LT(map.height * map.resolution, 50.0);
}

// An upside-down laser lists its beams mirrored; with upside_down set the filter must see the
// same scans as from the normal laser.
TEST(SlamBridge, UpsideDownLaserGivesTheSameTrajectory) {
  const std::vector<NodeFrame> tour = NodeTour(100);
  SlamBridge normal({{"particles", "8", "test"}});
  SlamBridge inverted({{"particles", "8", "test"}});
  for (const NodeFrame& frame : tour) {
    normal.Add(frame.input, {}, frame.odometry);
    // In its own frame the rolled laser's beam i is at −(angle_min + i·increment).
    ScanInput mirrored = frame.input;
    mirrored.angle_min = -mirrored.angle_min;
    mirrored.angle_increment = -mirrored.angle_increment;
    LaserMount mount;
    mount.upside_down = true;
    inverted.Add(mirrored, mount, frame.odometry);
  }
  TemporaryDirectory directory;
  normal.WriteTrajectory(directory.path() / "normal.tum");
  inverted.WriteTrajectory(directory.path() / "inverted.tum");
  EXPECT_EQ(ReadFile(directory.path() / "normal.tum"), ReadFile(directory.path() / "inverted.tum"));
}

// A rear-facing laser (yaw π) whose beams cover the same directions gives the same trajectory up
// to rounding: the beam directions differ in their last bits and hill climbing can turn that into
// a step of lstep/2^k. A mount applied wrongly would be off by metres.
TEST(SlamBridge, RearFacingLaserGivesTheSameTrajectory) {
  const std::vector<NodeFrame> tour = NodeTour(100);
  SlamBridge forward({{"particles", "8", "test"}});
  SlamBridge rear({{"particles", "8", "test"}});
  for (const NodeFrame& frame : tour) {
    forward.Add(frame.input, {}, frame.odometry);
    ScanInput turned = frame.input;
    turned.angle_min = static_cast<float>(frame.input.angle_min - pi);
    LaserMount mount;
    mount.pose.theta = pi;
    rear.Add(turned, mount, frame.odometry);
  }
  TemporaryDirectory directory;
  forward.WriteTrajectory(directory.path() / "forward.tum");
  rear.WriteTrajectory(directory.path() / "rear.tum");
  const std::vector<io::StampedPose> a = eval::ReadTrajectory(directory.path() / "forward.tum");
  const std::vector<io::StampedPose> b = eval::ReadTrajectory(directory.path() / "rear.tum");
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_NEAR(a[i].pose.x, b[i].pose.x, 0.01) << i;
    EXPECT_NEAR(a[i].pose.y, b[i].pose.y, 0.01) << i;
  }
}

// A scan the node's queue dropped: its odometry goes to the filter as `dgmap run --realtime` gives
// it (SlamSession::AddOdometry), so the trajectory file is the session's, byte for byte.
TEST(SlamBridge, DroppedScansKeepTheirOdometryAsInDgmapRun) {
  const std::vector<NodeFrame> tour = NodeTour(90);
  SlamBridge bridge({{"particles", "8", "test"}});
  config::Parameters parameters;
  config::SetParameter(parameters, "particles", "8", "test");
  filter::InProcessBackend backend;
  filter::SlamSession session(parameters.slam, backend);
  for (std::size_t i = 0; i < tour.size(); ++i) {
    if (i % 4 == 2) {
      const StepReport report = bridge.AddOdometry(tour[i].input.stamp, tour[i].odometry);
      EXPECT_FALSE(report.processed);
      session.AddOdometry(tour[i].frame.scan.stamp, tour[i].frame.odometry);
    } else {
      ASSERT_EQ(bridge.Add(tour[i].input, {}, tour[i].odometry).processed,
                session.Add(tour[i].frame).processed);
    }
  }
  EXPECT_EQ(bridge.frames(), tour.size());
  TemporaryDirectory directory;
  bridge.WriteTrajectory(directory.path() / "bridge.tum");
  std::vector<io::StampedPose> expected;
  for (const filter::StampedFramePose& pose : session.BestTrajectory())
    expected.push_back({pose.stamp, pose.pose});
  eval::WriteTum(directory.path() / "session.tum", expected);
  EXPECT_EQ(ReadFile(directory.path() / "bridge.tum"), ReadFile(directory.path() / "session.tum"));
}

// ~spawn_workers: the bridge starts `dgmap worker` processes as `dgmap run --spawn-workers` does
// and gives the same trajectory as the classical mode (same seed, same bits in every mode).
TEST(SlamBridge, SpawnedWorkersGiveTheClassicalTrajectory) {
  const std::filesystem::path dgmap = std::filesystem::path(DGMAP_BINARY_DIR) / "dgmap";
  ASSERT_TRUE(std::filesystem::exists(dgmap)) << dgmap;
  const std::vector<NodeFrame> tour = NodeTour(60);
  SlamBridge classical({{"particles", "6", "test"}, {"mode", "classical", "test"}});
  SlamBridge stateful({{"particles", "6", "test"}, {"mode", "stateful", "test"}},
                      {.spawn_workers = 2, .worker_program = dgmap.string()});
  for (const NodeFrame& frame : tour) {
    classical.Add(frame.input, {}, frame.odometry);
    stateful.Add(frame.input, {}, frame.odometry);
  }
  EXPECT_EQ(classical.DistributedJson(), "{}");
  const std::string distributed = stateful.DistributedJson();
  EXPECT_NE(distributed.find("\"spawned_worker_pids\":["), std::string::npos) << distributed;
  TemporaryDirectory directory;
  classical.WriteTrajectory(directory.path() / "classical.tum");
  stateful.WriteTrajectory(directory.path() / "stateful.tum");
  EXPECT_EQ(ReadFile(directory.path() / "classical.tum"),
            ReadFile(directory.path() / "stateful.tum"));
}

TEST(SlamBridge, TheScanQueueSizeIsAParameterOfDgmapRunToo) {
  const SlamBridge bridge({{"scan_queue_size", "7", "test"}});
  EXPECT_EQ(bridge.settings().scan_queue_size, 7);
  EXPECT_THROW(SlamBridge({{"scan_queue_size", "0", "test"}}), std::runtime_error);
}

// A converted CARMEN log played into the node (180 beams declared over exactly 180°) is laid out
// as the bag reader lays it out, with one warning; keep_scan_angles keeps the declared angles.
TEST(SlamBridge, AConvertersLayoutIsLaidOutAsTheBagReaderDoesUnlessKeptOnRequest) {
  ScanInput input;
  input.angle_min = static_cast<float>(-pi / 2);
  input.angle_increment = static_cast<float>(pi / 179);
  input.range_min = 0.1f;
  input.range_max = 50.0f;
  input.ranges.assign(180, 2.0f);
  const auto warnings = [&](const std::vector<Parameter>& parameters) {
    SlamBridge bridge(parameters);
    std::vector<std::string> all;
    for (int i = 0; i < 3; ++i) {
      input.stamp = 1.0 + i;
      const StepReport report = bridge.Add(input, {}, {0.1 * i, 0.0, 0.0});
      all.insert(all.end(), report.warnings.begin(), report.warnings.end());
    }
    return all;
  };
  const std::vector<std::string> guessed = warnings({});
  ASSERT_EQ(guessed.size(), 1u);
  EXPECT_NE(guessed[0].find("180 beams over exactly 180°"), std::string::npos) << guessed[0];
  EXPECT_TRUE(warnings({{"keep_scan_angles", "true", "test"}}).empty());
}

}  // namespace
}  // namespace dgmap::rosnode
