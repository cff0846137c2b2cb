#include "io/carmen_reader.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <iomanip>
#include <numbers>
#include <sstream>
#include <string>

#include "io/io_test_util.h"

namespace dgmap::io {
namespace {

using ::testing::HasSubstr;
using testing::ReadFile;
using testing::ScratchDirectory;
using testing::WriteFile;
using testing::WriteGzipFile;

constexpr double kPi = std::numbers::pi;

// "FLASER n r... x y theta odom_x odom_y odom_theta ipc host logger" with ranges 1.5, 2.5, ....
// (Streams rather than string concatenation: GCC 12 gives false -Wrestrict on `" " + string`.)
std::string Flaser(int beams, double stamp, const std::string& poses = "1 2 0.5 0.1 0.2 0.3") {
  std::ostringstream line;
  line << std::fixed << std::setprecision(6) << "FLASER " << beams;
  for (int i = 0; i < beams; ++i) line << " " << i + 1 << ".5";
  line << " " << poses << " " << stamp << " host " << stamp << "\n";
  return line.str();
}

std::string Odom(double x, double y, double theta, double stamp) {
  std::ostringstream line;
  line << std::fixed << std::setprecision(6) << "ODOM " << x << " " << y << " " << theta
       << " 0 0 0 " << stamp << " host " << stamp << "\n";
  return line.str();
}

// Reads `text` as a log file and returns the InputError's message ("" when none was thrown).
std::string ErrorFor(const std::string& text, const CarmenOptions& options = {}) {
  ScratchDirectory directory;
  const auto path = directory / "bad.clf";
  WriteFile(path, text);
  try {
    ReadCarmenLog(path, options);
  } catch (const InputError& error) {
    return error.what();
  }
  return "";
}

TEST(ReadCarmenLog, FlaserDefaultLayoutSpansMinus90ToPlus90Inclusive) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  WriteFile(path, Flaser(181, 100.25) + Flaser(5, 100.5));
  const Log log = ReadCarmenLog(path);
  ASSERT_EQ(log.frames.size(), 2u);
  const geometry::LaserScan& scan = log.frames[0].scan;
  ASSERT_EQ(scan.beam_count(), 181u);
  EXPECT_DOUBLE_EQ(scan.angle_min, -kPi / 2);
  EXPECT_DOUBLE_EQ(scan.angle_increment, kPi / 180);
  EXPECT_NEAR(scan.beam_angle(180), kPi / 2, 1e-12);
  EXPECT_EQ(scan.range_min, 0.0);
  EXPECT_EQ(scan.range_max, 80.0);
  EXPECT_EQ(scan.mount, geometry::Pose2{});
  EXPECT_FLOAT_EQ(scan.ranges[0], 1.5f);
  EXPECT_FLOAT_EQ(scan.ranges[180], 181.5f);
  EXPECT_DOUBLE_EQ(scan.stamp, 100.25);
  EXPECT_DOUBLE_EQ(log.frames[1].scan.angle_increment, kPi / 4);
  // x y theta is the logged pose, odom_x odom_y odom_theta the odometry.
  ASSERT_EQ(log.logged_poses.size(), 2u);
  EXPECT_EQ(log.logged_poses[0], (geometry::Pose2{1, 2, 0.5}));
  EXPECT_EQ(log.frames[0].odometry, (geometry::Pose2{0.1, 0.2, 0.3}));
  EXPECT_EQ(log.source, path.string());
  EXPECT_TRUE(log.odometry.empty());
}

TEST(ReadCarmenLog, FlaserWithAnEvenBeamCountIsAHalfCircleScannerWithoutItsLastBeam) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  WriteFile(path, Flaser(180, 1.0) + Flaser(360, 2.0));
  const Log log = ReadCarmenLog(path);
  // 180 beams: one degree apart, centred, −89.5° … +89.5°.
  const geometry::LaserScan& sick = log.frames[0].scan;
  EXPECT_DOUBLE_EQ(sick.angle_increment, kPi / 180);
  EXPECT_DOUBLE_EQ(sick.angle_min, -kPi / 2 + kPi / 360);
  EXPECT_NEAR(sick.beam_angle(179), kPi / 2 - kPi / 360, 1e-12);
  // 360 beams: half a degree apart, −89.75° … +89.75°.
  const geometry::LaserScan& fine = log.frames[1].scan;
  EXPECT_DOUBLE_EQ(fine.angle_increment, kPi / 360);
  EXPECT_NEAR(fine.beam_angle(0) + fine.beam_angle(359), 0.0, 1e-12);
  EXPECT_NEAR(fine.beam_angle(0), -kPi / 2 + kPi / 720, 1e-12);
}

TEST(ReadCarmenLog, BeamLayoutOverrideReplacesParamAndDeclaredLayouts) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  WriteFile(path, "PARAM robot_front_laser_fov 100 0 host 0\n" + Flaser(180, 1.0));
  CarmenOptions options;
  options.layout = BeamLayoutOverride{BeamLayoutOverride::Kind::kHalfCircle, 0.0};
  const geometry::LaserScan half = ReadCarmenLog(path, options).frames[0].scan;
  EXPECT_DOUBLE_EQ(half.angle_increment, kPi / 180);
  EXPECT_NEAR(half.angle_min, -kPi / 2 + kPi / 360, 1e-12);
  options.layout = ParseBeamLayout("179");
  ASSERT_TRUE(options.layout.has_value());
  const geometry::LaserScan fov = ReadCarmenLog(path, options).frames[0].scan;
  EXPECT_NEAR(fov.angle_increment, kPi / 180, 1e-15);
  EXPECT_NEAR(fov.angle_min, -179.0 / 360.0 * kPi, 1e-12);
  EXPECT_FALSE(ParseBeamLayout("0").has_value());
  EXPECT_FALSE(ParseBeamLayout("400").has_value());
  EXPECT_FALSE(ParseBeamLayout("180x").has_value());
  EXPECT_FALSE(ParseBeamLayout("half").has_value());
}

TEST(IsConvertersHalfCircleGuess, OnlyAnEvenCountOverExactly180Degrees) {
  const auto declared = [](std::size_t beams, double angle_increment) {
    geometry::LaserScan scan;
    scan.ranges.assign(beams, 1.0f);
    scan.angle_min = -0.5 * static_cast<double>(beams - 1) * angle_increment;
    scan.angle_increment = angle_increment;
    return scan;
  };
  // The converters' guesses, as a LaserScan's float32 carries them, either direction.
  EXPECT_TRUE(IsConvertersHalfCircleGuess(declared(180, static_cast<float>(kPi / 179))));
  EXPECT_TRUE(IsConvertersHalfCircleGuess(declared(360, -static_cast<float>(kPi / 359))));
  // Scanners: SICK LMS 2xx at 1° and 0.5° (181, 361 over 180°), 180 of its beams at 1° (179°),
  // a Hokuyo UTM-30LX (1081 over 270°), four beams 1° apart.
  EXPECT_FALSE(IsConvertersHalfCircleGuess(declared(181, kPi / 180)));
  EXPECT_FALSE(IsConvertersHalfCircleGuess(declared(361, kPi / 360)));
  EXPECT_FALSE(IsConvertersHalfCircleGuess(declared(180, kPi / 180)));
  EXPECT_FALSE(IsConvertersHalfCircleGuess(declared(1081, 1.5 * kPi / 1080)));
  EXPECT_FALSE(IsConvertersHalfCircleGuess(declared(4, kPi / 180)));
  // 180 beams over 180.01°: no guess (the tolerance is far below one step's worth).
  EXPECT_FALSE(IsConvertersHalfCircleGuess(declared(180, kPi * (1 + 1e-4) / 179)));
}

TEST(ApplyBeamLayout, RecordedChangesNothing) {
  geometry::LaserScan scan;
  scan.ranges.assign(180, 1.0f);
  scan.angle_min = -kPi / 2;
  scan.angle_increment = kPi / 179;
  const std::optional<BeamLayoutOverride> recorded = ParseBeamLayout("recorded");
  ASSERT_TRUE(recorded.has_value());
  EXPECT_EQ(recorded->kind, BeamLayoutOverride::Kind::kRecorded);
  ApplyBeamLayout(scan, *recorded);
  EXPECT_EQ(scan.angle_min, -kPi / 2);
  EXPECT_EQ(scan.angle_increment, kPi / 179);
}

TEST(ApplyBeamLayout, KeepsTheDirectionAndTheMiddleBeam) {
  // A clockwise, rear-facing scanner declared over 180° becomes a clockwise rear-facing one.
  geometry::LaserScan scan;
  scan.ranges.assign(180, 1.0f);
  scan.angle_min = kPi + kPi / 2;
  scan.angle_increment = -kPi / 179;
  ApplyBeamLayout(scan, {BeamLayoutOverride::Kind::kHalfCircle, 0.0});
  EXPECT_DOUBLE_EQ(scan.angle_increment, -kPi / 180);
  EXPECT_NEAR(scan.beam_angle(0), kPi + kPi / 2 - kPi / 360, 1e-12);
  EXPECT_NEAR(scan.beam_angle(179), kPi - kPi / 2 + kPi / 360, 1e-12);
}

TEST(ReadCarmenLog, OptionsOverrideTheFlaserLayout) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  WriteFile(path, Flaser(101, 1.0));
  CarmenOptions options;
  options.fov = kPi;
  options.angle_min = -0.5;
  options.range_max = 50.0;
  options.range_min = 0.2;
  const Log log = ReadCarmenLog(path, options);
  EXPECT_DOUBLE_EQ(log.frames[0].scan.angle_min, -0.5);
  EXPECT_DOUBLE_EQ(log.frames[0].scan.angle_increment, kPi / 100);
  EXPECT_EQ(log.frames[0].scan.range_max, 50.0);
  EXPECT_EQ(log.frames[0].scan.range_min, 0.2);
}

TEST(ReadCarmenLog, ParamLinesOverrideFovRangeAndOffset) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  WriteFile(path,
            "# a comment\n"
            "PARAM robot_front_laser_fov 100 0 host 0\n"
            "PARAM robot_front_laser_max 50.0 0 host 0\n"
            "PARAM robot_frontlaser_offset 0.25 0 host 0\n"
            "PARAM robot_frontlaser_side_offset -0.05 0 host 0\n"
            "PARAM robot_use_sonar on 0 host 0\n" +
                Flaser(11, 1.0));
  ReadReport report;
  const Log log = ReadCarmenLog(path, {}, &report);
  const geometry::LaserScan& scan = log.frames[0].scan;
  EXPECT_DOUBLE_EQ(scan.angle_min, -50 * kPi / 180);
  EXPECT_DOUBLE_EQ(scan.angle_increment, 10 * kPi / 180);
  EXPECT_EQ(scan.range_max, 50.0);
  EXPECT_EQ(scan.mount, (geometry::Pose2{0.25, -0.05, 0.0}));
  EXPECT_EQ(report.comment_lines, 1u);
  EXPECT_EQ(report.skipped["PARAM robot_use_sonar"], 1u);
  EXPECT_EQ(report.notes.size(), 4u);

  CarmenOptions ignore_params;
  ignore_params.use_params = false;
  const Log plain = ReadCarmenLog(path, ignore_params);
  EXPECT_DOUBLE_EQ(plain.frames[0].scan.angle_min, -kPi / 2);
  EXPECT_EQ(plain.frames[0].scan.range_max, 80.0);
  EXPECT_EQ(plain.frames[0].scan.mount, geometry::Pose2{});
}

TEST(ReadCarmenLog, AlternativeParamNameAndRearLaser) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  std::string rear_line = Flaser(3, 1.5);
  rear_line.replace(0, 6, "RLASER");
  WriteFile(path,
            "PARAM laser_front_laser_fov 90 0 host 0\n"
            "PARAM robot_rear_laser_max 20 0 host 0\n"
            "PARAM robot_rearlaser_offset -0.3 0 host 0\n" +
                Flaser(3, 1.0) + rear_line);
  EXPECT_DOUBLE_EQ(ReadCarmenLog(path).frames[0].scan.angle_min, -kPi / 4);
  CarmenOptions rear;
  rear.laser_message = "RLASER";
  const Log log = ReadCarmenLog(path, rear);
  ASSERT_EQ(log.frames.size(), 1u);
  EXPECT_EQ(log.frames[0].scan.range_max, 20.0);
  EXPECT_EQ(log.frames[0].scan.mount, (geometry::Pose2{-0.3, 0.0, kPi}));
}

TEST(ReadCarmenLog, SkipsAndCountsUnknownMessagesAndComments) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  WriteFile(path, "# header\n\nTRUEPOS 1 2 3 4 5 6 1.0 host 1.0\nTRUEPOS x\nNMEA foo\n" +
                      Flaser(3, 1.0) + "#another\n");
  ReadReport report;
  const Log log = ReadCarmenLog(path, {}, &report);
  EXPECT_EQ(log.frames.size(), 1u);
  EXPECT_EQ(report.comment_lines, 2u);
  EXPECT_EQ(report.skipped["TRUEPOS"], 2u);
  EXPECT_EQ(report.skipped["NMEA"], 1u);
}

TEST(ReadCarmenLog, RobotLaserCarriesLayoutMountAndPose) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  // 4 readings from -1.0 in steps of 0.5, max 30 m, 2 remissions; laser 0.2 m ahead of the robot
  // at (1, 1, pi/2).
  WriteFile(path,
            "ROBOTLASER1 0 -1.0 1.5 0.5 30.0 0.01 0 4 1.1 2.2 3.3 4.4 2 0.5 0.6 "
            "1.0 1.2 1.5707963267948966 1.0 1.0 1.5707963267948966 0.3 0.1 0.5 0.2 0 "
            "12.5 host 12.6\n");
  const Log log = ReadCarmenLog(path);
  ASSERT_EQ(log.frames.size(), 1u);
  const geometry::LaserScan& scan = log.frames[0].scan;
  EXPECT_EQ(scan.beam_count(), 4u);
  EXPECT_DOUBLE_EQ(scan.angle_min, -1.0);
  EXPECT_DOUBLE_EQ(scan.angle_increment, 0.5);
  EXPECT_EQ(scan.range_max, 30.0);
  EXPECT_FLOAT_EQ(scan.ranges[3], 4.4f);
  EXPECT_NEAR(scan.mount.x, 0.2, 1e-12);
  EXPECT_NEAR(scan.mount.y, 0.0, 1e-12);
  EXPECT_NEAR(scan.mount.theta, 0.0, 1e-12);
  EXPECT_DOUBLE_EQ(scan.stamp, 12.5);
  EXPECT_EQ(log.frames[0].odometry, (geometry::Pose2{1.0, 1.0, kPi / 2}));
  ASSERT_EQ(log.logged_poses.size(), 1u);
  EXPECT_EQ(log.logged_poses[0], log.frames[0].odometry);
}

TEST(ReadCarmenLog, RawLaserTakesOdometryFromOdomLines) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  WriteFile(path, Odom(0, 0, 0, 10.0) +
                      "RAWLASER1 0 -1.5 3.0 1.0 8.0 0.01 0 4 1 2 3 4 0 10.25 host 10.3\n" +
                      Odom(1, 2, 0.4, 11.0) +
                      "RAWLASER1 0 -1.5 3.0 1.0 8.0 0.01 0 4 1 2 3 4 0 11.5 host 11.6\n");
  ReadReport report;
  const Log log = ReadCarmenLog(path, {}, &report);
  ASSERT_EQ(log.frames.size(), 2u);
  EXPECT_TRUE(log.logged_poses.empty());
  EXPECT_EQ(log.odometry.size(), 2u);
  EXPECT_DOUBLE_EQ(log.frames[0].odometry.x, 0.25);
  EXPECT_DOUBLE_EQ(log.frames[0].odometry.y, 0.5);
  EXPECT_DOUBLE_EQ(log.frames[0].odometry.theta, 0.1);
  EXPECT_EQ(log.frames[1].odometry, (geometry::Pose2{1, 2, 0.4}));  // after the last: nearest
  EXPECT_EQ(report.odometry_clamped, 1u);
  EXPECT_DOUBLE_EQ(log.frames[0].scan.angle_min, -1.5);
  EXPECT_EQ(log.frames[0].scan.range_max, 8.0);
}

TEST(ReadCarmenLog, InterpolateOdometryOptionUsesOdomLinesForFlaser) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  WriteFile(path, Odom(0, 0, 0, 10.0) + Flaser(3, 10.5) + Odom(2, 0, 0, 11.0));
  EXPECT_EQ(ReadCarmenLog(path).frames[0].odometry, (geometry::Pose2{0.1, 0.2, 0.3}));
  CarmenOptions options;
  options.interpolate_odometry = true;
  const Log log = ReadCarmenLog(path, options);
  EXPECT_EQ(log.frames[0].odometry, (geometry::Pose2{1.0, 0.0, 0.0}));
  EXPECT_EQ(log.logged_poses[0], (geometry::Pose2{1, 2, 0.5}));  // still the line's pose
}

TEST(ReadCarmenLog, PreviousOdometryOptionTakesTheLastOdomLineBeforeTheScan) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  WriteFile(path, Odom(0, 0, 0, 10.0) + Odom(1, 0, 0, 10.4) + Flaser(3, 10.5) +
                      Odom(2, 0, 0, 10.6) + Flaser(3, 10.6));
  CarmenOptions options;
  options.odometry_at_scan = OdometryAtScan::kPrevious;
  const Log log = ReadCarmenLog(path, options);
  ASSERT_EQ(log.frames.size(), 2u);
  EXPECT_EQ(log.frames[0].odometry, (geometry::Pose2{1.0, 0.0, 0.0}));
  EXPECT_EQ(log.frames[1].odometry, (geometry::Pose2{2.0, 0.0, 0.0}));  // at the stamp: that one
  // Without ODOM lines there is no previous sample: an error that says why.
  WriteFile(path, Flaser(3, 10.5));
  EXPECT_THAT([&] { ReadCarmenLog(path, options); },
              ::testing::ThrowsMessage<InputError>(HasSubstr("(odometry at scan: previous)")));
}

TEST(ReadCarmenLog, SelectsOneLaserMessageType) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  const std::string robot_laser =
      "ROBOTLASER1 0 -1.0 1.0 0.5 30.0 0.01 0 3 1 2 3 0 0 0 0 0 0 0 0 0 0 0 0 5.0 host 5.0\n";
  const std::string raw_laser = "RAWLASER1 0 -1.0 1.0 0.5 30.0 0.01 0 3 1 2 3 0 5.0 host 5.0\n";
  WriteFile(path, Odom(0, 0, 0, 4.0) + raw_laser + robot_laser + raw_laser + robot_laser);
  ReadReport report;
  const Log log = ReadCarmenLog(path, {}, &report);
  EXPECT_EQ(log.frames.size(), 2u);
  EXPECT_EQ(log.logged_poses.size(), 2u);  // ROBOTLASER1 was chosen
  EXPECT_EQ(report.skipped["RAWLASER1 (not selected)"], 2u);
  CarmenOptions raw;
  raw.laser_message = "RAWLASER1";
  EXPECT_TRUE(ReadCarmenLog(path, raw).logged_poses.empty());
  raw.laser_message = "FLASER";
  EXPECT_THAT(ErrorFor(ReadFile(path), raw), HasSubstr("no FLASER lines"));
  raw.laser_message = "LASER9";
  EXPECT_THAT(ErrorFor(ReadFile(path), raw), HasSubstr("not a CARMEN laser message"));
}

TEST(ReadCarmenLog, ReadsGzipLikePlainText) {
  ScratchDirectory directory;
  const std::string text = Odom(0, 0, 0, 0.5) + Flaser(180, 1.0) + Flaser(180, 2.0);
  WriteFile(directory / "log.clf", text);
  WriteGzipFile(directory / "log.clf.gz", text);
  const Log plain = ReadCarmenLog(directory / "log.clf");
  const Log compressed = ReadCarmenLog(directory / "log.clf.gz");
  ASSERT_EQ(compressed.frames.size(), 2u);
  EXPECT_EQ(compressed.frames[1].scan.ranges, plain.frames[1].scan.ranges);
  EXPECT_EQ(compressed.odometry.size(), 1u);
}

TEST(ReadCarmenLog, AcceptsCrlfAndSortsOutOfOrderStamps) {
  ScratchDirectory directory;
  const auto path = directory / "log.clf";
  std::string text;
  for (const char c : Flaser(3, 2.0) + Flaser(3, 1.0)) {
    if (c == '\n') text.push_back('\r');
    text.push_back(c);
  }
  WriteFile(path, text);
  ReadReport report;
  const Log log = ReadCarmenLog(path, {}, &report);
  ASSERT_EQ(log.frames.size(), 2u);
  EXPECT_DOUBLE_EQ(log.frames[0].scan.stamp, 1.0);
  EXPECT_EQ(report.reordered, 1u);
}

TEST(ReadCarmenLog, RejectsEmptyFilesAndFilesWithoutScans) {
  EXPECT_THAT(ErrorFor(""), HasSubstr("bad.clf: empty file"));
  EXPECT_THAT(ErrorFor(Odom(0, 0, 0, 1) + Odom(1, 0, 0, 2)),
              HasSubstr("no laser scans in 2 lines"));
  EXPECT_THAT(ErrorFor("# only a comment\n"), HasSubstr("no laser scans"));
}

TEST(ReadCarmenLog, RejectsAWrongBeamCountWithFileLineFieldAndValue) {
  // n says 180 but 179 numbers follow.
  std::string line = Flaser(180, 1.0);
  line.erase(line.find(" 1.5"), 4);
  const std::string message = ErrorFor(Flaser(3, 0.5) + line);
  EXPECT_THAT(message, HasSubstr("bad.clf:2: FLASER num_readings: "));
  EXPECT_THAT(message, HasSubstr("(value '180')"));
  EXPECT_THAT(message, HasSubstr("expected 191 fields in all, found 190"));
  // A count larger than the whole line, and a negative one.
  EXPECT_THAT(ErrorFor("FLASER 5000 1 2 3\n"), HasSubstr("FLASER num_readings: count exceeds"));
  EXPECT_THAT(ErrorFor("FLASER -3 1 2 3\n"), HasSubstr("negative count (value '-3')"));
}

TEST(ReadCarmenLog, RejectsNonNumericFields) {
  std::string line = Flaser(3, 1.0);
  line.replace(line.find("2.5"), 3, "2.x");
  const std::string message = ErrorFor(line);
  EXPECT_THAT(message, HasSubstr("bad.clf:1: FLASER range 1: not a number (value '2.x')"));
  EXPECT_THAT(ErrorFor(Flaser(3, 1.0, "1 2 0.5 0.1 nan 0.3")),
              HasSubstr("FLASER odom_y: not a finite number (value 'nan')"));
  EXPECT_THAT(ErrorFor("ODOM 1 y 3 0 0 0 1.0 host 1.0\n"),
              HasSubstr("bad.clf:1: ODOM y: not a number (value 'y')"));
  EXPECT_THAT(ErrorFor("ODOM 1 2 3 0 0 1.0 host 1.0\n"),
              HasSubstr("bad.clf:1: ODOM: expected 10 fields, found 9 (truncated line?)"));
  EXPECT_THAT(ErrorFor("PARAM robot_front_laser_max far 0 host 0\n"),
              HasSubstr("PARAM robot_front_laser_max: not a number (value 'far')"));
  EXPECT_THAT(ErrorFor("PARAM robot_front_laser_fov 720 0 host 0\n"),
              HasSubstr("field of view must be in (0, 360] degrees (value '720')"));
  EXPECT_THAT(ErrorFor("FLASER 3 1 2 3 0 0 0 0 0 0 1.0q host 1.0\n"),
              HasSubstr("FLASER ipc_timestamp: not a number (value '1.0q')"));
  EXPECT_THAT(ErrorFor("RAWLASER1 0 -1.5 3.0 1.0 8.0 0.01 0 4 1 2 3 4 2 0.5 10.25 host 10.3\n"),
              HasSubstr("RAWLASER1 num_readings / num_remissions"));
}

TEST(ReadCarmenLog, RejectsALastLineCutShort) {
  // The last stamp is cut from "2.000000" to "2.0" with no newline: a cut file.
  std::string text = Flaser(3, 1.0) + Flaser(3, 2.0);
  text.resize(text.size() - 8);
  const std::string message = ErrorFor(text);
  EXPECT_THAT(message, HasSubstr("bad.clf:2: file ends inside a line (truncated file?)"));
}

TEST(ReadCarmenLog, RejectsATruncatedGzipStream) {
  ScratchDirectory directory;
  std::string text;
  for (int i = 0; i < 400; ++i) text += Flaser(180, i);
  WriteGzipFile(directory / "full.clf.gz", text);
  const std::string compressed = testing::ReadFile(directory / "full.clf.gz");
  // Cut mid-stream, just before the 8-byte CRC/size trailer, and inside it.
  for (const std::size_t size :
       {compressed.size() / 2, compressed.size() - 8, compressed.size() - 3}) {
    const auto path = directory / "cut.clf.gz";
    WriteFile(path, std::string_view(compressed).substr(0, size));
    try {
      ReadCarmenLog(path);
      ADD_FAILURE() << "a gzip file cut to " << size << " bytes was accepted";
    } catch (const InputError& error) {
      EXPECT_THAT(error.what(), HasSubstr("cut.clf.gz:")) << error.what();
      EXPECT_THAT(error.what(), HasSubstr("truncated")) << error.what();
    }
  }
  // Damaged compressed data.
  std::string damaged = compressed;
  for (std::size_t i = damaged.size() / 3; i < damaged.size() / 3 + 64; ++i) damaged[i] ^= 0x5a;
  WriteFile(directory / "damaged.clf.gz", damaged);
  EXPECT_THROW(ReadCarmenLog(directory / "damaged.clf.gz"), InputError);
}

TEST(ReadCarmenLog, RejectsMissingFilesAndRawLaserWithoutOdometry) {
  ScratchDirectory directory;
  try {
    ReadCarmenLog(directory / "missing.clf");
    ADD_FAILURE() << "no error for a missing file";
  } catch (const InputError& error) {
    EXPECT_THAT(error.what(), HasSubstr("missing.clf: cannot open: No such file"));
  }
  EXPECT_THAT(ErrorFor("RAWLASER1 0 -1.5 3.0 1.0 8.0 0.01 0 2 1 2 0 10.25 host 10.3\n"),
              HasSubstr("the log has no ODOM lines"));
  CarmenOptions interpolate;
  interpolate.interpolate_odometry = true;
  EXPECT_THAT(ErrorFor(Flaser(3, 1.0), interpolate), HasSubstr("interpolate_odometry is set"));
}

}  // namespace
}  // namespace dgmap::io

namespace dgmap::io {
namespace {

// FLASER lines carry no range limit: a reading that recurs as the log's maximum is the scanner's
// "no return" value and becomes range_max, so it never reaches the matcher as a hit.
TEST(ReadCarmenLog, DetectsTheNoReturnValue) {
  testing::ScratchDirectory directory;
  const auto path = directory / "saturated.clf";
  std::string text;
  for (int i = 0; i < 20; ++i)
    text += "FLASER 4 1.0 50.00 2.5 50.00 0 0 0 0 0 0 " + std::to_string(i) + " host 0\n";
  testing::WriteFile(path, text);
  ReadReport report;
  const Log log = ReadCarmenLog(path, {}, &report);
  EXPECT_EQ(log.frames[0].scan.range_max, 50.0);
  EXPECT_FALSE(log.frames[0].scan.is_valid(1));
  EXPECT_TRUE(log.frames[0].scan.is_valid(2));
  ASSERT_EQ(report.notes.size(), 1u);
  EXPECT_NE(report.notes[0].find("no-return"), std::string::npos);

  CarmenOptions given;
  given.range_max = 60.0;
  EXPECT_EQ(ReadCarmenLog(path, given).frames[0].scan.range_max, 60.0);
}

}  // namespace
}  // namespace dgmap::io
