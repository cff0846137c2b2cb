#pragma once
// Ground-truth relations for the Kümmerle et al. (2009) metric, chosen as the benchmark files are:
// many short relations between scans a few tenths of a metre apart along the path, plus relations
// between revisits of the same place, which only a map with closed loops gets right.

#include <cstddef>
#include <span>
#include <vector>

#include "eval/relation.h"
#include "io/log.h"

namespace dgmap::sim {

struct RelationOptions {
  // Consecutive relation endpoints: the next scan after this much travel or turn.
  double spacing = 0.4;          // metres of path
  double angular_spacing = 0.4;  // radians turned
  // A revisit pairs a scan with an earlier one at most this far away and this differently
  // headed (so the two scans overlap), after at least revisit_min_travel metres of path between.
  double revisit_max_distance = 1.0;  // m
  double revisit_max_angle = 0.5;     // rad
  double revisit_min_travel = 10.0;   // m
  double revisit_spacing = 1.0;       // m of path between the later ends of two revisit relations
};

struct SelectedRelations {
  // Between poses of the ground truth, motion = Relative(pose1, pose2); sorted by (stamp2, stamp1).
  std::vector<eval::Relation> relations;
  std::size_t revisits = 0;  // how many of them pair revisits
};

// `ground_truth` in stamp order.
SelectedRelations SelectRelations(std::span<const io::StampedPose> ground_truth,
                                  const RelationOptions& options = {});

}  // namespace dgmap::sim
