#pragma once
// What an evaluation writes besides its numbers: the per-relation error table, the error plot of
// the paper's Fig. 9d and an overview picture of the trajectory over the map. The *Svg functions
// return the document; the Write* functions store it and throw std::runtime_error when they
// cannot.

#include <cstddef>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>

#include "eval/map_image.h"
#include "eval/metric.h"
#include "io/log.h"

namespace dgmap::eval {

// One line "t1 t2 dx dy dtheta trans_err rot_err_deg" per relation, in the report's order, so line
// i is relation i; an unmatched relation's errors are "nan". Metres, radians (dtheta), degrees.
// Escapes &, <, > and " for XML and HTML text and attributes.
std::string EscapeXml(std::string_view text);

void WritePerRelation(const std::filesystem::path& path, const Report& report);

// One curve of the error plot; the report must outlive the call.
struct ErrorPlotSeries {
  std::string label;  // legend text; no legend when every label is empty
  const Report* report = nullptr;
};

// The translational error of every used relation (x: relation index in input order) on a
// logarithmic axis. Each relation is one <circle class="relation">; errors below the axis' lowest
// decade (e.g. zero) sit on that decade.
std::string ErrorPlotSvg(std::span<const ErrorPlotSeries> series);
void WriteErrorPlotSvg(const std::filesystem::path& path, std::span<const ErrorPlotSeries> series);

struct OverviewOptions {
  std::size_t marked_relations = 10;  // the relations with the largest translational error
  double width = 1000.0;              // picture width in pixels when there is no map
};

// The trajectory (any stamp order) drawn over the map picture, if one is given (`map` may be
// null), with the `marked_relations` worst relations as numbered red segments
// (<g class="worst-relation">) between their two estimated poses.
std::string OverviewSvg(std::span<const io::StampedPose> trajectory, const Report& report,
                        const MapImage* map, const OverviewOptions& options = {});
void WriteOverviewSvg(const std::filesystem::path& path,
                      std::span<const io::StampedPose> trajectory, const Report& report,
                      const MapImage* map, const OverviewOptions& options = {});

}  // namespace dgmap::eval
