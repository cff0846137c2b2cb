// The evaluation on the real benchmark files in DGMAP_DATASETS (../shared/datasets); the files are
// required, so a missing one fails the test.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <queue>

#include "eval/metric.h"
#include "eval/trajectory_io.h"
#include "testing/paths.h"

namespace dgmap::eval {
namespace {

std::filesystem::path Dataset(const std::string& file) {
  const std::filesystem::path path = testing::DatasetsDir() / file;
  return std::filesystem::exists(path) ? path : std::filesystem::path();
}

TEST(Datasets, ReadsTheIntelAndAcesRelations) {
  const std::filesystem::path intel = Dataset("intel/intel.relations");
  ASSERT_FALSE(intel.empty()) << "missing from " << testing::DatasetsDir();
  const std::filesystem::path aces = Dataset("aces/aces.relations");
  ASSERT_FALSE(aces.empty()) << "missing from " << testing::DatasetsDir();
  const auto intel_relations = ReadRelations(intel);
  ASSERT_EQ(intel_relations.size(), 2984u);
  EXPECT_DOUBLE_EQ(intel_relations[0].stamp1, 976052905.167303);
  EXPECT_DOUBLE_EQ(intel_relations[0].motion.theta, -1.682210);
  const auto aces_relations = ReadRelations(aces);
  ASSERT_EQ(aces_relations.size(), 1279u);
  EXPECT_DOUBLE_EQ(aces_relations[0].stamp1, 90.239599);
  EXPECT_DOUBLE_EQ(aces_relations[0].motion.x, 0.422330);
}

// Poses for every stamp of the relations, found by walking a spanning forest of the relation
// graph (it has several components); returns the forest's relations.
std::vector<Relation> SpanningForest(const std::vector<Relation>& relations,
                                     std::vector<io::StampedPose>& trajectory) {
  std::multimap<double, std::pair<double, geometry::Pose2>> edges;  // stamp → (stamp, motion)
  for (const Relation& relation : relations) {
    edges.insert({relation.stamp1, {relation.stamp2, relation.motion}});
    edges.insert({relation.stamp2, {relation.stamp1, geometry::Inverse(relation.motion)}});
  }
  std::map<double, geometry::Pose2> poses;
  std::vector<Relation> forest;
  for (const auto& [root, ignored] : edges) {
    if (poses.contains(root)) continue;
    // Each component gets its own arbitrary origin: the metric only sees relative poses.
    poses[root] = {};
    std::queue<double> pending;
    pending.push(root);
    while (!pending.empty()) {
      const double stamp = pending.front();
      pending.pop();
      const auto [first, last] = edges.equal_range(stamp);
      for (auto edge = first; edge != last; ++edge) {
        const auto& [next, motion] = edge->second;
        if (poses.contains(next)) continue;
        poses[next] = geometry::Compose(poses[stamp], motion);
        forest.push_back({stamp, next, motion});
        pending.push(next);
      }
    }
  }
  for (const auto& [stamp, pose] : poses) trajectory.push_back({stamp, pose});
  return forest;
}

TEST(Datasets, TrajectoryComposedFromIntelRelationsHasZeroErrorOnThem) {
  const std::filesystem::path path = Dataset("intel/intel.relations");
  ASSERT_FALSE(path.empty()) << "missing from " << testing::DatasetsDir();
  const auto relations = ReadRelations(path);
  std::vector<io::StampedPose> trajectory;
  const std::vector<Relation> forest = SpanningForest(relations, trajectory);
  EXPECT_EQ(trajectory.size(), 1791u);  // the distinct stamps (PROVENANCE.md)
  const Report report = Evaluate(trajectory, forest, {});
  EXPECT_EQ(report.used, forest.size());
  EXPECT_LT(report.translational_abs.max, 1e-9);
  EXPECT_LT(report.rotational_abs_deg.max, 1e-7);
  // Off the forest the relations need not agree (they are measurements, not a graph solution),
  // but every stamp is found exactly.
  const Report all = Evaluate(trajectory, relations, {});
  EXPECT_EQ(all.used, relations.size());
  EXPECT_EQ(all.endpoints_beyond_tolerance, 0u);
}

// The derived logs carry odometry in the FLASER pose slot; as a "SLAM result" they must match
// every relation stamp exactly (PROVENANCE.md: all endpoints equal a scan stamp to the µs).
void ExpectOdometryTrajectoryMatchesEveryStamp(const std::string& name, std::size_t scans,
                                               std::size_t odometry_samples,
                                               std::size_t relation_count) {
  const std::filesystem::path log = Dataset(name + "/" + name + ".derived.clf.gz");
  ASSERT_FALSE(log.empty()) << "missing from " << testing::DatasetsDir();
  const std::filesystem::path relations_path = Dataset(name + "/" + name + ".relations");
  ASSERT_FALSE(relations_path.empty()) << "missing from " << testing::DatasetsDir();
  const auto trajectory = ReadTrajectory(log);
  EXPECT_EQ(trajectory.size(), scans);
  const auto odometry = ReadOdometry(log);
  EXPECT_EQ(odometry.size(), odometry_samples);
  const auto relations = ReadRelations(relations_path);
  const Report report = Evaluate(trajectory, relations, {}, odometry);
  EXPECT_EQ(report.relations, relation_count);
  EXPECT_EQ(report.used, relation_count);
  EXPECT_EQ(report.endpoints_from_odometry, 0u);
  for (const RelationResult& result : report.per_relation) {
    ASSERT_LT(result.match1.gap, 1e-6);
    ASSERT_LT(result.match2.gap, 1e-6);
  }
  // Raw odometry drifts (Intel's by metres over its loop-closing relations): only sanity here.
  EXPECT_GT(report.translational_abs.mean, 0.0);
  EXPECT_TRUE(std::isfinite(report.rotational_sq_deg2.std));
  std::printf("%s odometry: trans %.4f ± %.4f m, rot %.3f ± %.3f deg\n", name.c_str(),
              report.translational_abs.mean, report.translational_abs.std,
              report.rotational_abs_deg.mean, report.rotational_abs_deg.std);
}

TEST(Datasets, IntelDerivedLogMatchesEveryRelationStamp) {
  ExpectOdometryTrajectoryMatchesEveryStamp("intel", 13631, 26915, 2984);
}

TEST(Datasets, AcesDerivedLogMatchesEveryRelationStamp) {
  ExpectOdometryTrajectoryMatchesEveryStamp("aces", 7374, 7375, 1279);
}

}  // namespace
}  // namespace dgmap::eval
