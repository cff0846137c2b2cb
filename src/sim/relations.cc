#include "sim/relations.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <tuple>

namespace dgmap::sim {

SelectedRelations SelectRelations(std::span<const io::StampedPose> ground_truth,
                                  const RelationOptions& options) {
  SelectedRelations selected;
  std::vector<eval::Relation>& relations = selected.relations;
  if (ground_truth.empty()) return selected;
  const auto relate = [&](std::size_t from, std::size_t to) {
    relations.push_back({ground_truth[from].stamp, ground_truth[to].stamp,
                         geometry::Relative(ground_truth[from].pose, ground_truth[to].pose)});
  };

  // 1. Key scans: the first scan, then the next one after `spacing` of travel or
  //    `angular_spacing` of turn; consecutive key scans make the short relations.
  std::vector<std::size_t> keys{0};
  std::vector<double> travel_at_key{0.0};  // path length driven up to each key scan
  double travel = 0.0;
  double travel_since_key = 0.0;
  double turn_since_key = 0.0;
  for (std::size_t i = 1; i < ground_truth.size(); ++i) {
    const geometry::Pose2 step = geometry::Relative(ground_truth[i - 1].pose, ground_truth[i].pose);
    travel += std::hypot(step.x, step.y);
    travel_since_key += std::hypot(step.x, step.y);
    turn_since_key += std::abs(step.theta);
    if (travel_since_key >= options.spacing || turn_since_key >= options.angular_spacing) {
      relate(keys.back(), i);
      keys.push_back(i);
      travel_at_key.push_back(travel);
      travel_since_key = 0.0;
      turn_since_key = 0.0;
    }
  }

  // 2. Revisits: for each key scan, the nearest earlier key scan of the same place and heading,
  //    reached over a long stretch of path; thinned so they do not crowd one place.
  double last_revisit_travel = -std::numeric_limits<double>::infinity();
  for (std::size_t j = 0; j < keys.size(); ++j) {
    if (travel_at_key[j] - last_revisit_travel < options.revisit_spacing) continue;
    const geometry::Pose2& later = ground_truth[keys[j]].pose;
    std::size_t best = keys.size();
    double best_distance = options.revisit_max_distance;
    for (std::size_t i = 0;
         i < j && travel_at_key[j] - travel_at_key[i] >= options.revisit_min_travel; ++i) {
      const geometry::Pose2& earlier = ground_truth[keys[i]].pose;
      const double distance = std::hypot(later.x - earlier.x, later.y - earlier.y);
      if (distance <= best_distance &&
          std::abs(geometry::NormalizeAngle(later.theta - earlier.theta)) <=
              options.revisit_max_angle) {
        best = i;
        best_distance = distance;
      }
    }
    if (best == keys.size()) continue;
    relate(keys[best], keys[j]);
    ++selected.revisits;
    last_revisit_travel = travel_at_key[j];
  }

  std::sort(relations.begin(), relations.end(),
            [](const eval::Relation& a, const eval::Relation& b) {
              return std::tie(a.stamp2, a.stamp1) < std::tie(b.stamp2, b.stamp1);
            });
  return selected;
}

}  // namespace dgmap::sim
