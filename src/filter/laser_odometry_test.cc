#include "filter/laser_odometry.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <optional>
#include <vector>

#include "filter/slam_session.h"
#include "testing/synthetic_room.h"

namespace dgmap::filter {
namespace {

using geometry::Pose2;

struct Drive {
  std::vector<geometry::SensorFrame> frames;
  std::vector<Pose2> truth;
};

// Frames every `step` along `walls` with odometry that turns `turn_error` too much per radian and
// drifts `heading_bias` radians per metre: a heading that goes far off.
Drive MakeDrive(const std::vector<testing::Segment>& walls, Pose2 start, Pose2 step, int count,
                double turn_error, double heading_bias) {
  Drive drive;
  Pose2 truth = start, odometry = start;
  for (int i = 0; i < count; ++i) {
    if (i > 0) {
      truth = geometry::Compose(truth, step);
      odometry = geometry::Compose(
          odometry, {step.x, step.y, step.theta * (1.0 + turn_error) + heading_bias * step.x});
    }
    drive.frames.push_back({testing::SimulateScan(walls, truth, 181, 0.1 * i), odometry});
    drive.truth.push_back(truth);
  }
  return drive;
}

double HeadingError(const Pose2& a, const Pose2& b) { return std::abs(geometry::NormalizeAngle(a.theta - b.theta)); }

TEST(LaserOdometry, HoldsTheHeadingWhereTheWheelsLoseIt) {
  // Round the room: 200 frames, 0.1 m and 6° each, odometry 10 % over in turns and 3°/m off.
  const Drive drive = MakeDrive(testing::Room(), {-1.0, -0.5, 0.0}, {0.1, 0.0, 2.0 * std::numbers::pi / 60.0},
                                200, 0.10, 0.05);
  LaserOdometry front_end({.enabled = true}, {}, {}, {.delta = 0.05});
  double worst_front_end = 0.0, worst_odometry = 0.0;
  int matched = 0;
  for (std::size_t i = 0; i < drive.frames.size(); ++i) {
    const LaserOdometryStep step = front_end.Add(drive.frames[i]);
    matched += step.matched ? 1 : 0;
    worst_front_end = std::max(worst_front_end, HeadingError(step.pose, drive.truth[i]));
    worst_odometry = std::max(worst_odometry, HeadingError(drive.frames[i].odometry, drive.truth[i]));
  }
  EXPECT_EQ(matched, 199);
  // Radians over 20 m and three turns: the wheels are lost, the front end drifts a little (the
  // hill climbing stops within its last step of the optimum, on the side it came from).
  EXPECT_GT(worst_odometry, 1.0);
  EXPECT_LT(worst_front_end, 0.1);
}

// A real-time front end that fell behind hands over frames without their scans: before the first
// scan the wheel odometry is the front end's frame; after it, such a frame moves by the wheels alone
// with all of their noise left, and the next scan's match takes the heading back.
TEST(LaserOdometry, FramesWithoutScansMoveByTheWheelsAndTheNextMatchHolds) {
  const Drive drive = MakeDrive(testing::Room(), {-1.0, -0.5, 0.0}, {0.1, 0.0, 2.0 * std::numbers::pi / 60.0},
                                200, 0.10, 0.05);
  LaserOdometry front_end({.enabled = true}, {}, {}, {.delta = 0.05});
  EXPECT_FALSE(front_end.AddOdometry(drive.frames[0].odometry).has_value());
  double worst = 0.0;
  int matched = 0, without_scans = 0;
  LaserOdometryStep previous = front_end.Add(drive.frames[1]);
  EXPECT_EQ(previous.pose, drive.frames[1].odometry);
  for (std::size_t i = 2; i < drive.frames.size(); ++i) {
    if (i % 4 == 0) {
      const std::optional<LaserOdometryStep> step = front_end.AddOdometry(drive.frames[i].odometry);
      ASSERT_TRUE(step.has_value());
      const Pose2 wheels = geometry::Relative(drive.frames[i - 1].odometry, drive.frames[i].odometry);
      const Pose2 moved = geometry::Relative(previous.pose, step->pose);
      EXPECT_NEAR(moved.x, wheels.x, 1e-12);
      EXPECT_NEAR(moved.theta, wheels.theta, 1e-12);
      EXPECT_GT(step->increment_covariance[2][2], 0.0);
      EXPECT_FALSE(step->matched);
      previous = *step;
      ++without_scans;
    } else {
      previous = front_end.Add(drive.frames[i]);
      matched += previous.matched ? 1 : 0;
      worst = std::max(worst, HeadingError(previous.pose, drive.truth[i]));
    }
  }
  EXPECT_EQ(without_scans, 49);
  EXPECT_EQ(matched, 149);
  EXPECT_LT(worst, 0.1);
}

TEST(LaserOdometry, KeepsTheWheelsAlongAFeaturelessCorridorAndTheLaserAcrossIt) {
  const std::vector<testing::Segment> corridor = {{{-50, -1}, {50, -1}}, {{-50, 1}, {50, 1}}};
  // Straight down the middle; the odometry reports 5 % too far and drifts 3°/m to the left.
  Drive drive = MakeDrive(corridor, {-10.0, 0.0, 0.0}, {0.1, 0.0, 0.0}, 150, 0.0, 0.05);
  for (geometry::SensorFrame& frame : drive.frames) {
    const Pose2 from_start = geometry::Relative(drive.frames.front().odometry, frame.odometry);
    frame.odometry = geometry::Compose(drive.frames.front().odometry,
                                       {1.05 * from_start.x, from_start.y, from_start.theta});
  }
  LaserOdometry front_end({.enabled = true}, {}, {}, {.delta = 0.05});
  LaserOdometryStep last;
  matching::Matrix3 along{}, across{};
  for (std::size_t i = 0; i < drive.frames.size(); ++i) {
    last = front_end.Add(drive.frames[i]);
    if (i > 0) {
      along = matching::Add(along, matching::Diagonal(last.increment_covariance[0][0], 0, 0));
      across = matching::Add(across, matching::Diagonal(0, last.increment_covariance[1][1], last.increment_covariance[2][2]));
    }
  }
  const Pose2& truth = drive.truth.back();
  const Pose2 odometry = drive.frames.back().odometry;
  // The laser pins the side and the heading (to a drift of a few centimetres per metre) …
  EXPECT_LT(std::abs(last.pose.y - truth.y), 0.2 * std::abs(odometry.y - truth.y));
  EXPECT_LT(HeadingError(last.pose, truth), 0.05 * HeadingError(odometry, truth));
  // … and the wheels say how far: nothing in the scans says otherwise.
  const double travelled = last.pose.x - drive.truth.front().x;
  EXPECT_NEAR(travelled, 1.05 * (truth.x - drive.truth.front().x), 0.15);
  // The increments' noise: the motion model's along the corridor, far less across it.
  EXPECT_GT(along[0][0], 5.0 * across[1][1]);
}

// The heading check (the default): the filter keeps the wheels, bit for bit, while their heading
// agrees with the scans within the motion model's noise, and takes the front end once it does not.
TEST(LaserOdometry, HeadingCheckKeepsGoodWheelsAndTakesOverFromDriftingOnes) {
  const auto run = [](const std::vector<testing::Segment>& walls, Pose2 start, Pose2 step,
                      double turn_error, double heading_bias) {
    const Drive drive = MakeDrive(walls, start, step, 150, turn_error, heading_bias);
    LaserOdometry front_end({}, {}, {}, {.delta = 0.05});
    std::vector<LaserOdometryStep> steps;
    for (const geometry::SensorFrame& frame : drive.frames) steps.push_back(front_end.Add(frame));
    return std::pair{drive, steps};
  };
  // Round the room with the simulated office's odometry errors (2 % in turns, 0.3°/m): never
  // engaged.
  {
    const auto [drive, steps] = run(testing::Room(), {-1.0, -0.5, 0.0},
                                    {0.1, 0.0, 2.0 * std::numbers::pi / 60.0}, 0.02, 0.005);
    for (std::size_t i = 0; i < steps.size(); ++i) {
      EXPECT_FALSE(steps[i].engaged) << i;
      EXPECT_EQ(steps[i].filter_odometry, drive.frames[i].odometry) << i;
    }
  }
  // Down a corridor with the corridor world's heading drift (0.4 rad per metre): engaged after the
  // check's 1 m, from where the filter's odometry moves as the front end does, continued from the
  // wheels' pose.
  const std::vector<testing::Segment> corridor = {{{-50, -1}, {50, -1}}, {{-50, 1}, {50, 1}}};
  const auto [drive, steps] = run(corridor, {-10.0, 0.0, 0.0}, {0.1, 0.0, 0.0}, 0.04, 0.4);
  std::size_t engaged = steps.size();
  for (std::size_t i = 0; i < steps.size() && engaged == steps.size(); ++i)
    if (steps[i].engaged_now) engaged = i;
  ASSERT_GE(engaged, 10u);  // 1 m at 0.1 m a frame
  ASSERT_LE(engaged, 20u);
  EXPECT_EQ(steps[engaged - 1].filter_odometry, drive.frames[engaged - 1].odometry);
  double worst = 0.0;
  for (std::size_t i = engaged; i < steps.size(); ++i) {
    EXPECT_TRUE(steps[i].engaged);
    EXPECT_EQ(steps[i].engaged_now, i == engaged);
    const Pose2 filter = geometry::Relative(steps[i - 1].filter_odometry, steps[i].filter_odometry);
    const Pose2 front_end = geometry::Relative(steps[i - 1].pose, steps[i].pose);
    EXPECT_NEAR(filter.x, front_end.x, 1e-9);
    EXPECT_NEAR(filter.y, front_end.y, 1e-9);
    EXPECT_NEAR(filter.theta, front_end.theta, 1e-9);
    worst =
        std::max(worst, HeadingError(geometry::Relative(drive.truth[engaged - 1], drive.truth[i]),
                                     geometry::Relative(steps[engaged - 1].filter_odometry,
                                                        steps[i].filter_odometry)));
  }
  EXPECT_LT(worst, 0.1);  // the wheels: radians
}

// Where the scans see nothing (open space, every beam at its maximum range), they cannot contradict
// the wheels, however far off these are: the check stays quiet and the filter keeps the wheels.
TEST(LaserOdometry, HeadingCheckFallsBackToTheWheelsWhereTheScansSeeNothing) {
  const Drive drive = MakeDrive({}, {0.0, 0.0, 0.0}, {0.1, 0.0, 0.02}, 100, 0.04, 0.4);
  LaserOdometry front_end({}, {}, {}, {.delta = 0.05});
  for (std::size_t i = 0; i < drive.frames.size(); ++i) {
    const LaserOdometryStep step = front_end.Add(drive.frames[i]);
    EXPECT_FALSE(step.engaged) << i;
    EXPECT_EQ(step.filter_odometry, drive.frames[i].odometry) << i;
  }
}

// A drive around the room, and the session's options with laser odometry, for the two tests below.
Drive RoomDrive() {
  return MakeDrive(testing::Room(), {-1.0, -0.5, 0.0}, {0.1, 0.0, 2.0 * std::numbers::pi / 60.0},
                   120, 0.10, 0.05);
}

SlamOptions LaserOdometryOptions() {
  SlamOptions options;
  options.filter.particles = 6;
  options.grid = {.delta = 0.05};
  options.laser_odometry.enabled = true;
  return options;
}

// The best trajectory of two sessions fed the same drive; a frame for which `dropped` holds reaches
// the session as odometry only (its scan dropped).
std::vector<std::vector<StampedFramePose>> TwoRuns(const SlamOptions& options, const Drive& drive,
                                                   bool (*dropped)(std::size_t frame)) {
  std::vector<std::vector<StampedFramePose>> runs;
  for (int run = 0; run < 2; ++run) {
    InProcessBackend backend;
    SlamSession session(options, backend);
    for (std::size_t i = 0; i < drive.frames.size(); ++i) {
      const geometry::SensorFrame& frame = drive.frames[i];
      if (dropped(i)) {
        session.AddOdometry(frame.scan.stamp, frame.odometry);
      } else {
        session.Add(frame);
      }
    }
    runs.push_back(session.BestTrajectory());
  }
  return runs;
}

TEST(SlamSession, LaserOdometryGivesTheSameBitsTwice) {
  const Drive drive = RoomDrive();
  const auto runs = TwoRuns(LaserOdometryOptions(), drive, [](std::size_t) { return false; });
  ASSERT_EQ(runs[0].size(), runs[1].size());
  double worst = 0.0;
  for (std::size_t i = 0; i < runs[0].size(); ++i) {
    EXPECT_EQ(runs[0][i].pose, runs[1][i].pose) << i;
    worst = std::max(worst, HeadingError(runs[0][i].pose, drive.truth[i]));
  }
  EXPECT_LT(worst, 0.03);
}

// With scans dropped (the first two and every fifth, as a real-time replay that fell behind does),
// the session with laser odometry and matched poses between updates is still the same bits twice
// and still holds the heading.
TEST(SlamSession, LaserOdometryWithDroppedScansGivesTheSameBitsTwice) {
  const Drive drive = RoomDrive();
  SlamOptions options = LaserOdometryOptions();
  options.trajectory.between_updates = BetweenUpdates::kMatched;
  const auto runs = TwoRuns(options, drive, [](std::size_t i) { return i < 2 || i % 5 == 0; });
  ASSERT_EQ(runs[0].size(), drive.frames.size());
  ASSERT_EQ(runs[0].size(), runs[1].size());
  double worst = 0.0;
  for (std::size_t i = 0; i < runs[0].size(); ++i) {
    EXPECT_EQ(runs[0][i].pose, runs[1][i].pose) << i;
    // From the first update on (the motion before it, sampled without a scan, turns the whole map).
    if (i >= 2)
      worst = std::max(worst, HeadingError(geometry::Relative(runs[0][2].pose, runs[0][i].pose),
                                           geometry::Relative(drive.truth[2], drive.truth[i])));
  }
  EXPECT_LT(worst, 0.05);
}

}  // namespace
}  // namespace dgmap::filter
