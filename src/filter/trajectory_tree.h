#pragma once
// The trajectory tree: each particle's history is a chain of nodes to its ancestors, shared between
// particles with a common ancestry. Appending is O(1); nothing walks the tree during filtering.

#include <cstdint>
#include <memory>
#include <vector>

#include "geometry/pose.h"

namespace dgmap::filter {

class TrajectoryNode {
 public:
  TrajectoryNode(geometry::Pose2 pose, std::uint64_t frame, std::shared_ptr<const TrajectoryNode> parent)
      : pose_(pose), frame_(frame), parent_(std::move(parent)) {}
  TrajectoryNode(const TrajectoryNode&) = delete;
  TrajectoryNode& operator=(const TrajectoryNode&) = delete;
  // Unlinks long chains iteratively, so freeing a trajectory of a million nodes does not recurse.
  ~TrajectoryNode();

  const geometry::Pose2& pose() const { return pose_; }
  std::uint64_t frame() const { return frame_; }  // index of the log frame this pose belongs to
  const TrajectoryNode* parent() const { return parent_.get(); }

 private:
  geometry::Pose2 pose_;
  std::uint64_t frame_;
  mutable std::shared_ptr<const TrajectoryNode> parent_;
};

using TrajectoryHandle = std::shared_ptr<const TrajectoryNode>;

inline TrajectoryNode::~TrajectoryNode() {
  std::shared_ptr<const TrajectoryNode> next = std::move(parent_);
  while (next && next.use_count() == 1) {
    std::shared_ptr<const TrajectoryNode> after = std::move(next->parent_);
    next = std::move(after);  // frees the node we held alone, whose parent we have taken
  }
}

struct TrajectoryPoint {
  std::uint64_t frame;
  geometry::Pose2 pose;
};

// The chain from the root to `leaf`, oldest first. O(length): for output only.
inline std::vector<TrajectoryPoint> Unroll(const TrajectoryHandle& leaf) {
  std::vector<TrajectoryPoint> points;
  for (const TrajectoryNode* node = leaf.get(); node != nullptr; node = node->parent())
    points.push_back({node->frame(), node->pose()});
  return {points.rbegin(), points.rend()};
}

}  // namespace dgmap::filter
