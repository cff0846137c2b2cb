#include "sim/simulator.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <numbers>
#include <stdexcept>
#include <string>

#include "eval/metric.h"
#include "eval/trajectory_io.h"
#include "io/log_reader.h"
#include "sim/bag_writer.h"
#include "sim/builtin_worlds.h"
#include "sim/laser.h"
#include "sim/odometry.h"
#include "sim/output.h"
#include "testing/temporary_directory.h"

namespace dgmap::sim {
namespace {

constexpr double kPi = std::numbers::pi;

const SimulationResult& OfficeRun() {
  static const SimulationResult run = [] {
    const BuiltinWorld office = OfficeWorld();
    SimulationOptions options;
    options.laser = LaserPreset(office.laser);
    return Simulate(SegmentWorld(office.walls), office.tour, options);
  }();
  return run;
}

// A fresh directory for one test, removed afterwards.
class ScratchDirectory {
 public:
  explicit ScratchDirectory(const std::string& name)
      : path_(::dgmap::testing::MakeTemporaryDirectory("dgmap_sim_test_" + name)) {}
  ~ScratchDirectory() { std::filesystem::remove_all(path_); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

std::string Contents(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// How many times the path winds round `centre` (signed; anticlockwise positive).
double Winding(const std::vector<io::StampedPose>& path, geometry::Point2 centre) {
  double total = 0.0;
  for (std::size_t i = 1; i < path.size(); ++i) {
    const double a = std::atan2(path[i - 1].pose.y - centre.y, path[i - 1].pose.x - centre.x);
    const double b = std::atan2(path[i].pose.y - centre.y, path[i].pose.x - centre.x);
    total += geometry::NormalizeAngle(b - a);
  }
  return total / (2.0 * kPi);
}

TEST(SimulatorTest, OfficeTourClosesBothLoopsTwiceAndReturnsToItsStart) {
  const SimulationResult& run = OfficeRun();
  const std::vector<io::StampedPose>& truth = run.ground_truth;
  ASSERT_GT(truth.size(), 1000u);
  const geometry::Point2 start = truth.front().pose.translation();
  EXPECT_LT(std::sqrt(geometry::SquaredNorm(truth.back().pose.translation() - start)), 0.1);
  // Around block A (anticlockwise) and block B (clockwise), twice each.
  EXPECT_NEAR(Winding(truth, {10.6, 15.0}), 2.0, 0.05);
  EXPECT_NEAR(Winding(truth, {29.4, 15.0}), -2.0, 0.05);
  // The start is passed again between the loops: count returns after being far away.
  int visits = 0;
  bool away = true;
  for (const io::StampedPose& p : truth) {
    const double distance = std::sqrt(geometry::SquaredNorm(p.pose.translation() - start));
    if (away && distance < 0.5) ++visits;
    if (distance < 0.5) away = false;
    if (distance > 5.0) away = true;
  }
  EXPECT_EQ(visits, 5);  // start, after A, after B, after A, end
  EXPECT_GT(run.travelled, 250.0);
  EXPECT_GT(run.revisit_relations, 50u);
}

TEST(SimulatorTest, BuiltinToursKeepClearOfWallsAndObstacles) {
  for (const std::string& name : BuiltinWorldNames()) {
    const BuiltinWorld builtin = *FindBuiltinWorld(name);
    const SegmentWorld world(builtin.walls);
    SimulationOptions options;
    options.laser = LaserPreset(builtin.laser);
    const SimulationResult run = Simulate(world, builtin.tour, options);
    double nearest = 1e9;
    for (const io::StampedPose& p : run.ground_truth) {
      nearest = std::min(nearest, world.Clearance(p.pose.translation()));
    }
    // Room for a robot of 0.3 m radius and some.
    EXPECT_GT(nearest, 0.4) << name;
  }
}

TEST(SimulatorTest, OdometryPresetsAndTheCorridorWorldsDefault) {
  EXPECT_EQ(OdometryPreset("default").heading_bias, OdometryOptions{}.heading_bias);
  const OdometryOptions drift = OdometryPreset("heading-drift");
  EXPECT_GT(drift.heading_bias, 10.0 * std::abs(OdometryOptions{}.heading_bias) + 0.1);
  EXPECT_THROW(OdometryPreset("bad"), std::invalid_argument);
  const BuiltinWorld corridor = *FindBuiltinWorld("corridor");
  EXPECT_EQ(corridor.odometry, "heading-drift");
  EXPECT_EQ(LaserPreset(corridor.laser).beams, 360);
}

TEST(SimulatorTest, RawOdometryDriftsFarFromTheGroundTruthRelations) {
  const SimulationResult& run = OfficeRun();
  std::map<double, geometry::Pose2> odometry_at;
  for (const geometry::SensorFrame& frame : run.log.frames)
    odometry_at[frame.scan.stamp] = frame.odometry;
  double total = 0.0;
  double total_short = 0.0;
  std::size_t short_count = 0;
  for (const eval::Relation& r : run.relations) {
    const geometry::Pose2 estimated =
        geometry::Relative(odometry_at.at(r.stamp1), odometry_at.at(r.stamp2));
    const double error = std::hypot(estimated.x - r.motion.x, estimated.y - r.motion.y);
    total += error;
    if (r.stamp2 - r.stamp1 < 10.0) {
      total_short += error;
      ++short_count;
    }
  }
  const double mean = total / static_cast<double>(run.relations.size());
  std::printf(
      "office odometry: mean relation error %.3f m over %zu relations (short ones %.4f m)\n", mean,
      run.relations.size(), total_short / static_cast<double>(short_count));
  EXPECT_GT(mean, 0.2);
}

TEST(SimulatorTest, SimulatingTheWholeOfficeTourTakesWellUnderTenSeconds) {
  const BuiltinWorld office = OfficeWorld();
  SimulationOptions options;
  options.laser = LaserPreset(office.laser);
  ScratchDirectory directory("timing");
  const auto started = std::chrono::steady_clock::now();
  const SegmentWorld world(office.walls);
  const SimulationResult run = Simulate(world, office.tour, options);
  const auto simulated = std::chrono::steady_clock::now();
  WriteSimulation(directory.path(), run, world, {{"world", "office"}}, false);
  const auto written = std::chrono::steady_clock::now();
  const double simulate_seconds = std::chrono::duration<double>(simulated - started).count();
  const double total_seconds = std::chrono::duration<double>(written - started).count();
  std::printf("office: %zu scans, %.0f s simulated in %.2f s (%.2f s with writing)\n",
              run.log.frames.size(), run.duration, simulate_seconds, total_seconds);
  EXPECT_LT(total_seconds, 10.0);
}

TEST(SimulatorTest, TheSameSeedGivesByteIdenticalFiles) {
  const BuiltinWorld arena = ArenaWorld();
  const SegmentWorld world(arena.walls);
  SimulationOptions options;
  options.laser = LaserPreset(arena.laser);
  options.seed = 77;
  const bool bag = bag::BagWritingAvailable();
  ScratchDirectory first("same_seed_1");
  ScratchDirectory second("same_seed_2");
  ScratchDirectory other("other_seed");
  WriteSimulation(first.path(), Simulate(world, arena.tour, options), world, ToJson(options), bag);
  WriteSimulation(second.path(), Simulate(world, arena.tour, options), world, ToJson(options), bag);
  options.seed = 78;
  WriteSimulation(other.path(), Simulate(world, arena.tour, options), world, ToJson(options), bag);
  std::vector<std::string_view> files{kLogFile, kGroundTruthFile, kRelationsFile, kPictureFile,
                                      kRecordFile};
  if (bag) files.push_back(kBagFile);
  for (const std::string_view file : files) {
    const std::string a = Contents(first.path() / file);
    ASSERT_FALSE(a.empty()) << file;
    EXPECT_TRUE(a == Contents(second.path() / file)) << file << " differs between two runs";
  }
  EXPECT_NE(Contents(first.path() / kLogFile), Contents(other.path() / kLogFile));
  // The noise changes with the seed, the path does not.
  EXPECT_EQ(Contents(first.path() / kGroundTruthFile), Contents(other.path() / kGroundTruthFile));
}

TEST(SimulatorTest, WrittenFilesReadBackAndTheGroundTruthScoresZeroError) {
  const BuiltinWorld arena = ArenaWorld();
  const SegmentWorld world(arena.walls);
  SimulationOptions options;
  options.laser = LaserPreset(arena.laser);
  options.duration = 60.0;
  const SimulationResult run = Simulate(world, arena.tour, options);
  ScratchDirectory directory("read_back");
  const bool bag = bag::BagWritingAvailable();
  WriteSimulation(directory.path(), run, world, {{"world", "arena"}}, bag);

  // The CARMEN log holds every scan, exactly, with its odometry.
  const io::Log log = io::ReadLog(directory.path() / kLogFile);
  ASSERT_EQ(log.frames.size(), run.log.frames.size());
  EXPECT_EQ(log.odometry.size(), run.log.odometry.size());
  for (std::size_t i = 0; i < log.frames.size(); ++i) {
    const geometry::LaserScan& read = log.frames[i].scan;
    const geometry::LaserScan& written = run.log.frames[i].scan;
    ASSERT_NEAR(read.stamp, written.stamp, 1e-6);
    ASSERT_EQ(read.ranges, written.ranges) << "scan " << i;
    ASSERT_NEAR(read.angle_min, written.angle_min, 1e-9);
    ASSERT_NEAR(read.angle_increment, written.angle_increment, 1e-9);
    ASSERT_EQ(read.range_max, written.range_max);
    ASSERT_NEAR(log.frames[i].odometry.x, run.log.frames[i].odometry.x, 1e-6);
  }
  if (bag) {
    const io::Log from_bag = io::ReadLog(directory.path() / kBagFile);
    ASSERT_EQ(from_bag.frames.size(), run.log.frames.size());
    EXPECT_EQ(from_bag.frames.back().scan.ranges, run.log.frames.back().scan.ranges);
    EXPECT_NEAR(from_bag.frames.back().odometry.x, run.log.frames.back().odometry.x, 1e-6);
  }

  // The evaluation of the ground truth against its own relations, through the files.
  const std::vector<io::StampedPose> truth =
      eval::ReadTrajectory(directory.path() / kGroundTruthFile);
  const std::vector<eval::Relation> relations =
      eval::ReadRelations(directory.path() / kRelationsFile);
  ASSERT_EQ(relations.size(), run.relations.size());
  const eval::Report report = eval::Evaluate(truth, relations, eval::EvaluateOptions{});
  EXPECT_EQ(report.used, relations.size());
  EXPECT_LT(report.translational_abs.max, 5e-6);
  EXPECT_LT(report.rotational_abs_deg.max, 1e-3);
}

TEST(SimulatorTest, DurationCutsTheRunAndRatesSetTheMessageCounts) {
  const BuiltinWorld arena = ArenaWorld();
  SimulationOptions options;
  options.laser = LaserPreset(arena.laser);
  options.laser.rate = 7.0;  // not a divisor of the step rate: stamps jitter by ≤ half a step
  options.odometry.rate = 20.0;
  options.duration = 30.0;
  const SimulationResult run = Simulate(SegmentWorld(arena.walls), arena.tour, options);
  EXPECT_DOUBLE_EQ(run.duration, 30.0);
  EXPECT_EQ(run.log.frames.size(), 211u);  // 0 … 30 s at 7 Hz
  EXPECT_EQ(run.log.odometry.size(), 601u);
  EXPECT_EQ(run.ground_truth.size(), run.log.frames.size());
  for (std::size_t i = 0; i < run.log.frames.size(); ++i) {
    const double nominal = options.start_stamp + static_cast<double>(i) / 7.0;
    EXPECT_LE(std::abs(run.log.frames[i].scan.stamp - nominal), 0.005 + 1e-9);
    EXPECT_EQ(run.ground_truth[i].stamp, run.log.frames[i].scan.stamp);
  }
}

TEST(SimulatorTest, RejectsToursItCannotDrive) {
  const SegmentWorld world(std::vector<Segment>{{{0, 0}, {10, 0}}});
  const std::vector<geometry::Point2> open{{1, 1}, {5, 1}};
  SimulationOptions options;
  options.laps = 2;
  EXPECT_THROW(Simulate(world, open, options), std::invalid_argument);
  options.laps = 1;
  EXPECT_THROW(Simulate(world, std::vector<geometry::Point2>{{1, 1}}, options),
               std::invalid_argument);
  options.laser.rate = 500.0;  // faster than the 100 Hz step
  EXPECT_THROW(Simulate(world, open, options), std::invalid_argument);
}

TEST(SimulatorTest, LapsRepeatAClosedTour) {
  const BuiltinWorld arena = ArenaWorld();
  SimulationOptions options;
  options.laser = LaserPreset(arena.laser);
  options.laser.beams = 3;  // the laser does not matter here
  const SimulationResult once = Simulate(SegmentWorld(arena.walls), arena.tour, options);
  options.laps = 2;
  const SimulationResult twice = Simulate(SegmentWorld(arena.walls), arena.tour, options);
  EXPECT_NEAR(twice.travelled, 2.0 * once.travelled, 0.5);
}

}  // namespace
}  // namespace dgmap::sim
