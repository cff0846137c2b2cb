#include "sim/world.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace dgmap::sim {
namespace {

using geometry::Point2;

constexpr double kInfinity = std::numeric_limits<double>::infinity();

double Cross(Point2 a, Point2 b) { return a.x * b.y - a.y * b.x; }

// A regular lattice of square cells laid over the world, for walking rays through.
struct Lattice {
  Point2 origin;  // world position of the corner of cell (0, 0)
  double cell_size = 1.0;
  int columns = 0;
  int rows = 0;
};

// Visits, in order, the cells the ray origin + t·direction crosses for t in [0, max_t]
// (Amanatides & Woo). visit(x, y, t_entry, t_exit) returns true to stop the walk.
template <typename Visit>
void WalkCells(Point2 origin, Point2 direction, double max_t, const Lattice& lattice,
               Visit&& visit) {
  // Clip the ray to the lattice's box first, so rays may start outside it.
  double t_begin = 0.0;
  double t_end = max_t;
  const double low[2] = {lattice.origin.x, lattice.origin.y};
  const double high[2] = {lattice.origin.x + lattice.columns * lattice.cell_size,
                          lattice.origin.y + lattice.rows * lattice.cell_size};
  const double start[2] = {origin.x, origin.y};
  const double step[2] = {direction.x, direction.y};
  for (int axis = 0; axis < 2; ++axis) {
    if (step[axis] == 0.0) {
      if (start[axis] < low[axis] || start[axis] >= high[axis]) return;
      continue;
    }
    double t1 = (low[axis] - start[axis]) / step[axis];
    double t2 = (high[axis] - start[axis]) / step[axis];
    if (t1 > t2) std::swap(t1, t2);
    t_begin = std::max(t_begin, t1);
    t_end = std::min(t_end, t2);
  }
  if (t_begin > t_end) return;

  const auto cell_of = [&](double world, double corner, int count) {
    const int index = static_cast<int>(std::floor((world - corner) / lattice.cell_size));
    return std::clamp(index, 0, count - 1);
  };
  int x = cell_of(origin.x + t_begin * direction.x, lattice.origin.x, lattice.columns);
  int y = cell_of(origin.y + t_begin * direction.y, lattice.origin.y, lattice.rows);
  const int step_x = direction.x > 0.0 ? 1 : -1;
  const int step_y = direction.y > 0.0 ? 1 : -1;
  // t at which the ray crosses the next cell boundary in x (y), measured from the true origin.
  const auto next_crossing = [&](int index, double corner, double from, double d) {
    if (d == 0.0) return kInfinity;
    const double boundary = corner + (index + (d > 0.0 ? 1 : 0)) * lattice.cell_size;
    return (boundary - from) / d;
  };
  double next_x = next_crossing(x, lattice.origin.x, origin.x, direction.x);
  double next_y = next_crossing(y, lattice.origin.y, origin.y, direction.y);
  const double delta_x = direction.x == 0.0 ? kInfinity : lattice.cell_size / std::abs(direction.x);
  const double delta_y = direction.y == 0.0 ? kInfinity : lattice.cell_size / std::abs(direction.y);

  double t_entry = t_begin;
  while (true) {
    const double t_exit = std::min({next_x, next_y, t_end});
    if (visit(x, y, t_entry, t_exit)) return;
    if (t_exit >= t_end) return;
    t_entry = t_exit;
    if (next_x < next_y) {
      x += step_x;
      next_x += delta_x;
      if (x < 0 || x >= lattice.columns) return;
    } else {
      y += step_y;
      next_y += delta_y;
      if (y < 0 || y >= lattice.rows) return;
    }
  }
}

// t of the ray's crossing with the segment, if any at t > 0. Endpoints count as part of the
// segment (with a little slack) so a ray through a shared corner of two walls cannot slip between.
std::optional<double> Intersect(Point2 origin, Point2 direction, const Segment& segment) {
  const Point2 edge = segment.b - segment.a;
  const double denominator = Cross(direction, edge);
  if (std::abs(denominator) < 1e-15) return std::nullopt;  // parallel: grazing counts as a miss
  const Point2 offset = segment.a - origin;
  const double t = Cross(offset, edge) / denominator;
  const double u = Cross(offset, direction) / denominator;
  constexpr double kSlack = 1e-9;
  if (t <= kSlack || u < -kSlack || u > 1.0 + kSlack) return std::nullopt;
  return t;
}

}  // namespace

double DistanceToSegment(Point2 p, const Segment& segment) {
  const Point2 edge = segment.b - segment.a;
  const double length_squared = geometry::SquaredNorm(edge);
  double u = 0.0;
  if (length_squared > 0.0) {
    u = std::clamp(((p.x - segment.a.x) * edge.x + (p.y - segment.a.y) * edge.y) / length_squared,
                   0.0, 1.0);
  }
  return std::sqrt(geometry::SquaredNorm(p - (segment.a + u * edge)));
}

Bounds World::bounds() const {
  Bounds bounds{{kInfinity, kInfinity}, {-kInfinity, -kInfinity}};
  for (const Segment& segment : outline()) {
    for (const Point2 p : {segment.a, segment.b}) {
      bounds.min = {std::min(bounds.min.x, p.x), std::min(bounds.min.y, p.y)};
      bounds.max = {std::max(bounds.max.x, p.x), std::max(bounds.max.y, p.y)};
    }
  }
  return bounds;
}

double World::Clearance(Point2 p) const {
  double nearest = kInfinity;
  for (const Segment& segment : outline())
    nearest = std::min(nearest, DistanceToSegment(p, segment));
  return nearest;
}

SegmentWorld::SegmentWorld(std::vector<Segment> segments) : segments_(std::move(segments)) {
  if (segments_.empty()) throw std::invalid_argument("a world needs at least one segment");
  const Bounds box = bounds();
  const double width = box.max.x - box.min.x;
  const double height = box.max.y - box.min.y;
  // About one metre per bucket, a few walls each; coarser for huge worlds to bound the memory.
  constexpr double kMaxBuckets = 4.0e6;
  bucket_size_ = std::max(1.0, std::sqrt((width + 2.0) * (height + 2.0) / kMaxBuckets));
  // One spare bucket on every side, so walls on the box's edge sit well inside the lattice.
  grid_origin_ = {box.min.x - bucket_size_, box.min.y - bucket_size_};
  columns_ = static_cast<int>(std::ceil(width / bucket_size_)) + 2;
  rows_ = static_cast<int>(std::ceil(height / bucket_size_)) + 2;

  // Each segment goes into every bucket its bounding box touches: exact for the axis-aligned walls
  // that make up most worlds, conservative (never missing) for the others.
  const auto bucket_range = [&](const Segment& s) {
    const auto index = [&](double value, double corner, int count) {
      return std::clamp(static_cast<int>(std::floor((value - corner) / bucket_size_)), 0,
                        count - 1);
    };
    constexpr double kMargin = 1e-6;
    return std::array<int, 4>{index(std::min(s.a.x, s.b.x) - kMargin, grid_origin_.x, columns_),
                              index(std::max(s.a.x, s.b.x) + kMargin, grid_origin_.x, columns_),
                              index(std::min(s.a.y, s.b.y) - kMargin, grid_origin_.y, rows_),
                              index(std::max(s.a.y, s.b.y) + kMargin, grid_origin_.y, rows_)};
  };
  const std::size_t bucket_count = static_cast<std::size_t>(columns_) * rows_;
  std::vector<std::uint32_t> counts(bucket_count + 1, 0);
  for (const Segment& segment : segments_) {
    const auto [x0, x1, y0, y1] = bucket_range(segment);
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) ++counts[static_cast<std::size_t>(y) * columns_ + x + 1];
  }
  bucket_begin_.resize(bucket_count + 1, 0);
  for (std::size_t b = 0; b < bucket_count; ++b)
    bucket_begin_[b + 1] = bucket_begin_[b] + counts[b + 1];
  bucket_items_.resize(bucket_begin_.back());
  std::vector<std::uint32_t> fill(bucket_begin_.begin(), bucket_begin_.end() - 1);
  for (std::uint32_t i = 0; i < segments_.size(); ++i) {
    const auto [x0, x1, y0, y1] = bucket_range(segments_[i]);
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x)
        bucket_items_[fill[static_cast<std::size_t>(y) * columns_ + x]++] = i;
  }
}

std::span<const std::uint32_t> SegmentWorld::Bucket(int x, int y) const {
  const std::size_t b = static_cast<std::size_t>(y) * columns_ + x;
  return std::span<const std::uint32_t>(bucket_items_)
      .subspan(bucket_begin_[b], bucket_begin_[b + 1] - bucket_begin_[b]);
}

std::optional<double> SegmentWorld::CastRay(Point2 origin, Point2 direction,
                                            double max_range) const {
  double nearest = max_range;
  const Lattice lattice{grid_origin_, bucket_size_, columns_, rows_};
  WalkCells(origin, direction, max_range, lattice, [&](int x, int y, double, double t_exit) {
    for (const std::uint32_t i : Bucket(x, y)) {
      if (const auto t = Intersect(origin, direction, segments_[i]); t && *t < nearest)
        nearest = *t;
    }
    // A hit found so far may lie in a later bucket (long walls span many); stop only once the
    // nearest hit is no farther than where this bucket ends.
    return nearest <= t_exit;
  });
  if (nearest < max_range) return nearest;
  return std::nullopt;
}

std::optional<double> SegmentWorld::CastRayThroughAll(Point2 origin, Point2 direction,
                                                      double max_range) const {
  double nearest = max_range;
  for (const Segment& segment : segments_) {
    if (const auto t = Intersect(origin, direction, segment); t && *t < nearest) nearest = *t;
  }
  if (nearest < max_range) return nearest;
  return std::nullopt;
}

GridWorld::GridWorld(std::vector<std::uint8_t> occupied, int width, int height, double resolution,
                     Point2 origin)
    : occupied_(std::move(occupied)),
      width_(width),
      height_(height),
      resolution_(resolution),
      origin_(origin) {
  if (width <= 0 || height <= 0 || occupied_.size() != static_cast<std::size_t>(width) * height) {
    throw std::invalid_argument("grid world: " + std::to_string(occupied_.size()) +
                                " cells do not make a " + std::to_string(width) + " x " +
                                std::to_string(height) + " grid");
  }
  if (!(resolution > 0.0)) throw std::invalid_argument("grid world: resolution must be positive");
  BuildOutline();
  if (outline_.empty()) throw std::invalid_argument("grid world: no occupied cell");
}

std::optional<double> GridWorld::CastRay(Point2 origin, Point2 direction, double max_range) const {
  std::optional<double> hit;
  const Lattice lattice{origin_, resolution_, width_, height_};
  WalkCells(origin, direction, max_range, lattice, [&](int x, int y, double t_entry, double) {
    if (!occupied(x, y)) return false;
    if (t_entry < max_range) hit = t_entry;
    return true;
  });
  return hit;
}

void GridWorld::BuildOutline() {
  // Cell edges between an occupied and a free cell, merged into maximal straight runs.
  const auto corner = [&](int x, int y) {
    return Point2{origin_.x + x * resolution_, origin_.y + y * resolution_};
  };
  for (int y = 0; y <= height_; ++y) {
    int run_start = -1;
    for (int x = 0; x <= width_; ++x) {
      const bool edge = x < width_ && occupied(x, y - 1) != occupied(x, y);
      if (edge && run_start < 0) run_start = x;
      if (!edge && run_start >= 0) {
        outline_.push_back({corner(run_start, y), corner(x, y)});
        run_start = -1;
      }
    }
  }
  for (int x = 0; x <= width_; ++x) {
    int run_start = -1;
    for (int y = 0; y <= height_; ++y) {
      const bool edge = y < height_ && occupied(x - 1, y) != occupied(x, y);
      if (edge && run_start < 0) run_start = y;
      if (!edge && run_start >= 0) {
        outline_.push_back({corner(x, run_start), corner(x, y)});
        run_start = -1;
      }
    }
  }
}

}  // namespace dgmap::sim
