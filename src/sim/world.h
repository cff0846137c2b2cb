#pragma once
// The simulated environment: something a laser ray can hit. Two kinds share one interface: worlds
// made of line segments (the built-in ones and polygon files) and occupancy grids (a user's image).

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "geometry/pose.h"

namespace dgmap::sim {

struct Segment {
  geometry::Point2 a;
  geometry::Point2 b;
};

struct Bounds {
  geometry::Point2 min;
  geometry::Point2 max;
};

// Distance from p to the closest point of the segment.
double DistanceToSegment(geometry::Point2 p, const Segment& segment);

class World {
 public:
  virtual ~World() = default;

  // The distance along the ray origin + t·direction (direction of unit length) to the first
  // obstacle, when there is one at t < max_range.
  virtual std::optional<double> CastRay(geometry::Point2 origin, geometry::Point2 direction,
                                        double max_range) const = 0;

  // The obstacles' boundary as segments: what pictures draw and clearance checks measure against.
  virtual std::span<const Segment> outline() const = 0;

  Bounds bounds() const;
  // Distance from p to the nearest obstacle boundary (brute force; for checks, not for the laser).
  double Clearance(geometry::Point2 p) const;
};

// Walls as line segments, indexed in a uniform grid of buckets so a ray tests only the segments
// of the buckets it crosses.
class SegmentWorld final : public World {
 public:
  explicit SegmentWorld(std::vector<Segment> segments);

  std::optional<double> CastRay(geometry::Point2 origin, geometry::Point2 direction,
                                double max_range) const override;
  std::span<const Segment> outline() const override { return segments_; }

  // The same answer by testing every segment: the reference the bucketed search is checked against.
  std::optional<double> CastRayThroughAll(geometry::Point2 origin, geometry::Point2 direction,
                                          double max_range) const;

 private:
  std::span<const std::uint32_t> Bucket(int x, int y) const;

  std::vector<Segment> segments_;
  geometry::Point2 grid_origin_;
  double bucket_size_ = 1.0;
  int columns_ = 0;
  int rows_ = 0;
  // Compressed bucket lists: bucket b holds bucket_items_[bucket_begin_[b] .. bucket_begin_[b+1]).
  std::vector<std::uint32_t> bucket_begin_;
  std::vector<std::uint32_t> bucket_items_;
};

// An occupancy grid: cell (i, j) covers [origin + i·resolution, origin + (i+1)·resolution) in x
// (likewise j in y); rays stop where they enter an occupied cell. Outside the grid is free.
class GridWorld final : public World {
 public:
  // occupied: width × height values, row j = y index j (row 0 at the bottom), non-zero = occupied.
  GridWorld(std::vector<std::uint8_t> occupied, int width, int height, double resolution,
            geometry::Point2 origin = {});

  std::optional<double> CastRay(geometry::Point2 origin, geometry::Point2 direction,
                                double max_range) const override;
  std::span<const Segment> outline() const override { return outline_; }

  int width() const { return width_; }
  int height() const { return height_; }
  double resolution() const { return resolution_; }
  bool occupied(int x, int y) const {
    return x >= 0 && y >= 0 && x < width_ && y < height_ && occupied_[Index(x, y)] != 0;
  }

 private:
  std::size_t Index(int x, int y) const {
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(width_) +
           static_cast<std::size_t>(x);
  }
  void BuildOutline();

  std::vector<std::uint8_t> occupied_;
  int width_ = 0;
  int height_ = 0;
  double resolution_ = 0.05;
  geometry::Point2 origin_;
  std::vector<Segment> outline_;
};

}  // namespace dgmap::sim
