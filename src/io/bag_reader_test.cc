#include "io/bag_reader.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <cmath>
#include <iostream>
#include <map>
#include <memory>
#include <numbers>
#include <string>

#include "io/carmen_reader.h"
#include "io/io_test_util.h"
#include "io/log_reader.h"
#include "io/rosbag_test_writer.h"

namespace dgmap::io {
namespace {

using ::testing::HasSubstr;
using testing::ScratchDirectory;
namespace ra = rosbag_access;

// ---------------------------------------------------------------------------------------------
// The benchmark bags against the CARMEN logs derived from them (see the datasets' PROVENANCE.md).

struct DatasetPair {
  std::string name;
  std::size_t scans;
  std::size_t odometry;
  double bag_range_min;
  double bag_range_max;
  // Scans after the last odometry sample (intel's last scan is 8.8 ms after it).
  std::size_t odometry_clamped;
};

void PrintTo(const DatasetPair& pair, std::ostream* out) { *out << pair.name; }

struct LoadedPair {
  Log bag;
  Log carmen;
  ReadReport bag_report;
  double bag_seconds = 0.0;
  double carmen_seconds = 0.0;
};

// Reading the intel bag takes about a second: each suite reads each file once.
class BenchmarkDatasetTest : public ::testing::TestWithParam<DatasetPair> {
 protected:
  static const LoadedPair& Loaded(const DatasetPair& pair) {
    static std::map<std::string, std::unique_ptr<LoadedPair>> cache;
    std::unique_ptr<LoadedPair>& loaded = cache[pair.name];
    if (!loaded) {
      loaded = std::make_unique<LoadedPair>();
      const auto directory = testing::DatasetsDirectory() / pair.name;
      const auto start = std::chrono::steady_clock::now();
      loaded->bag = ReadBag(directory / (pair.name + ".orig.bag"), {}, &loaded->bag_report);
      const auto middle = std::chrono::steady_clock::now();
      CarmenOptions options;
      options.range_max = pair.bag_range_max;  // FLASER carries no range limits
      // Nor a layout: the bags declare their converter's, 180 beams over 180°, which the bag
      // reader replaces by the FLASER rule (HalfCircleLayout) the CARMEN reader applies.
      loaded->carmen = ReadCarmenLog(directory / (pair.name + ".derived.clf.gz"), options);
      const auto end = std::chrono::steady_clock::now();
      loaded->bag_seconds = std::chrono::duration<double>(middle - start).count();
      loaded->carmen_seconds = std::chrono::duration<double>(end - middle).count();
    }
    return *loaded;
  }
};

TEST_P(BenchmarkDatasetTest, BagAndDerivedCarmenLogAgree) {
  const DatasetPair& pair = GetParam();
  const LoadedPair& loaded = Loaded(pair);
  const Log& bag = loaded.bag;
  const Log& carmen = loaded.carmen;
  std::cout << "[ timing   ] " << pair.name << ": bag " << loaded.bag_seconds << " s, CARMEN "
            << loaded.carmen_seconds << " s\n";

  ASSERT_EQ(bag.frames.size(), pair.scans);
  ASSERT_EQ(carmen.frames.size(), pair.scans);
  EXPECT_EQ(bag.odometry.size(), pair.odometry);
  EXPECT_EQ(carmen.odometry.size(), pair.odometry);
  EXPECT_EQ(loaded.bag_report.odometry_clamped, pair.odometry_clamped);
  EXPECT_EQ(loaded.bag_report.reordered, 0u);

  std::size_t stamp_mismatches = 0, range_mismatches = 0, layout_mismatches = 0,
              odometry_mismatches = 0;
  double worst_range = 0.0, worst_position = 0.0, worst_angle = 0.0;
  for (std::size_t i = 0; i < pair.scans; ++i) {
    const geometry::SensorFrame& a = bag.frames[i];
    const geometry::SensorFrame& b = carmen.frames[i];
    stamp_mismatches += std::abs(a.scan.stamp - b.scan.stamp) > 1e-6;
    layout_mismatches += a.scan.beam_count() != b.scan.beam_count() ||
                         std::abs(a.scan.angle_min - b.scan.angle_min) > 1e-6 ||
                         std::abs(a.scan.angle_increment - b.scan.angle_increment) > 1e-7 ||
                         a.scan.range_max != b.scan.range_max || !(a.scan.mount == b.scan.mount);
    if (a.scan.beam_count() == b.scan.beam_count()) {
      for (std::size_t beam = 0; beam < a.scan.beam_count(); ++beam) {
        const double difference = std::abs(a.scan.ranges[beam] - b.scan.ranges[beam]);
        worst_range = std::max(worst_range, difference);
        range_mismatches += difference > 0.005;
      }
    }
    const double position = std::hypot(a.odometry.x - b.odometry.x, a.odometry.y - b.odometry.y);
    const double angle = std::abs(geometry::NormalizeAngle(a.odometry.theta - b.odometry.theta));
    worst_position = std::max(worst_position, position);
    worst_angle = std::max(worst_angle, angle);
    odometry_mismatches += position > 1e-4 || angle > 1e-4;
  }
  std::cout << "[ agree    ] " << pair.name << ": worst range difference " << worst_range
            << " m, odometry " << worst_position << " m / " << worst_angle << " rad\n";
  EXPECT_EQ(stamp_mismatches, 0u);
  EXPECT_EQ(layout_mismatches, 0u);
  EXPECT_EQ(range_mismatches, 0u) << "worst " << worst_range;
  EXPECT_EQ(odometry_mismatches, 0u)
      << "worst " << worst_position << " m, " << worst_angle << " rad";

  // The bag's limits as PROVENANCE.md lists them; its declared layout (180 beams from −90° to
  // +90°) is a converter's guess, laid out as the FLASER rule's one degree per beam, centred.
  const geometry::LaserScan& first = bag.frames.front().scan;
  EXPECT_EQ(first.beam_count(), 180u);
  EXPECT_NEAR(first.angle_min, -std::numbers::pi / 2 + std::numbers::pi / 360, 1e-6);
  EXPECT_NEAR(first.beam_angle(179), std::numbers::pi / 2 - std::numbers::pi / 360, 1e-6);
  ASSERT_EQ(loaded.bag_report.warnings.size(), 1u);
  EXPECT_THAT(loaded.bag_report.warnings[0],
              HasSubstr(std::to_string(pair.scans) + " of " + std::to_string(pair.scans) +
                        " scans on '/scan' declare 180 beams over exactly 180°"));
  EXPECT_NEAR(first.range_min, pair.bag_range_min, 1e-6);
  EXPECT_EQ(first.range_max, pair.bag_range_max);
  EXPECT_EQ(first.mount, geometry::Pose2{});
}

INSTANTIATE_TEST_SUITE_P(Datasets, BenchmarkDatasetTest,
                         ::testing::Values(DatasetPair{"intel", 13631, 26915, 0.1, 80.0, 1},
                                           DatasetPair{"aces", 7374, 7375, 0.3, 50.0, 0}),
                         [](const auto& info) { return info.param.name; });

TEST(ReadBag, StampsAreTheCarmenMicroseconds) {
  const Log log = ReadLog(testing::DatasetsDirectory() / "aces" / "aces.orig.bag");
  EXPECT_EQ(log.frames.front().scan.stamp, 70.2899);
  EXPECT_EQ(log.frames.back().scan.stamp, 1435.809999);
  EXPECT_EQ(log.odometry.front().stamp, 70.179699);
}

TEST(ReadBag, OdometryFromTfMatchesTheOdomTopic) {
  const auto path = testing::DatasetsDirectory() / "aces" / "aces.orig.bag";
  BagOptions from_tf;
  from_tf.use_tf = true;
  ReadReport report;
  const Log tf = ReadBag(path, from_tf, &report);
  BagOptions no_odom_topic;
  no_odom_topic.odom_topic = "/no_such_odometry";  // falls back to /tf
  const Log fallback = ReadBag(path, no_odom_topic);
  const Log odom = ReadBag(path);
  ASSERT_EQ(tf.odometry.size(), odom.odometry.size());
  ASSERT_EQ(fallback.odometry.size(), odom.odometry.size());
  for (std::size_t i = 0; i < odom.frames.size(); i += 97) {
    EXPECT_NEAR(tf.frames[i].odometry.x, odom.frames[i].odometry.x, 1e-9);
    EXPECT_NEAR(tf.frames[i].odometry.theta, odom.frames[i].odometry.theta, 1e-9);
    EXPECT_NEAR(fallback.frames[i].odometry.y, odom.frames[i].odometry.y, 1e-9);
  }
  EXPECT_THAT(report.notes, ::testing::Contains(HasSubstr("odometry from /tf")));
}

TEST(ReadBag, MissingTopicNamesTopicAndFile) {
  const auto path = testing::DatasetsDirectory() / "aces" / "aces.orig.bag";
  BagOptions options;
  options.scan_topic = "base_scan";
  try {
    ReadBag(path, options);
    ADD_FAILURE() << "no error";
  } catch (const InputError& error) {
    EXPECT_THAT(error.what(), HasSubstr(path.string()));
    EXPECT_THAT(error.what(), HasSubstr("topic '/base_scan' not found"));
    EXPECT_THAT(error.what(), HasSubstr("/scan (sensor_msgs/LaserScan)"));
  }
  options.scan_topic = "/odom";
  EXPECT_THAT([&] { ReadBag(path, options); },
              ::testing::ThrowsMessage<InputError>(HasSubstr("has type nav_msgs/Odometry")));
}

TEST(ReadBag, TruncatedBagIsAnInputErrorNamingTheFile) {
  ScratchDirectory directory;
  const std::string bytes =
      testing::ReadFile(testing::DatasetsDirectory() / "aces" / "aces.orig.bag");
  for (const std::size_t size :
       {std::size_t{0}, std::size_t{10}, std::size_t{4096}, bytes.size() / 2, bytes.size() - 3}) {
    const auto path = directory / ("cut_" + std::to_string(size) + ".bag");
    testing::WriteFile(path, std::string_view(bytes).substr(0, size));
    try {
      ReadBag(path);
      ADD_FAILURE() << "a bag cut to " << size << " bytes was accepted";
    } catch (const InputError& error) {
      EXPECT_THAT(error.what(), HasSubstr(path.string())) << error.what();
    }
  }
  EXPECT_THAT([&] { ReadBag(directory / "missing.bag"); },
              ::testing::ThrowsMessage<InputError>(HasSubstr("missing.bag")));
}

// ---------------------------------------------------------------------------------------------
// Small bags written here, for what the benchmark bags do not have.

ra::Quaternion YawQuaternion(double yaw) {
  return {0.0, 0.0, std::sin(yaw / 2), std::cos(yaw / 2)};
}

ra::ScanMessage Scan(ra::Time stamp, const std::string& frame) {
  ra::ScanMessage scan;
  scan.stamp = stamp;
  scan.frame_id = frame;
  scan.angle_min = -1.0f;
  scan.angle_increment = 0.5f;
  scan.range_min = 0.1f;
  scan.range_max = 30.0f;
  scan.ranges = {1.0f, 2.0f, 3.0f, 4.0f, 5.0f};
  return scan;
}

// /tf_static: base_link → mast (0.1, 0, 0.5) → laser (0.1, 0.1, 0) yawed 0.5 and rolled by π;
// base_link → tilted, rolled 0.5 rad. /scan (frame laser) at 10.0000004, 10.1, 10.2;
// /scan_tilted, /scan_unmounted (frame nowhere) at 10.1. /odom x = 1, 2, 3, yaw 0, 0.2, 0.4 at
// 9.95, 10.05, 10.15; /tf odom → base_link the same with x = 10, 20, 30.
void WriteFixtureBag(const std::filesystem::path& path,
                     ra::TestBagWriter::Compression compression) {
  ra::TestBagWriter bag(path.string(), compression);
  const ra::Time t0{10, 0};
  const auto transform = [](ra::Time stamp, std::string parent, std::string child,
                            std::array<double, 3> translation, ra::Quaternion rotation) {
    return ra::TransformMessage{stamp, std::move(parent), std::move(child), translation, rotation};
  };
  // Rz(0.5) · Rx(π) as a quaternion (x, y, z, w) = (cos 0.25, sin 0.25, 0, 0).
  const ra::Quaternion flipped{std::cos(0.25), std::sin(0.25), 0.0, 0.0};
  const ra::Quaternion tilted{std::sin(0.25), 0.0, 0.0, std::cos(0.25)};
  bag.Write("/tf_static", {transform(t0, "base_link", "mast", {0.1, 0.0, 0.5}, YawQuaternion(0)),
                           transform(t0, "/mast", "laser", {0.1, 0.1, 0.0}, flipped),
                           transform(t0, "base_link", "tilted", {0, 0, 0}, tilted)});
  struct OdometryPoint {
    ra::Time stamp;
    double x;
    double yaw;
  };
  for (const OdometryPoint& point :
       {OdometryPoint{{9, 950'000'000}, 1.0, 0.0}, OdometryPoint{{10, 50'000'000}, 2.0, 0.2},
        OdometryPoint{{10, 150'000'000}, 3.0, 0.4}}) {
    ra::OdometryMessage message;
    message.stamp = point.stamp;
    message.frame_id = "odom";
    message.child_frame_id = "base_link";
    message.position = {point.x, 0.0, 0.0};
    message.orientation = YawQuaternion(point.yaw);
    bag.Write("/odom", message);
    bag.Write("/tf", {transform(point.stamp, "odom", "base_link", {10 * point.x, 0, 0},
                                YawQuaternion(point.yaw))});
  }
  bag.Write("/scan", Scan({10, 400}, "laser"));
  bag.Write("/scan", Scan({10, 100'000'000}, "laser"));
  bag.Write("/scan", Scan({10, 200'000'000}, "/laser"));
  bag.Write("/scan_tilted", Scan({10, 100'000'000}, "tilted"));
  bag.Write("/scan_unmounted", Scan({10, 100'000'000}, "nowhere"));
  bag.Close();
}

}  // namespace
}  // namespace dgmap::io

namespace dgmap::io::rosbag_access {
void PrintTo(TestBagWriter::Compression compression, std::ostream* out) {
  *out << (compression == TestBagWriter::Compression::kLz4   ? "lz4"
           : compression == TestBagWriter::Compression::kBz2 ? "bz2"
                                                             : "uncompressed");
}
}  // namespace dgmap::io::rosbag_access

namespace dgmap::io {
namespace {

class FixtureBagTest : public ::testing::TestWithParam<ra::TestBagWriter::Compression> {
 protected:
  void SetUp() override { WriteFixtureBag(path_, GetParam()); }
  ScratchDirectory directory_;
  std::filesystem::path path_ = directory_ / "fixture.bag";
};

TEST_P(FixtureBagTest, UpsideDownLaserOnAChainOfStaticTransforms) {
  ReadReport report;
  const Log log = ReadBag(path_, {}, &report);
  ASSERT_EQ(log.frames.size(), 3u);
  const geometry::LaserScan& scan = log.frames[0].scan;
  EXPECT_NEAR(scan.mount.x, 0.2, 1e-9);
  EXPECT_NEAR(scan.mount.y, 0.1, 1e-9);
  EXPECT_NEAR(scan.mount.theta, 0.5, 1e-9);
  // Mirrored: beam 0 that was at -1.0 in the laser frame is at +1.0 in the unrolled one.
  EXPECT_NEAR(scan.angle_min, 1.0, 1e-6);
  EXPECT_NEAR(scan.angle_increment, -0.5, 1e-6);
  EXPECT_EQ(scan.ranges, (std::vector<float>{1, 2, 3, 4, 5}));
  EXPECT_EQ(scan.range_max, 30.0);
  EXPECT_THAT(report.notes, ::testing::Contains(HasSubstr("(upside down)")));
  // Stamps rounded to µs: 10 s + 400 ns is 10.000000.
  EXPECT_EQ(scan.stamp, 10.0);
  EXPECT_EQ(log.frames[1].scan.stamp, 10.1);
  // Odometry interpolated; the last scan (10.2) is after the last sample (10.15): clamped.
  EXPECT_NEAR(log.frames[0].odometry.x, 1.5, 1e-9);
  EXPECT_NEAR(log.frames[0].odometry.theta, 0.1, 1e-9);
  EXPECT_NEAR(log.frames[1].odometry.x, 2.5, 1e-9);
  EXPECT_NEAR(log.frames[2].odometry.x, 3.0, 1e-9);
  EXPECT_EQ(report.odometry_clamped, 1u);
  EXPECT_EQ(log.odometry.size(), 3u);
  EXPECT_EQ(report.skipped["/scan_tilted (sensor_msgs/LaserScan)"], 1u);
  EXPECT_EQ(report.skipped.count("/tf (tf2_msgs/TFMessage)"), 1u);

  BagOptions from_tf;
  from_tf.use_tf = true;
  EXPECT_NEAR(ReadBag(path_, from_tf).frames[0].odometry.x, 15.0, 1e-9);
}

TEST_P(FixtureBagTest, PreviousOdometrySampleOnRequest) {
  // Samples at 9.95, 10.05, 10.15 s (x = 1, 2, 3); scans at 10.0, 10.1, 10.2 s.
  BagOptions previous;
  previous.odometry_at_scan = OdometryAtScan::kPrevious;
  ReadReport report;
  const Log log = ReadBag(path_, previous, &report);
  ASSERT_EQ(log.frames.size(), 3u);
  EXPECT_EQ(log.frames[0].odometry.x, 1.0);
  EXPECT_EQ(log.frames[1].odometry.x, 2.0);
  EXPECT_EQ(log.frames[2].odometry.x, 3.0);
  EXPECT_NEAR(log.frames[1].odometry.theta, 0.2, 1e-9);
  EXPECT_EQ(report.odometry_clamped, 1u);  // the last scan is after the last sample
}

TEST_P(FixtureBagTest, BeamLayoutOverrideReplacesTheDeclaredOneBeforeMirroring) {
  // Five beams declared −1 … +1 rad; a 180° scanner's five are −90° … +90°, then mirrored.
  BagOptions options;
  options.layout = BeamLayoutOverride{BeamLayoutOverride::Kind::kHalfCircle, 0.0};
  const Log log = ReadBag(path_, options);
  ASSERT_EQ(log.frames.size(), 3u);
  EXPECT_NEAR(log.frames[0].scan.angle_min, std::numbers::pi / 2, 1e-6);
  EXPECT_NEAR(log.frames[0].scan.angle_increment, -std::numbers::pi / 4, 1e-6);
}

TEST_P(FixtureBagTest, RecordedLayoutKeepsTheDeclaredOneAndAScannersLayoutGetsNoWarning) {
  // Five beams over 2 rad is no converter's guess: kept by default, and by kRecorded.
  ReadReport report;
  EXPECT_NEAR(ReadBag(path_, {}, &report).frames[0].scan.angle_increment, -0.5, 1e-6);
  EXPECT_TRUE(report.warnings.empty());
  BagOptions recorded;
  recorded.layout = ParseBeamLayout("recorded");
  EXPECT_NEAR(ReadBag(path_, recorded).frames[0].scan.angle_increment, -0.5, 1e-6);
}

TEST_P(FixtureBagTest, TiltedLaserIsRejectedAndAnUnknownFrameSitsAtTheOrigin) {
  BagOptions tilted;
  tilted.scan_topic = "/scan_tilted";
  EXPECT_THAT([&] { ReadBag(path_, tilted); },
              ::testing::ThrowsMessage<InputError>(HasSubstr("laser frame 'tilted' is tilted by")));
  BagOptions unmounted;
  unmounted.scan_topic = "/scan_unmounted";
  ReadReport report;
  const Log log = ReadBag(path_, unmounted, &report);
  EXPECT_EQ(log.frames[0].scan.mount, geometry::Pose2{});
  EXPECT_THAT(report.notes, ::testing::Contains(HasSubstr("no transform base_link → nowhere")));
}

TEST_P(FixtureBagTest, MissingOdometryIsNamed) {
  BagOptions options;
  options.odom_frame = "world";
  options.use_tf = true;
  EXPECT_THAT([&] { ReadBag(path_, options); },
              ::testing::ThrowsMessage<InputError>(HasSubstr(
                  "topic '/tf' has no transform world → base_link (it has: odom → base_link")));
}

INSTANTIATE_TEST_SUITE_P(Compressions, FixtureBagTest,
                         ::testing::Values(ra::TestBagWriter::Compression::kNone,
                                           ra::TestBagWriter::Compression::kLz4,
                                           ra::TestBagWriter::Compression::kBz2),
                         [](const auto& info) { return ::testing::PrintToString(info.param); });

TEST(HasBagSupport, IsTrueInThisBuild) { EXPECT_TRUE(HasBagSupport()); }

}  // namespace
}  // namespace dgmap::io
