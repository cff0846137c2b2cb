#pragma once
// The report's own pictures: trajectories drawn over a map in the map frame, and the processing
// time of every processed scan. Each function returns a standalone SVG document.

#include <cstddef>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "eval/map_image.h"
#include "geometry/pose.h"
#include "io/log.h"

namespace dgmap::report {

// The colour of run `index` in every picture and table of a report (the first three match
// eval::ErrorPlotSvg's series, so that one run has one colour throughout).
std::string RunColor(std::size_t index);
inline constexpr const char* kGroundTruthColor = "#ff7f0e";

// How a trajectory in one frame (e.g. the simulator's world) lies in another (the map frame).
struct Alignment {
  geometry::Pose2 transform;  // maps `from` poses into the frame of `to`
  std::size_t pairs = 0;      // poses matched by stamp
  double rmse = 0.0;          // metres, of the matched positions after the transform
};

// The rigid motion that maps the positions of `from` onto those of `to` with the least squared
// distance (the usual alignment of absolute trajectory error), over the poses whose stamps agree
// within `stamp_tolerance`. Empty with fewer than two matched poses.
std::optional<Alignment> AlignTrajectory(std::span<const io::StampedPose> from,
                                         std::span<const io::StampedPose> to,
                                         double stamp_tolerance);

// Every pose moved by `transform` (transform ⊕ pose).
std::vector<io::StampedPose> Transformed(std::span<const io::StampedPose> trajectory,
                                         const geometry::Pose2& transform);

struct TrajectorySeries {
  std::string label;
  std::string color;
  std::span<const io::StampedPose> poses;  // map frame, any stamp order
  bool dashed = false;
};

// The map picture with each trajectory as a polyline (<polyline class="trajectory">, in series
// order, so the last is drawn on top) and a start marker; the picture widens when a trajectory
// leaves the map, so nothing is clipped. A legend names the series.
std::string TrajectoryOverlaySvg(const eval::MapImage& map,
                                 std::span<const TrajectorySeries> series);

struct ScanTimeSeries {
  std::string label;
  std::string color;
  std::span<const double> milliseconds;  // one per processed scan, in processing order
};

// Milliseconds per processed scan (x: processed scan number) on a linear axis from zero, one
// <polyline class="scan-time"> per series, with each series' mean as a dashed line.
std::string ScanTimeSvg(std::span<const ScanTimeSeries> series);

}  // namespace dgmap::report
