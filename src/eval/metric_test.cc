#include "eval/metric.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <set>
#include <string>
#include <vector>

namespace dgmap::eval {
namespace {

using geometry::Compose;
using geometry::Pose2;
using geometry::Relative;

constexpr double kRadiansPerDegree = std::numbers::pi / 180.0;
constexpr double kExact = 1e-12;

// A curved drive, so that nearest-pose shortcuts give errors and odometry bridges must be exact.
Pose2 TruePose(double t) {
  return {3.0 * std::sin(0.1 * t), 2.0 * (1.0 - std::cos(0.1 * t)), 0.1 * t};
}

std::vector<io::StampedPose> TrueTrajectory(std::initializer_list<double> stamps) {
  std::vector<io::StampedPose> trajectory;
  for (const double t : stamps) trajectory.push_back({t, TruePose(t)});
  return trajectory;
}

// Odometry in its own frame (odom ≠ map), sampled once a second over [first, last].
std::vector<io::OdometrySample> TrueOdometry(int first, int last) {
  const Pose2 odom_in_map{5.0, -3.0, 1.0};
  std::vector<io::OdometrySample> odometry;
  for (int t = first; t <= last; ++t)
    odometry.push_back({double(t), Compose(odom_in_map, TruePose(t))});
  return odometry;
}

Relation TrueRelation(double stamp1, double stamp2) {
  return {stamp1, stamp2, Relative(TruePose(stamp1), TruePose(stamp2))};
}

void ExpectStatistics(const ErrorStatistics& actual, double mean, double std, double min,
                      double max, std::size_t count) {
  EXPECT_NEAR(actual.mean, mean, kExact);
  EXPECT_NEAR(actual.std, std, kExact);
  EXPECT_NEAR(actual.min, min, kExact);
  EXPECT_NEAR(actual.max, max, kExact);
  EXPECT_EQ(actual.count, count);
}

TEST(ComputeStatistics, IsThePopulationStandardDeviation) {
  const std::vector<double> values = {2, 4, 4, 4, 5, 5, 7, 9};
  ExpectStatistics(ComputeStatistics(values), 5.0, 2.0, 2.0, 9.0, 8);
}

TEST(ComputeStatistics, IsNanWhenEmpty) {
  const ErrorStatistics statistics = ComputeStatistics({});
  EXPECT_EQ(statistics.count, 0u);
  EXPECT_TRUE(std::isnan(statistics.mean));
  EXPECT_TRUE(std::isnan(statistics.std));
  EXPECT_TRUE(std::isnan(statistics.min));
  EXPECT_TRUE(std::isnan(statistics.max));
}

// Trajectory poses at stamps 10…14 and relations whose ground truth is off by known amounts.
struct KnownErrors {
  std::vector<io::StampedPose> trajectory;
  std::vector<Relation> relations;

  explicit KnownErrors(double stamp_offset = 0.0) {
    for (int i = 0; i < 5; ++i) {
      trajectory.push_back({10.0 + i + stamp_offset, {1.0 * i, 0.5 * i, 0.3 * i}});
    }
    // (dx, dy, dtheta in degrees) = estimated − ground truth; |(dx, dy)| = 0.1, 0.2, 0.3, 0.4.
    const double errors[4][3] = {
        {0.1, 0.0, 1.0}, {0.0, 0.2, -2.0}, {0.18, 0.24, 3.0}, {0.24, -0.32, -4.0}};
    for (int i = 0; i < 4; ++i) {
      const Pose2 estimated = Relative(trajectory[i].pose, trajectory[i + 1].pose);
      relations.push_back({10.0 + i,
                           11.0 + i,
                           {estimated.x - errors[i][0], estimated.y - errors[i][1],
                            estimated.theta - errors[i][2] * kRadiansPerDegree}});
    }
  }
};

void ExpectKnownStatistics(const Report& report) {
  EXPECT_EQ(report.relations, 4u);
  EXPECT_EQ(report.used, 4u);
  EXPECT_EQ(report.unmatched, 0u);
  // Translational 0.1, 0.2, 0.3, 0.4 m; rotational 1, 2, 3, 4 deg.
  ExpectStatistics(report.translational_abs, 0.25, std::sqrt(0.0125), 0.1, 0.4, 4);
  ExpectStatistics(report.translational_sq, 0.075, std::sqrt(0.003225), 0.01, 0.16, 4);
  ExpectStatistics(report.rotational_abs_deg, 2.5, std::sqrt(1.25), 1.0, 4.0, 4);
  ExpectStatistics(report.rotational_sq_deg2, 7.5, std::sqrt(32.25), 1.0, 16.0, 4);
}

TEST(Evaluate, KnownErrorsGiveExactStatistics) {
  const KnownErrors data;
  const Report report = Evaluate(data.trajectory, data.relations, {});
  ExpectKnownStatistics(report);
  ASSERT_EQ(report.per_relation.size(), 4u);
  const RelationResult& third = report.per_relation[2];
  EXPECT_NEAR(third.dx, 0.18, kExact);
  EXPECT_NEAR(third.dy, 0.24, kExact);
  EXPECT_NEAR(third.dtheta, 3.0 * kRadiansPerDegree, kExact);
  EXPECT_NEAR(third.translational_error, 0.3, kExact);
  EXPECT_NEAR(third.rotational_error_deg, 3.0, kExact);
  EXPECT_EQ(third.match1.source, PoseSource::kTrajectory);
  EXPECT_EQ(report.endpoints_from_odometry, 0u);
  EXPECT_EQ(report.endpoints_beyond_tolerance, 0u);
}

TEST(Evaluate, TrajectoryOrderDoesNotMatter) {
  KnownErrors data;
  std::swap(data.trajectory[0], data.trajectory[4]);
  std::swap(data.trajectory[1], data.trajectory[3]);
  ExpectKnownStatistics(Evaluate(data.trajectory, data.relations, {}));
}

TEST(Evaluate, WrapsTheAngleDifference) {
  const std::vector<io::StampedPose> trajectory = {{0.0, {0, 0, 0}}, {1.0, {1, 0, 3.1}}};
  const std::vector<Relation> relations = {{0.0, 1.0, {1, 0, -3.1}}};
  const Report report = Evaluate(trajectory, relations, {});
  const double wrapped = 6.2 - 2.0 * std::numbers::pi;  // 3.1 − (−3.1), wrapped
  EXPECT_NEAR(report.per_relation[0].dtheta, wrapped, kExact);
  EXPECT_NEAR(report.rotational_abs_deg.mean, std::abs(wrapped) / kRadiansPerDegree, 1e-9);
}

TEST(Evaluate, TrajectoryComposedFromTheRelationsHasZeroError) {
  // A chain of relations, the trajectory built by composing them, and long-range relations that
  // are the composition of several chain links.
  std::vector<Relation> chain;
  std::vector<io::StampedPose> trajectory = {{100.0, {2.0, -1.0, 0.3}}};
  for (int i = 0; i < 50; ++i) {
    const Pose2 motion{0.5 + 0.1 * std::sin(i), 0.2 * std::cos(1.3 * i), 0.4 * std::sin(0.7 * i)};
    const double stamp = 100.0 + 0.5 * i;
    chain.push_back({stamp, stamp + 0.5, motion});
    trajectory.push_back({stamp + 0.5, Compose(trajectory.back().pose, motion)});
  }
  std::vector<Relation> relations = chain;
  for (int i = 0; i + 10 <= 50; i += 3) {
    Pose2 motion;
    for (int k = i; k < i + 10; ++k) motion = Compose(motion, chain[k].motion);
    relations.push_back({chain[i].stamp1, chain[i + 9].stamp2, motion});
  }
  const Report report = Evaluate(trajectory, relations, {});
  EXPECT_EQ(report.used, relations.size());
  EXPECT_LT(report.translational_abs.max, 1e-12);
  EXPECT_LT(report.rotational_abs_deg.max, 1e-10);
}

TEST(Evaluate, StampsWithinToleranceUseTheNearestPose) {
  for (const double offset : {0.05, -0.09}) {
    const KnownErrors data(offset);
    const Report report = Evaluate(data.trajectory, data.relations, {});
    ExpectKnownStatistics(report);
    EXPECT_EQ(report.endpoints_beyond_tolerance, 0u);
    EXPECT_EQ(report.per_relation[0].match1.source, PoseSource::kTrajectory);
    EXPECT_NEAR(report.per_relation[0].match1.gap, std::abs(offset), 1e-12);
  }
}

TEST(Evaluate, StampsBeyondToleranceWithoutOdometryUseTheNearestPoseAndCountIt) {
  const auto trajectory = TrueTrajectory({0, 10, 20});
  const std::vector<Relation> relations = {TrueRelation(4, 13)};
  const Report report = Evaluate(trajectory, relations, {});
  EXPECT_EQ(report.used, 1u);
  EXPECT_EQ(report.endpoints_beyond_tolerance, 2u);
  EXPECT_DOUBLE_EQ(report.largest_gap_beyond_tolerance, 4.0);
  const RelationResult& result = report.per_relation[0];
  EXPECT_EQ(result.match1.source, PoseSource::kNearestBeyondTolerance);
  EXPECT_EQ(result.match2.source, PoseSource::kNearestBeyondTolerance);
  // Stamp 4 takes the pose at 0, stamp 13 the pose at 10.
  const Pose2 estimated = Relative(TruePose(0), TruePose(10));
  EXPECT_NEAR(result.dx, estimated.x - relations[0].motion.x, kExact);
  EXPECT_NEAR(result.dy, estimated.y - relations[0].motion.y, kExact);
  EXPECT_GT(result.translational_error, 0.5);
}

TEST(Evaluate, StampsBeyondToleranceWithOdometryComposeTheOdometryIncrement) {
  const auto trajectory = TrueTrajectory({0, 10, 20});
  const std::vector<Relation> relations = {TrueRelation(4, 13), TrueRelation(10, 21)};
  const Report report = Evaluate(trajectory, relations, {}, TrueOdometry(-2, 30));
  EXPECT_EQ(report.used, 2u);
  EXPECT_EQ(report.endpoints_from_odometry, 3u);  // 4, 13 and 21; 10 is a trajectory stamp
  EXPECT_EQ(report.endpoints_beyond_tolerance, 0u);
  EXPECT_EQ(report.per_relation[0].match1.source, PoseSource::kOdometry);
  EXPECT_EQ(report.per_relation[1].match1.source, PoseSource::kTrajectory);
  EXPECT_LT(report.translational_abs.max, 1e-12);
  EXPECT_LT(report.rotational_abs_deg.max, 1e-10);
}

TEST(Evaluate, OdometryIsInterpolatedBetweenSamples) {
  // Straight driving at a constant rate: linear interpolation is exact.
  std::vector<io::OdometrySample> odometry;
  for (int t = 0; t <= 10; ++t) odometry.push_back({double(t), {2.0 * t, 1.0, 0.0}});
  const std::vector<io::StampedPose> trajectory = {{0.0, {0, 0, 0}}, {10.0, {20, 0, 0}}};
  const std::vector<Relation> relations = {{2.5, 7.25, {9.5, 0, 0}}};
  const Report report = Evaluate(trajectory, relations, {}, odometry);
  EXPECT_EQ(report.endpoints_from_odometry, 2u);
  EXPECT_LT(report.translational_abs.max, 1e-12);
}

TEST(Evaluate, StampsFarOutsideTheTrajectoryAreUnmatched) {
  const auto trajectory = TrueTrajectory({0, 10, 20});
  const std::vector<Relation> relations = {TrueRelation(10, 20.5), TrueRelation(10, 22),
                                           TrueRelation(-5, 10), TrueRelation(10, 35)};
  const Report without = Evaluate(trajectory, relations, {});
  EXPECT_EQ(without.relations, 4u);
  EXPECT_EQ(without.used, 1u);  // 20.5 lies within the 1 s margin
  EXPECT_EQ(without.unmatched, 3u);
  EXPECT_EQ(without.per_relation[0].match2.source, PoseSource::kNearestBeyondTolerance);
  EXPECT_FALSE(without.per_relation[1].used);
  EXPECT_EQ(without.per_relation[1].match1.source, PoseSource::kTrajectory);
  EXPECT_EQ(without.per_relation[1].match2.source, PoseSource::kNone);
  EXPECT_EQ(without.translational_abs.count, 1u);

  // Odometry bridges inside the span only: beyond it, it would stand in for the SLAM result.
  const auto odometry = TrueOdometry(-2, 30);
  const Report with = Evaluate(trajectory, relations, {}, odometry);
  EXPECT_EQ(with.used, 1u);
  EXPECT_EQ(with.per_relation[0].match2.source, PoseSource::kOdometry);
  EXPECT_EQ(with.unmatched, 3u);

  // Unless asked to; odometry over [−2, 30] s then covers every stamp but 35 and −5.
  EvaluateOptions beyond;
  beyond.odometry_beyond_span = true;
  const Report extended = Evaluate(trajectory, relations, beyond, odometry);
  EXPECT_EQ(extended.used, 2u);
  EXPECT_TRUE(extended.per_relation[1].used);
  EXPECT_EQ(extended.per_relation[1].match2.source, PoseSource::kOdometry);
  EXPECT_FALSE(extended.per_relation[2].used);
  EXPECT_FALSE(extended.per_relation[3].used);

  EvaluateOptions wide;
  wide.span_margin = 20.0;
  EXPECT_EQ(Evaluate(trajectory, relations, wide).unmatched, 0u);
}

TEST(Evaluate, EmptyTrajectoryLeavesEveryRelationUnmatched) {
  const std::vector<Relation> relations = {TrueRelation(1, 2), TrueRelation(2, 3)};
  const Report report = Evaluate({}, relations, {}, TrueOdometry(0, 5));
  EXPECT_EQ(report.relations, 2u);
  EXPECT_EQ(report.used, 0u);
  EXPECT_EQ(report.unmatched, 2u);
  EXPECT_EQ(report.per_relation.size(), 2u);
  EXPECT_TRUE(std::isnan(report.translational_abs.mean));
  const nlohmann::json json = ToJson(report);
  EXPECT_TRUE(json["trans_abs"]["mean"].is_null());
  EXPECT_EQ(json["unmatched"], 2);
}

TEST(ToJson, HasExactlyTheDocumentedKeys) {
  const KnownErrors data;
  const nlohmann::json json = ToJson(Evaluate(data.trajectory, data.relations, {}));
  std::set<std::string> keys;
  for (const auto& [key, value] : json.items()) keys.insert(key);
  EXPECT_EQ(keys, (std::set<std::string>{"relations", "used", "unmatched", "trans_abs", "trans_sq",
                                         "rot_abs_deg", "rot_sq_deg2"}));
  for (const char* statistics : {"trans_abs", "trans_sq", "rot_abs_deg", "rot_sq_deg2"}) {
    std::set<std::string> fields;
    for (const auto& [key, value] : json[statistics].items()) {
      fields.insert(key);
      EXPECT_TRUE(value.is_number_float()) << statistics << "." << key;
    }
    EXPECT_EQ(fields, (std::set<std::string>{"mean", "std", "min", "max"})) << statistics;
  }
  EXPECT_EQ(json["relations"], 4);
  EXPECT_EQ(json["used"], 4);
  EXPECT_EQ(json["unmatched"], 0);
  EXPECT_NEAR(json["trans_abs"]["mean"].get<double>(), 0.25, kExact);
  EXPECT_NEAR(json["rot_sq_deg2"]["max"].get<double>(), 16.0, kExact);
}

}  // namespace
}  // namespace dgmap::eval
