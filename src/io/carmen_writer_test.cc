#include "io/carmen_writer.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include "io/carmen_reader.h"
#include "io/io_test_util.h"

namespace dgmap::io {
namespace {

using ::testing::HasSubstr;
using testing::ReadFile;
using testing::ScratchDirectory;
using ::testing::Not;
using ::testing::StartsWith;

constexpr double kPi = std::numbers::pi;

// A log whose scans have `beams` beams from angle_min in steps of increment.
Log MakeLog(std::size_t beams, double angle_min, double increment, double range_max = 80.0) {
  Log log;
  log.source = "test";
  for (int i = 0; i < 4; ++i) {
    geometry::SensorFrame frame;
    frame.scan.stamp = 1000.0 + 0.125 * i + 1e-6;
    frame.scan.angle_min = angle_min;
    frame.scan.angle_increment = increment;
    frame.scan.range_max = range_max;
    for (std::size_t b = 0; b < beams; ++b) {
      frame.scan.ranges.push_back(0.1f * static_cast<float>(b % 97) +
                                  0.013f * static_cast<float>(i));
    }
    frame.odometry = {0.5 * i, -0.25 * i, 0.1 * i - 3.1};
    log.logged_poses.push_back({1.0 + i, 2.0, -0.2 * i});
    log.frames.push_back(frame);
  }
  for (int i = 0; i < 9; ++i) log.odometry.push_back({999.95 + 0.06 * i, {0.1 * i, 0.0, 0.01 * i}});
  return log;
}

void ExpectSameFrames(const Log& written, const Log& read, bool logged_poses_kept = true) {
  ASSERT_EQ(read.frames.size(), written.frames.size());
  for (std::size_t i = 0; i < written.frames.size(); ++i) {
    const geometry::LaserScan& a = written.frames[i].scan;
    const geometry::LaserScan& b = read.frames[i].scan;
    EXPECT_NEAR(b.stamp, a.stamp, 1e-7);
    EXPECT_EQ(b.ranges, a.ranges);  // lossless
    EXPECT_NEAR(b.angle_min, a.angle_min, 1e-12);
    EXPECT_NEAR(b.angle_increment, a.angle_increment, 1e-12);
    EXPECT_EQ(b.range_max, a.range_max);
    EXPECT_NEAR(b.mount.x, a.mount.x, 2e-6);
    EXPECT_NEAR(b.mount.y, a.mount.y, 2e-6);
    EXPECT_NEAR(b.mount.theta, a.mount.theta, 2e-6);
    EXPECT_NEAR(read.frames[i].odometry.x, written.frames[i].odometry.x, 1e-6);
    EXPECT_NEAR(read.frames[i].odometry.y, written.frames[i].odometry.y, 1e-6);
    EXPECT_NEAR(read.frames[i].odometry.theta, written.frames[i].odometry.theta, 1e-6);
    if (logged_poses_kept) {
      ASSERT_EQ(read.logged_poses.size(), written.frames.size());
      EXPECT_NEAR(read.logged_poses[i].x, written.logged_poses[i].x, 1e-6);
      EXPECT_NEAR(read.logged_poses[i].theta, written.logged_poses[i].theta, 1e-6);
    }
  }
  ASSERT_EQ(read.odometry.size(), written.odometry.size());
  for (std::size_t i = 0; i < written.odometry.size(); ++i) {
    EXPECT_NEAR(read.odometry[i].stamp, written.odometry[i].stamp, 1e-7);
    EXPECT_NEAR(read.odometry[i].pose.x, written.odometry[i].pose.x, 1e-6);
    EXPECT_NEAR(read.odometry[i].pose.theta, written.odometry[i].pose.theta, 1e-6);
  }
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

TEST(WriteCarmenLog, FlaserRoundTripIsLossless) {
  ScratchDirectory directory;
  const Log log = MakeLog(180, -kPi / 2, kPi / 179);
  for (const char* name : {"log.clf", "log.clf.gz"}) {
    WriteCarmenLog(directory / name, log);
    ExpectSameFrames(log, ReadCarmenLog(directory / name));
  }
  // The gzip file really is compressed, and the plain one is FLASER with the 80 m range PARAM.
  EXPECT_THAT(ReadFile(directory / "log.clf.gz"), StartsWith("\x1f\x8b"));
  const std::vector<std::string> lines = Lines(ReadFile(directory / "log.clf"));
  EXPECT_THAT(lines[1], StartsWith("PARAM robot_front_laser_max 80 "));
  std::size_t flaser = 0, odom = 0;
  for (const std::string& line : lines) {
    flaser += line.starts_with("FLASER 180 ");
    odom += line.starts_with("ODOM ");
  }
  EXPECT_EQ(flaser, 4u);
  EXPECT_EQ(odom, 9u);
}

TEST(WriteCarmenLog, FieldOfViewParamOnlyWhenTheReaderWouldNotGiveTheLayout) {
  ScratchDirectory directory;
  // 180 beams one degree apart, centred: what the reader gives 180 FLASER beams without a PARAM.
  const Log centred = MakeLog(180, -kPi / 2 + kPi / 360, kPi / 180);
  WriteCarmenLog(directory / "centred.clf", centred);
  EXPECT_THAT(ReadFile(directory / "centred.clf"), Not(HasSubstr("robot_front_laser_fov")));
  ExpectSameFrames(centred, ReadCarmenLog(directory / "centred.clf"));
  // 180 beams over 180° (a converted bag's layout) need the PARAM line to read back as written.
  const Log spread = MakeLog(180, -kPi / 2, kPi / 179);
  WriteCarmenLog(directory / "spread.clf", spread);
  EXPECT_THAT(ReadFile(directory / "spread.clf"), HasSubstr("PARAM robot_front_laser_fov 180 "));
  ExpectSameFrames(spread, ReadCarmenLog(directory / "spread.clf"));
}

TEST(WriteCarmenLog, OtherFieldOfViewAndRangeGoIntoParamLines) {
  ScratchDirectory directory;
  const Log log = MakeLog(361, -135 * kPi / 180, 0.75 * kPi / 180, 30.0);
  WriteCarmenLog(directory / "log.clf", log);
  const std::string text = ReadFile(directory / "log.clf");
  EXPECT_THAT(text, HasSubstr("PARAM robot_front_laser_fov 270"));
  EXPECT_THAT(text, HasSubstr("PARAM robot_front_laser_max 30 "));
  EXPECT_THAT(text, HasSubstr("\nFLASER 361 "));
  const Log read = ReadCarmenLog(directory / "log.clf");
  ASSERT_EQ(read.frames.size(), 4u);
  EXPECT_NEAR(read.frames[0].scan.angle_min, log.frames[0].scan.angle_min, 1e-12);
  EXPECT_NEAR(read.frames[0].scan.angle_increment, log.frames[0].scan.angle_increment, 1e-12);
  EXPECT_EQ(read.frames[0].scan.range_max, 30.0);
}

TEST(WriteCarmenLog, AsymmetricLayoutOrMountGivesRobotLaser) {
  ScratchDirectory directory;
  Log log = MakeLog(100, -1.0, 0.02);  // -1.0 .. +0.98: not symmetric
  log.frames[2].scan.mount = {0.2, -0.1, 0.05};
  WriteCarmenLog(directory / "log.clf", log);
  const std::string text = ReadFile(directory / "log.clf");
  EXPECT_THAT(text, Not(HasSubstr("FLASER")));
  EXPECT_THAT(text, HasSubstr("\nROBOTLASER1 0 -1 "));
  // ROBOTLASER1 has a single pose, the odometry, so the logged poses do not survive.
  const Log read = ReadCarmenLog(directory / "log.clf");
  ExpectSameFrames(log, read, false);
  for (std::size_t i = 0; i < read.frames.size(); ++i) {
    EXPECT_NEAR(read.logged_poses[i].x, log.frames[i].odometry.x, 1e-6);
  }
}

TEST(WriteCarmenLog, MirroredLaserRoundTrips) {
  ScratchDirectory directory;
  Log log = MakeLog(181, -kPi / 2, kPi / 180);
  for (geometry::SensorFrame& frame : log.frames) geometry::MirrorUpsideDown(frame.scan);
  WriteCarmenLog(directory / "log.clf", log);
  ExpectSameFrames(log, ReadCarmenLog(directory / "log.clf"), false);
}

TEST(WriteCarmenLog, InfiniteAndNanRangesStayInvalid) {
  ScratchDirectory directory;
  Log log = MakeLog(180, -kPi / 2, kPi / 179);
  log.frames[0].scan.ranges[0] = std::numeric_limits<float>::infinity();
  log.frames[0].scan.ranges[1] = std::numeric_limits<float>::quiet_NaN();
  WriteCarmenLog(directory / "log.clf", log);
  const Log read = ReadCarmenLog(directory / "log.clf");
  EXPECT_EQ(read.frames[0].scan.ranges[0], 80.0f);  // "no return"
  EXPECT_EQ(read.frames[0].scan.ranges[1], 0.0f);
  EXPECT_FALSE(read.frames[0].scan.is_valid(0));
  EXPECT_FALSE(read.frames[0].scan.is_valid(1));
}

TEST(WriteCarmenLog, UnlimitedRangeAndNoOdometryRoundTrip) {
  ScratchDirectory directory;
  Log log = MakeLog(180, -kPi / 2, kPi / 179, std::numeric_limits<double>::infinity());
  log.odometry.clear();
  log.frames[1].scan.ranges[5] = std::numeric_limits<float>::infinity();
  WriteCarmenLog(directory / "log.clf", log);
  const std::string text = ReadFile(directory / "log.clf");
  EXPECT_THAT(text, Not(HasSubstr("PARAM")));
  EXPECT_THAT(text, HasSubstr("ROBOTLASER1 "));
  ExpectSameFrames(log, ReadCarmenLog(directory / "log.clf"), false);
}

TEST(WriteCarmenLog, EmptyLogHasNoParamLines) {
  ScratchDirectory directory;
  WriteCarmenLog(directory / "empty.clf", Log{});
  EXPECT_EQ(Lines(ReadFile(directory / "empty.clf")).size(), 1u);  // the comment only
}

TEST(WriteCarmenLog, UsesOdometryWhenThereAreNoLoggedPoses) {
  ScratchDirectory directory;
  Log log = MakeLog(180, -kPi / 2, kPi / 179);
  log.logged_poses.clear();
  WriteCarmenLog(directory / "log.clf", log);
  const Log read = ReadCarmenLog(directory / "log.clf");
  EXPECT_NEAR(read.logged_poses[3].x, log.frames[3].odometry.x, 1e-6);
  log.logged_poses.resize(2);
  EXPECT_THROW(WriteCarmenLog(directory / "bad.clf", log), std::invalid_argument);
}

TEST(WriteCorrectedCarmenLog, PutsCorrectedPosesInThePoseSlot) {
  ScratchDirectory directory;
  const Log log = MakeLog(180, -kPi / 2, kPi / 179);
  // Corrected poses for frames 3, 0 and 1 (any order); frame 2 has none and is left out.
  const std::vector<StampedPose> corrected = {{log.frames[3].scan.stamp, {7, 8, 0.9}},
                                              {log.frames[0].scan.stamp, {1, 1, 0.1}},
                                              {log.frames[1].scan.stamp + 2e-7, {2, 2, 0.2}}};
  const auto path = directory / "corrected.clf";
  WriteCorrectedCarmenLog(path, log, corrected);
  const std::string text = ReadFile(path);
  EXPECT_THAT(text, HasSubstr(" 7.000000 8.000000 0.900000 1.500000 -0.750000 -2.800000 "
                              "1000.375001 dgmap 1000.375001\n"));
  const Log read = ReadCarmenLog(path);
  ASSERT_EQ(read.frames.size(), 3u);
  EXPECT_NEAR(read.frames[2].scan.stamp, log.frames[3].scan.stamp, 1e-7);
  EXPECT_EQ(read.logged_poses[0], (geometry::Pose2{1, 1, 0.1}));
  EXPECT_EQ(read.logged_poses[2], (geometry::Pose2{7, 8, 0.9}));
  EXPECT_NEAR(read.frames[2].odometry.theta, log.frames[3].odometry.theta, 1e-6);
  EXPECT_EQ(read.odometry.size(), log.odometry.size());

  // ODOM lines are interleaved by stamp.
  double previous = 0.0;
  for (const std::string& line : Lines(text)) {
    if (line.starts_with("#") || line.starts_with("PARAM")) continue;
    std::istringstream fields(line);
    std::vector<std::string> tokens;
    for (std::string token; fields >> token;) tokens.push_back(token);
    const double stamp = std::stod(tokens[tokens.size() - 3]);
    EXPECT_GE(stamp, previous) << line.substr(0, 40);
    previous = stamp;
  }

  const std::vector<StampedPose> stray = {{5.0, {0, 0, 0}}};
  EXPECT_THROW(WriteCorrectedCarmenLog(directory / "stray.clf", log, stray), std::invalid_argument);
  EXPECT_FALSE(std::filesystem::exists(directory / "stray.clf"));
}

TEST(WriteCarmenLog, FailsNamingThePathAndLeavesNoPartialFile) {
  ScratchDirectory directory;
  const Log log = MakeLog(180, -kPi / 2, kPi / 179);
  const auto path = directory / "no_such_directory" / "log.clf";
  try {
    WriteCarmenLog(path, log);
    ADD_FAILURE() << "no error";
  } catch (const std::runtime_error& error) {
    EXPECT_THAT(error.what(), HasSubstr(path.string()));
  }
  // Only the final file remains after a successful write: no temporary files.
  WriteCarmenLog(directory / "log.clf", log);
  std::size_t files = 0;
  for ([[maybe_unused]] const auto& entry : std::filesystem::directory_iterator(directory.path())) {
    ++files;
  }
  EXPECT_EQ(files, 1u);
}

}  // namespace
}  // namespace dgmap::io
