#include "eval/trajectory_io.h"

#include <gtest/gtest.h>
#include <zlib.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>

#include "eval/metric.h"
#include "eval/test_files.h"

namespace dgmap::eval {
namespace {

using testing::ScratchDirectory;

// The message of the io::InputError that `read` throws, or "" when it throws none.
template <typename Read>
std::string InputErrorOf(Read read) {
  try {
    read();
  } catch (const io::InputError& error) {
    return error.what();
  }
  return "";
}

std::string FlaserLine(double stamp, const geometry::Pose2& pose, const geometry::Pose2& odometry) {
  char line[512];
  std::snprintf(line, sizeof line,
                "FLASER 3 1.00 2.00 3.00 %.6f %.6f %.6f %.6f %.6f %.6f %.6f host %.6f\n", pose.x,
                pose.y, pose.theta, odometry.x, odometry.y, odometry.theta, stamp, stamp);
  return line;
}

std::string RobotLaserLine(double stamp, const geometry::Pose2& robot) {
  char line[512];
  // Two beams and one remission; the laser pose differs from the robot pose, which must win.
  std::snprintf(line, sizeof line,
                "ROBOTLASER1 0 -1.57 3.14 1.57 80 0.01 0 2 1.5 2.5 1 0.3 9 9 9 %.6f %.6f %.6f "
                "0 0 0 0 0 %.6f host %.6f\n",
                robot.x, robot.y, robot.theta, stamp, stamp);
  return line;
}

// TUM with a full-precision quaternion, so that its yaw equals the CARMEN theta to rounding.
std::string TumLine(double stamp, const geometry::Pose2& pose) {
  char line[512];
  std::snprintf(line, sizeof line, "%.6f %.17g %.17g 0 0 0 %.17g %.17g\n", stamp, pose.x, pose.y,
                std::sin(pose.theta / 2), std::cos(pose.theta / 2));
  return line;
}

const std::vector<io::StampedPose> kPoses = {{976052896.784509, {0.5, -1.25, 0.1}},
                                             {976052905.167303, {1.5, -1.0, 2.9}},
                                             {976052911.885496, {1.25, 0.75, -2.5}},
                                             {976052913.712702, {0.0, 1.0, -0.75}}};

TEST(ReadTrajectory, ReadsTumWithYawFromTheQuaternion) {
  const ScratchDirectory directory;
  const auto path = directory.Write("a.tum",
                                    "# stamp x y z qx qy qz qw\n"
                                    "\n"
                                    "1.5 2 3 0.7 0 0 0.38268343236 0.92387953251\n"
                                    "  # indented comment\n"
                                    "2.5 -1 0 0 0 0 -1 0\r\n"
                                    "3.5 0 0 0 0 0 0 2\n");
  const auto trajectory = ReadTrajectory(path);
  ASSERT_EQ(trajectory.size(), 3u);
  EXPECT_DOUBLE_EQ(trajectory[0].stamp, 1.5);
  EXPECT_DOUBLE_EQ(trajectory[0].pose.x, 2.0);
  EXPECT_DOUBLE_EQ(trajectory[0].pose.y, 3.0);
  EXPECT_NEAR(trajectory[0].pose.theta, std::numbers::pi / 4, 1e-9);
  EXPECT_NEAR(std::abs(trajectory[1].pose.theta), std::numbers::pi, 1e-12);
  EXPECT_NEAR(trajectory[2].pose.theta, 0.0, 1e-12);  // an unnormalised quaternion is fine
}

TEST(ReadTrajectory, ReadsTheRobotPoseOfCorrectedCarmenLogs) {
  const ScratchDirectory directory;
  const auto path = directory.Write(
      "a.clf", "# CARMEN log\nPARAM robot_length 0.5\nODOM 9 9 9 0 0 0 1.0 host 1.0\n" +
                   FlaserLine(2.0, {1, 2, 0.5}, {7, 7, 7}) + RobotLaserLine(3.0, {4, 5, -0.5}) +
                   "SYNC 4.0 host 4.0\n");
  const auto trajectory = ReadTrajectory(path);
  ASSERT_EQ(trajectory.size(), 2u);
  EXPECT_DOUBLE_EQ(trajectory[0].stamp, 2.0);
  EXPECT_EQ(trajectory[0].pose, (geometry::Pose2{1, 2, 0.5}));
  EXPECT_DOUBLE_EQ(trajectory[1].stamp, 3.0);
  EXPECT_EQ(trajectory[1].pose, (geometry::Pose2{4, 5, -0.5}));
}

TEST(ReadTrajectory, TumAndCarmenOfTheSamePosesGiveIdenticalResults) {
  const ScratchDirectory directory;
  std::string tum = "# TUM\n", carmen = "PARAM x y\n";
  for (const auto& pose : kPoses) {
    tum += TumLine(pose.stamp, pose.pose);
    carmen += FlaserLine(pose.stamp, pose.pose, {});
  }
  const auto from_tum = ReadTrajectory(directory.Write("a.tum", tum));
  const auto from_carmen = ReadTrajectory(directory.Write("a.clf", carmen));
  ASSERT_EQ(from_tum.size(), kPoses.size());
  ASSERT_EQ(from_carmen.size(), kPoses.size());

  const std::vector<Relation> relations = {{kPoses[0].stamp, kPoses[1].stamp, {1, 0.2, 2.7}},
                                           {kPoses[1].stamp, kPoses[3].stamp, {-1, 2, 2.6}},
                                           {kPoses[2].stamp, kPoses[0].stamp, {0.3, 0.1, 0.2}}};
  const Report a = Evaluate(from_tum, relations, {});
  const Report b = Evaluate(from_carmen, relations, {});
  ASSERT_EQ(a.used, 3u);
  ASSERT_EQ(b.used, 3u);
  for (std::size_t i = 0; i < relations.size(); ++i) {
    EXPECT_NEAR(a.per_relation[i].dx, b.per_relation[i].dx, 1e-12);
    EXPECT_NEAR(a.per_relation[i].dy, b.per_relation[i].dy, 1e-12);
    EXPECT_NEAR(a.per_relation[i].dtheta, b.per_relation[i].dtheta, 1e-12);
  }
  EXPECT_NEAR(a.translational_abs.mean, b.translational_abs.mean, 1e-12);
  EXPECT_NEAR(a.rotational_sq_deg2.std, b.rotational_sq_deg2.std, 1e-9);
}

TEST(WriteTum, RoundTripsThroughReadTrajectory) {
  const ScratchDirectory directory;
  const auto path = directory.File("out.tum");
  WriteTum(path, kPoses);
  const auto trajectory = ReadTrajectory(path);
  ASSERT_EQ(trajectory.size(), kPoses.size());
  for (std::size_t i = 0; i < kPoses.size(); ++i) {
    EXPECT_NEAR(trajectory[i].stamp, kPoses[i].stamp, 1e-6);
    EXPECT_NEAR(trajectory[i].pose.x, kPoses[i].pose.x, 1e-6);
    EXPECT_NEAR(trajectory[i].pose.y, kPoses[i].pose.y, 1e-6);
    EXPECT_NEAR(trajectory[i].pose.theta, kPoses[i].pose.theta, 1e-8);
  }
  const std::string text = testing::ReadText(path);
  EXPECT_NE(text.find("976052896.784509 0.500000 -1.250000 0 0 0 "), std::string::npos) << text;
}

TEST(WriteTum, ThrowsWhenTheFileCannotBeWritten) {
  EXPECT_THROW(WriteTum("/nonexistent-directory/out.tum", kPoses), std::runtime_error);
}

TEST(ReadRelations, ReadsStampsTranslationAndYaw) {
  const ScratchDirectory directory;
  const auto path = directory.Write(
      "a.relations",
      "# t1 t2 x y z roll pitch yaw\n"
      "976052905.167303 976052911.885496 -0.056990 -0.128430 0.000000 0.000000 0.000000 "
      "-1.682210\n\n"
      "90.239599 90.719599 0.422330 -0.000750 0 0 0 +0.017260\n");
  const auto relations = ReadRelations(path);
  ASSERT_EQ(relations.size(), 2u);
  EXPECT_DOUBLE_EQ(relations[0].stamp1, 976052905.167303);
  EXPECT_DOUBLE_EQ(relations[0].stamp2, 976052911.885496);
  EXPECT_DOUBLE_EQ(relations[0].motion.x, -0.056990);
  EXPECT_DOUBLE_EQ(relations[0].motion.y, -0.128430);
  EXPECT_DOUBLE_EQ(relations[0].motion.theta, -1.682210);
  EXPECT_DOUBLE_EQ(relations[1].stamp1, 90.239599);
  EXPECT_DOUBLE_EQ(relations[1].motion.theta, 0.017260);
}

TEST(ReadRelations, MalformedLinesNameFileAndLine) {
  const ScratchDirectory directory;
  const auto short_line =
      directory.Write("short.relations", "# c\n1 2 0 0 0 0 0 0\n1 2 3 4 5 6 7\n");
  EXPECT_EQ(
      InputErrorOf([&] { ReadRelations(short_line); }),
      short_line.string() + ":3: relation has 7 fields, needs 8 (t1 t2 x y z roll pitch yaw)");
  const auto bad_number = directory.Write("bad.relations", "1 2 0 0 0 0 0 0\n1 2 0.1x 0 0 0 0 0\n");
  EXPECT_EQ(InputErrorOf([&] { ReadRelations(bad_number); }),
            bad_number.string() + ":2: relation x: '0.1x' is not a number");
  const auto not_finite = directory.Write("nan.relations", "1 2 0 0 0 0 0 nan\n");
  EXPECT_EQ(InputErrorOf([&] { ReadRelations(not_finite); }),
            not_finite.string() + ":1: relation yaw: 'nan' is not a number");
}

TEST(ReadTrajectory, MalformedLinesNameFileAndLine) {
  const ScratchDirectory directory;
  const auto tum = directory.Write("bad.tum", "1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n");
  EXPECT_EQ(InputErrorOf([&] { ReadTrajectory(tum); }),
            tum.string() + ":2: TUM line has 7 fields, needs 8 (stamp x y z qx qy qz qw)");
  const auto tum_field = directory.Write("field.tum", "# x\n1 0 0 0 0 0 0 1\n2 0 y 0 0 0 0 1\n");
  EXPECT_EQ(InputErrorOf([&] { ReadTrajectory(tum_field); }),
            tum_field.string() + ":3: TUM y: 'y' is not a number");
  const auto zero = directory.Write("zero.tum", "1 0 0 0 0 0 0 0\n");
  EXPECT_EQ(InputErrorOf([&] { ReadTrajectory(zero); }),
            zero.string() + ":1: TUM quaternion is zero");

  const auto flaser = directory.Write("short.clf", FlaserLine(1, {}, {}) + "FLASER 3 1 2 3 0 0\n");
  EXPECT_NE(InputErrorOf([&] {
              ReadTrajectory(flaser);
            }).find(flaser.string() + ":2: FLASER line has 7 fields, needs at least 12"),
            std::string::npos);
  const auto beams = directory.Write("beams.clf", "FLASER -3 1 2 3\n");
  EXPECT_EQ(InputErrorOf([&] { ReadTrajectory(beams); }),
            beams.string() + ":1: FLASER beam count: '-3' is not a count");
  const auto garbage = directory.Write("garbage.clf", "PARAM a b\nflaser 1 2\n");
  EXPECT_EQ(InputErrorOf([&] { ReadTrajectory(garbage); }),
            garbage.string() + ":2: 'flaser' starts neither a TUM pose nor a CARMEN message");
}

TEST(ReadTrajectory, MissingFileIsAnInputErrorNamingIt) {
  EXPECT_NE(InputErrorOf([] {
              ReadTrajectory("/nonexistent/trajectory.tum");
            }).find("/nonexistent/trajectory.tum: cannot open"),
            std::string::npos);
}

void WriteGzip(const std::filesystem::path& path, const std::string& text) {
  gzFile file = gzopen(path.c_str(), "wb");
  ASSERT_NE(file, nullptr);
  ASSERT_EQ(gzwrite(file, text.data(), static_cast<unsigned>(text.size())), int(text.size()));
  gzclose(file);
}

TEST(ReadOdometry, PrefersOdomLinesAndSortsByStamp) {
  const ScratchDirectory directory;
  const std::string log = "ODOM 1 2 0.5 0 0 0 2.0 host 2.0\n" +
                          FlaserLine(1.5, {9, 9, 0}, {8, 8, 0}) +
                          "ODOM 0 0 0.25 0 0 0 1.0 host 1.0\n";
  const auto path = directory.File("log.clf.gz");
  WriteGzip(path, log);
  const auto odometry = ReadOdometry(path);
  ASSERT_EQ(odometry.size(), 2u);
  EXPECT_DOUBLE_EQ(odometry[0].stamp, 1.0);
  EXPECT_EQ(odometry[0].pose, (geometry::Pose2{0, 0, 0.25}));
  EXPECT_DOUBLE_EQ(odometry[1].stamp, 2.0);
  EXPECT_EQ(odometry[1].pose, (geometry::Pose2{1, 2, 0.5}));
}

TEST(ReadOdometry, TruncatedGzipIsAnError) {
  const ScratchDirectory directory;
  std::string log;
  for (int i = 0; i < 2000; ++i) log += "ODOM " + std::to_string(i) + " 0 0 0 0 0 1.0 host 1.0\n";
  const auto whole = directory.File("whole.clf.gz");
  WriteGzip(whole, log);
  const std::string bytes = testing::ReadText(whole);
  const auto cut = directory.Write("cut.clf.gz", bytes.substr(0, bytes.size() / 2));
  EXPECT_NE(InputErrorOf([&] { ReadOdometry(cut); }).find(cut.string() + ":"), std::string::npos);
}

TEST(ReadOdometry, FallsBackToTheFlaserOdometrySlot) {
  const ScratchDirectory directory;
  const auto path = directory.Write(
      "log.clf", FlaserLine(1.0, {9, 9, 0}, {1, 2, 0.3}) + FlaserLine(2.0, {9, 9, 0}, {2, 3, 0.4}));
  const auto odometry = ReadOdometry(path);
  ASSERT_EQ(odometry.size(), 2u);
  EXPECT_EQ(odometry[1].pose, (geometry::Pose2{2, 3, 0.4}));
}

TEST(ReadOdometry, LogWithoutOdometryIsAnError) {
  const ScratchDirectory directory;
  const auto path = directory.Write("log.clf", "PARAM a b\n");
  EXPECT_EQ(InputErrorOf([&] { ReadOdometry(path); }),
            path.string() + ": no ODOM, FLASER or ROBOTLASER1 lines: no odometry");
}

TEST(ReadTrajectory, ReadsGzipAndVeryLongLines) {
  const ScratchDirectory directory;
  // 5000 beams: longer than the reader's buffer.
  std::string line = "FLASER 5000";
  for (int i = 0; i < 5000; ++i) line += " 12.345";
  line += " 1 2 0.5 0 0 0 7.5 host 7.5\n";
  const auto path = directory.File("long.clf.gz");
  WriteGzip(path, line + line);
  const auto trajectory = ReadTrajectory(path);
  ASSERT_EQ(trajectory.size(), 2u);
  EXPECT_EQ(trajectory[1].pose, (geometry::Pose2{1, 2, 0.5}));
  EXPECT_DOUBLE_EQ(trajectory[1].stamp, 7.5);
}

}  // namespace
}  // namespace dgmap::eval
