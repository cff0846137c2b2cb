#include "sim/relations.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <numbers>
#include <vector>

namespace dgmap::sim {
namespace {

constexpr double kPi = std::numbers::pi;

// Two laps of a circle of radius 5 m, a pose every 0.1 s at 0.4 m/s.
std::vector<io::StampedPose> TwoLaps() {
  std::vector<io::StampedPose> poses;
  const double radius = 5.0;
  const double circumference = 2.0 * kPi * radius;
  for (int i = 0; 0.04 * i <= 2.0 * circumference; ++i) {
    const double angle = 0.04 * i / radius;
    poses.push_back({100.0 + 0.1 * i,
                     {radius * std::cos(angle), radius * std::sin(angle),
                      geometry::NormalizeAngle(angle + kPi / 2)}});
  }
  return poses;
}

TEST(SelectRelationsTest, RelationsComposedOnTheGroundTruthGiveZeroError) {
  const std::vector<io::StampedPose> truth = TwoLaps();
  std::map<double, geometry::Pose2> at;
  for (const io::StampedPose& p : truth) at[p.stamp] = p.pose;
  const SelectedRelations selected = SelectRelations(truth);
  ASSERT_GT(selected.relations.size(), 100u);
  for (const eval::Relation& r : selected.relations) {
    ASSERT_TRUE(at.count(r.stamp1) && at.count(r.stamp2));
    // pose1 ⊕ motion must land on pose2.
    const geometry::Pose2 predicted = geometry::Compose(at[r.stamp1], r.motion);
    const geometry::Pose2& actual = at[r.stamp2];
    EXPECT_NEAR(predicted.x, actual.x, 1e-12);
    EXPECT_NEAR(predicted.y, actual.y, 1e-12);
    EXPECT_NEAR(geometry::NormalizeAngle(predicted.theta - actual.theta), 0.0, 1e-12);
  }
}

TEST(SelectRelationsTest, ShortRelationsAreSpacedAndRevisitsPairTheSecondLapWithTheFirst) {
  const RelationOptions options;
  const SelectedRelations selected = SelectRelations(TwoLaps(), options);
  std::size_t short_ones = 0;
  std::size_t revisits = 0;
  for (const eval::Relation& r : selected.relations) {
    const double distance = std::hypot(r.motion.x, r.motion.y);
    if (r.stamp2 - r.stamp1 < 10.0) {
      ++short_ones;
      EXPECT_GE(distance, options.spacing - 1e-6);
      EXPECT_LE(distance, options.spacing + 0.04);  // at most one pose step more
    } else {
      ++revisits;
      // A lap is 78.5 s: the earlier end is about one lap before (within 1 m of path).
      EXPECT_NEAR(r.stamp2 - r.stamp1, 78.5, 2.5);
      EXPECT_LE(distance, options.revisit_max_distance);
      EXPECT_LE(std::abs(r.motion.theta), options.revisit_max_angle);
    }
  }
  EXPECT_EQ(revisits, selected.revisits);
  // 62.8 m of path at 0.4 to 0.44 m spacing; over the second lap a revisit on the first key scan
  // at least 1 m after the last one (every third key scan, 1.32 m).
  EXPECT_GE(short_ones, 142u);
  EXPECT_LE(short_ones, 157u);
  EXPECT_GE(revisits, 22u);
  EXPECT_LE(revisits, 32u);
  // Sorted by the later stamp.
  for (std::size_t i = 1; i < selected.relations.size(); ++i) {
    EXPECT_LE(selected.relations[i - 1].stamp2, selected.relations[i].stamp2);
  }
}

TEST(SelectRelationsTest, TurningInPlaceMakesRelationsToo) {
  std::vector<io::StampedPose> spin;
  for (int i = 0; i <= 100; ++i)
    spin.push_back({0.1 * i, {1.0, 1.0, geometry::NormalizeAngle(0.06 * i)}});
  const SelectedRelations selected = SelectRelations(spin);
  // 0.4 rad spacing takes 7 steps of 0.06 rad: 100 steps make 14 relations.
  EXPECT_EQ(selected.relations.size(), 14u);
  EXPECT_EQ(selected.revisits, 0u);
}

}  // namespace
}  // namespace dgmap::sim
