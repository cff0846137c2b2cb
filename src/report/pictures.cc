#include "report/pictures.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <iterator>
#include <limits>
#include <numeric>
#include <string_view>
#include <vector>

#include "eval/report_files.h"
#include "eval/svg_header.h"

namespace dgmap::report {
namespace {

// A step of 1, 2 or 5 times a power of ten that cuts `range` into at most about `ticks` parts.
double TickStep(double range, int ticks) {
  if (!(range > 0.0)) return 1.0;
  const double raw = range / ticks;
  const double decade = std::pow(10.0, std::floor(std::log10(raw)));
  for (const double factor : {1.0, 2.0, 5.0}) {
    if (factor * decade >= raw) return factor * decade;
  }
  return 10.0 * decade;
}

// World (map frame) → picture pixels: the map image's pixel grid, y down.
geometry::Point2 ToPixel(const eval::MapImage& map, geometry::Point2 p) {
  const geometry::Pose2 in_map = geometry::Relative(map.origin, {p.x, p.y, 0.0});
  return {in_map.x / map.resolution, map.height - in_map.y / map.resolution};
}

std::vector<io::StampedPose> InStampOrder(std::span<const io::StampedPose> poses) {
  std::vector<io::StampedPose> ordered(poses.begin(), poses.end());
  std::stable_sort(ordered.begin(), ordered.end(),
                   [](const auto& a, const auto& b) { return a.stamp < b.stamp; });
  return ordered;
}

}  // namespace

std::string RunColor(std::size_t index) {
  // Orange is left out: it is the ground truth's.
  constexpr const char* kColors[] = {"#1f77b4", "#d62728", "#2ca02c",
                                     "#9467bd", "#8c564b", "#e377c2"};
  return kColors[index % std::size(kColors)];
}

std::optional<Alignment> AlignTrajectory(std::span<const io::StampedPose> from,
                                         std::span<const io::StampedPose> to,
                                         double stamp_tolerance) {
  const std::vector<io::StampedPose> targets = InStampOrder(to);
  std::vector<std::pair<geometry::Point2, geometry::Point2>> pairs;
  for (const io::StampedPose& pose : from) {
    const auto after = std::lower_bound(
        targets.begin(), targets.end(), pose.stamp,
        [](const io::StampedPose& target, double stamp) { return target.stamp < stamp; });
    auto nearest = targets.end();
    if (after != targets.end()) nearest = after;
    if (after != targets.begin()) {
      const auto before = std::prev(after);
      if (nearest == targets.end() || pose.stamp - before->stamp < nearest->stamp - pose.stamp) {
        nearest = before;
      }
    }
    if (nearest == targets.end() || std::abs(nearest->stamp - pose.stamp) > stamp_tolerance) {
      continue;
    }
    pairs.push_back({pose.pose.translation(), nearest->pose.translation()});
  }
  if (pairs.size() < 2) return std::nullopt;

  // Closed form in 2D: subtract the centroids; the rotation is the angle of the summed cross
  // covariance (Σ p·q, Σ p×q), the translation then maps one centroid onto the other.
  geometry::Point2 from_mean, to_mean;
  for (const auto& [p, q] : pairs) {
    from_mean = from_mean + p;
    to_mean = to_mean + q;
  }
  from_mean = (1.0 / double(pairs.size())) * from_mean;
  to_mean = (1.0 / double(pairs.size())) * to_mean;
  double dot = 0.0, cross = 0.0;
  for (const auto& [p, q] : pairs) {
    const geometry::Point2 a = p - from_mean, b = q - to_mean;
    dot += a.x * b.x + a.y * b.y;
    cross += a.x * b.y - a.y * b.x;
  }
  const double theta = std::atan2(cross, dot);
  const geometry::Point2 rotated = geometry::Transform({0.0, 0.0, theta}, from_mean);
  Alignment alignment;
  alignment.transform = {to_mean.x - rotated.x, to_mean.y - rotated.y, theta};
  alignment.pairs = pairs.size();
  double squared = 0.0;
  for (const auto& [p, q] : pairs) {
    squared += geometry::SquaredNorm(geometry::Transform(alignment.transform, p) - q);
  }
  alignment.rmse = std::sqrt(squared / double(pairs.size()));
  return alignment;
}

std::vector<io::StampedPose> Transformed(std::span<const io::StampedPose> trajectory,
                                         const geometry::Pose2& transform) {
  std::vector<io::StampedPose> moved;
  moved.reserve(trajectory.size());
  for (const io::StampedPose& pose : trajectory) {
    moved.push_back({pose.stamp, geometry::Compose(transform, pose.pose)});
  }
  return moved;
}

std::string TrajectoryOverlaySvg(const eval::MapImage& map,
                                 std::span<const TrajectorySeries> series) {
  // The visible area: the map, grown to every pose that lies outside it.
  double min_x = 0.0, min_y = 0.0, max_x = map.width, max_y = map.height;
  for (const TrajectorySeries& trajectory : series) {
    for (const io::StampedPose& pose : trajectory.poses) {
      const geometry::Point2 p = ToPixel(map, pose.pose.translation());
      min_x = std::min(min_x, p.x);
      max_x = std::max(max_x, p.x);
      min_y = std::min(min_y, p.y);
      max_y = std::max(max_y, p.y);
    }
  }
  const double margin = 0.02 * std::max(max_x - min_x, max_y - min_y);
  if (min_x < 0.0) min_x -= margin;
  if (min_y < 0.0) min_y -= margin;
  if (max_x > map.width) max_x += margin;
  if (max_y > map.height) max_y += margin;
  const double width = max_x - min_x, height = max_y - min_y;
  // Lines and text are sized for the report, which shows the picture about 575 pixels wide: so
  // that they look the same there whatever the map's size in pixels.
  const double display_scale = width / 575.0;
  const double line_width = 2.3 * display_scale;
  const double font_size = 13.0 * display_scale;

  fmt::memory_buffer svg;
  auto out = std::back_inserter(svg);
  eval::OpenPictureSvg(svg, width, height, min_x, min_y, font_size);
  // xlink:href rather than SVG 2's href: older viewers read only that. Smooth scaling: the report
  // shows the map smaller than its pixels, where nearest-neighbour sampling makes moiré.
  fmt::format_to(out,
                 "<image class=\"map\" x=\"0\" y=\"0\" width=\"{}\" height=\"{}\" "
                 "xlink:href=\"data:image/png;base64,{}\"/>\n",
                 map.width, map.height, eval::Base64(map.png));

  for (const TrajectorySeries& trajectory : series) {
    const std::vector<io::StampedPose> ordered = InStampOrder(trajectory.poses);
    if (ordered.empty()) continue;
    fmt::format_to(out,
                   "<polyline class=\"trajectory\" data-label=\"{}\" fill=\"none\" "
                   "stroke=\"{}\" stroke-width=\"{:.2f}\" stroke-linejoin=\"round\"{} points=\"",
                   eval::EscapeXml(trajectory.label), trajectory.color, line_width,
                   trajectory.dashed ? fmt::format(" stroke-dasharray=\"{:.1f} {:.1f}\"",
                                                   4.0 * line_width, 2.0 * line_width)
                                     : "");
    for (std::size_t i = 0; i < ordered.size(); ++i) {
      const geometry::Point2 p = ToPixel(map, ordered[i].pose.translation());
      fmt::format_to(out, "{}{:.2f},{:.2f}", i == 0 ? "" : " ", p.x, p.y);
    }
    fmt::format_to(out, "\"/>\n");
    const geometry::Point2 start = ToPixel(map, ordered.front().pose.translation());
    fmt::format_to(out,
                   "<circle class=\"start\" cx=\"{:.2f}\" cy=\"{:.2f}\" r=\"{:.2f}\" "
                   "fill=\"none\" stroke=\"{}\" stroke-width=\"{:.2f}\"/>\n",
                   start.x, start.y, 3.0 * line_width, trajectory.color, line_width);
  }

  // The legend, top left, on white so that it reads over walls.
  const double row = 1.4 * font_size;
  double legend_width = 0.0;
  for (const TrajectorySeries& trajectory : series) {
    legend_width = std::max(legend_width, 0.6 * font_size * double(trajectory.label.size()));
  }
  fmt::format_to(out,
                 "<g class=\"legend\"><rect x=\"{:.2f}\" y=\"{:.2f}\" width=\"{:.2f}\" "
                 "height=\"{:.2f}\" fill=\"white\" fill-opacity=\"0.85\" stroke=\"#999\"/>\n",
                 min_x + 0.5 * font_size, min_y + 0.5 * font_size, legend_width + 3.5 * font_size,
                 row * double(series.size()) + 0.6 * font_size);
  for (std::size_t i = 0; i < series.size(); ++i) {
    const double y = min_y + 0.5 * font_size + row * (double(i) + 1.0);
    fmt::format_to(out,
                   "<line x1=\"{:.2f}\" y1=\"{:.2f}\" x2=\"{:.2f}\" y2=\"{:.2f}\" stroke=\"{}\" "
                   "stroke-width=\"{:.2f}\"{}/><text x=\"{:.2f}\" y=\"{:.2f}\">{}</text>\n",
                   min_x + font_size, y - 0.35 * font_size, min_x + 2.6 * font_size,
                   y - 0.35 * font_size, series[i].color, line_width,
                   series[i].dashed ? fmt::format(" stroke-dasharray=\"{:.1f} {:.1f}\"",
                                                  4.0 * line_width, 2.0 * line_width)
                                    : "",
                   min_x + 3.0 * font_size, y, eval::EscapeXml(series[i].label));
  }
  fmt::format_to(out, "</g>\n</svg>\n");
  return fmt::to_string(svg);
}

std::string ScanTimeSvg(std::span<const ScanTimeSeries> series) {
  constexpr double kWidth = 900.0, kHeight = 340.0;
  constexpr double kLeft = 70.0, kRight = 20.0, kTop = 20.0, kBottom = 50.0;
  constexpr double kInnerWidth = kWidth - kLeft - kRight, kInnerHeight = kHeight - kTop - kBottom;

  std::size_t most_scans = 0;
  double slowest = 0.0;
  for (const ScanTimeSeries& curve : series) {
    most_scans = std::max(most_scans, curve.milliseconds.size());
    for (const double ms : curve.milliseconds) slowest = std::max(slowest, ms);
  }
  const double y_step = TickStep(slowest > 0.0 ? slowest : 1.0, 6);
  const double y_top = y_step * std::ceil((slowest > 0.0 ? slowest : 1.0) / y_step);
  const double x_last = most_scans > 1 ? double(most_scans - 1) : 1.0;
  const auto x_of = [&](double index) { return kLeft + kInnerWidth * index / x_last; };
  const auto y_of = [&](double ms) { return kTop + kInnerHeight * (1.0 - ms / y_top); };

  fmt::memory_buffer svg;
  auto out = std::back_inserter(svg);
  eval::OpenChartSvg(svg, kWidth, kHeight);
  fmt::format_to(out, "<g class=\"axes\" stroke=\"#bbb\" stroke-width=\"0.5\">\n");
  for (double ms = 0.0; ms <= y_top + 0.5 * y_step; ms += y_step) {
    fmt::format_to(out,
                   "<line x1=\"{}\" y1=\"{:.2f}\" x2=\"{}\" y2=\"{:.2f}\"/><text x=\"{}\" "
                   "y=\"{:.2f}\" text-anchor=\"end\" stroke=\"none\" fill=\"black\">{:g}</text>\n",
                   kLeft, y_of(ms), kLeft + kInnerWidth, y_of(ms), kLeft - 6.0, y_of(ms) + 4.0, ms);
  }
  const double x_step = TickStep(x_last, 8);
  for (double index = 0.0; index <= x_last + 0.5; index += std::max(1.0, x_step)) {
    fmt::format_to(out,
                   "<line x1=\"{:.2f}\" y1=\"{}\" x2=\"{:.2f}\" y2=\"{}\"/><text x=\"{:.2f}\" "
                   "y=\"{}\" text-anchor=\"middle\" stroke=\"none\" fill=\"black\">{:g}</text>\n",
                   x_of(index), kTop, x_of(index), kTop + kInnerHeight, x_of(index),
                   kTop + kInnerHeight + 16.0, index);
  }
  fmt::format_to(out,
                 "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" "
                 "stroke=\"black\"/>\n</g>\n"
                 "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">processed scan</text>\n"
                 "<text transform=\"translate(16 {}) rotate(-90)\" text-anchor=\"middle\">"
                 "time per processed scan [ms]</text>\n",
                 kLeft, kTop, kInnerWidth, kInnerHeight, kLeft + kInnerWidth / 2.0, kHeight - 10.0,
                 kTop + kInnerHeight / 2.0);
  if (most_scans == 0) {
    fmt::format_to(out, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">no scan processed</text>\n",
                   kLeft + kInnerWidth / 2.0, kTop + kInnerHeight / 2.0);
  }

  for (std::size_t s = 0; s < series.size(); ++s) {
    const ScanTimeSeries& curve = series[s];
    fmt::format_to(out,
                   "<polyline class=\"scan-time\" fill=\"none\" stroke=\"{}\" "
                   "stroke-width=\"0.8\" points=\"",
                   curve.color);
    for (std::size_t i = 0; i < curve.milliseconds.size(); ++i) {
      fmt::format_to(out, "{}{:.2f},{:.2f}", i == 0 ? "" : " ", x_of(double(i)),
                     y_of(curve.milliseconds[i]));
    }
    fmt::format_to(out, "\"/>\n");
    std::string legend = curve.label;
    if (!curve.milliseconds.empty()) {
      const double mean =
          std::accumulate(curve.milliseconds.begin(), curve.milliseconds.end(), 0.0) /
          double(curve.milliseconds.size());
      fmt::format_to(out,
                     "<line class=\"mean\" x1=\"{}\" y1=\"{:.2f}\" x2=\"{}\" y2=\"{:.2f}\" "
                     "stroke=\"{}\" stroke-width=\"1.2\" stroke-dasharray=\"6 3\"/>\n",
                     kLeft, y_of(mean), kLeft + kInnerWidth, y_of(mean), curve.color);
      legend += fmt::format(" (mean {:.1f} ms)", mean);
    }
    const double y = kTop + 16.0 + 16.0 * double(s);
    const double x = kLeft + kInnerWidth - 230.0;
    fmt::format_to(out,
                   "<g class=\"legend\"><rect x=\"{:.2f}\" y=\"{:.2f}\" width=\"12\" "
                   "height=\"4\" fill=\"{}\"/><text x=\"{:.2f}\" y=\"{:.2f}\">{}</text></g>\n",
                   x, y - 4.0, curve.color, x + 18.0, y + 1.0, eval::EscapeXml(legend));
  }
  fmt::format_to(out, "</svg>\n");
  return fmt::to_string(svg);
}

}  // namespace dgmap::report
