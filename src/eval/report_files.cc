#include "eval/report_files.h"

#include <fmt/format.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <vector>

#include "eval/svg_header.h"

namespace dgmap::eval {

std::string EscapeXml(std::string_view text) {
  std::string escaped;
  for (const char c : text) {
    switch (c) {
      case '&':
        escaped += "&amp;";
        break;
      case '<':
        escaped += "&lt;";
        break;
      case '>':
        escaped += "&gt;";
        break;
      case '"':
        escaped += "&quot;";
        break;
      default:
        escaped += c;
    }
  }
  return escaped;
}

namespace {

void WriteText(const std::filesystem::path& path, const std::string& text) {
  std::ofstream file(path, std::ios::binary);
  if (file) file << text;
  if (file) file.close();
  if (!file) {
    throw std::runtime_error(path.string() + ": cannot write: " + std::strerror(errno));
  }
}

constexpr const char* kSeriesColors[] = {"#1f77b4", "#d62728", "#2ca02c",
                                         "#ff7f0e", "#9467bd", "#8c564b"};

// A tick step of 1, 2 or 5 times a power of ten that gives at most about `ticks` ticks.
double NiceStep(double range, int ticks) {
  const double raw = std::max(range / ticks, 1.0);
  const double decade = std::pow(10.0, std::floor(std::log10(raw)));
  for (const double factor : {1.0, 2.0, 5.0}) {
    if (factor * decade >= raw) return factor * decade;
  }
  return 10.0 * decade;
}

// Maps world points into the overview picture's pixels (y down).
struct PictureFrame {
  // The visible area (SVG viewBox) in pixels; with a map it grows beyond the picture when the
  // trajectory leaves it, so that nothing is clipped.
  double view_x = 0.0;
  double view_y = 0.0;
  double width = 0.0;
  double height = 0.0;
  const MapImage* map = nullptr;
  // Without a map: a fitted bounding box.
  double scale = 1.0;  // pixels per metre
  double margin = 0.0;
  double min_x = 0.0;
  double max_y = 0.0;

  geometry::Point2 ToPixel(geometry::Point2 p) const {
    if (map != nullptr) {
      const geometry::Pose2 in_map = geometry::Relative(map->origin, {p.x, p.y, 0.0});
      return {in_map.x / map->resolution, map->height - in_map.y / map->resolution};
    }
    return {margin + (p.x - min_x) * scale, margin + (max_y - p.y) * scale};
  }
};

// The bounding box of everything the overview draws, in the coordinates `transform` gives.
template <typename Transform>
void BoundingBox(std::span<const io::StampedPose> trajectory, const Report& report,
                 Transform transform, double& min_x, double& min_y, double& max_x, double& max_y) {
  min_x = min_y = std::numeric_limits<double>::infinity();
  max_x = max_y = -std::numeric_limits<double>::infinity();
  const auto extend = [&](const geometry::Pose2& pose) {
    const geometry::Point2 p = transform(pose.translation());
    min_x = std::min(min_x, p.x);
    max_x = std::max(max_x, p.x);
    min_y = std::min(min_y, p.y);
    max_y = std::max(max_y, p.y);
  };
  for (const io::StampedPose& pose : trajectory) extend(pose.pose);
  for (const RelationResult& result : report.per_relation) {
    if (!result.used) continue;
    extend(result.match1.pose);
    extend(result.match2.pose);
  }
}

PictureFrame FitFrame(std::span<const io::StampedPose> trajectory, const Report& report,
                      const MapImage* map, const OverviewOptions& options) {
  PictureFrame frame;
  double min_x, min_y, max_x, max_y;
  if (map != nullptr) {
    frame.map = map;
    BoundingBox(
        trajectory, report, [&frame](geometry::Point2 p) { return frame.ToPixel(p); }, min_x, min_y,
        max_x, max_y);
    constexpr double kMargin = 10.0;  // pixels around a trajectory that leaves the map
    frame.view_x = min_x < 0.0 ? min_x - kMargin : 0.0;
    frame.view_y = min_y < 0.0 ? min_y - kMargin : 0.0;
    frame.width = (max_x > map->width ? max_x + kMargin : map->width) - frame.view_x;
    frame.height = (max_y > map->height ? max_y + kMargin : map->height) - frame.view_y;
    return frame;
  }
  BoundingBox(
      trajectory, report, [](geometry::Point2 p) { return p; }, min_x, min_y, max_x, max_y);
  if (min_x > max_x) min_x = max_x = min_y = max_y = 0.0;
  // At least a metre across, so that a robot standing still does not divide by zero.
  const double extent = std::max({max_x - min_x, max_y - min_y, 1.0});
  frame.margin = 20.0;
  frame.scale = (options.width - 2.0 * frame.margin) / extent;
  frame.width = options.width;
  frame.height = (max_y - min_y) * frame.scale + 2.0 * frame.margin;
  frame.min_x = min_x;
  frame.max_y = max_y;
  return frame;
}

// Where the error plot puts things: relation index → x, log10(error) → y, in a fixed frame.
struct ErrorPlotLayout {
  static constexpr double kWidth = 900.0, kHeight = 380.0;
  static constexpr double kLeft = 75.0, kRight = 20.0, kTop = 20.0, kBottom = 50.0;
  static constexpr double kInnerWidth = kWidth - kLeft - kRight;
  static constexpr double kInnerHeight = kHeight - kTop - kBottom;

  int lowest_decade = -3;
  int highest_decade = 0;
  double last_index = 1.0;
  bool empty = true;

  double X(std::size_t index) const { return kLeft + kInnerWidth * double(index) / last_index; }
  double Y(double error) const {
    const double exponent = std::clamp(error > 0.0 ? std::log10(error) : double(lowest_decade),
                                       double(lowest_decade), double(highest_decade));
    return kTop + kInnerHeight * (highest_decade - exponent) / (highest_decade - lowest_decade);
  }
};

std::vector<double> UsedErrors(const Report& report) {
  std::vector<double> errors;
  for (const RelationResult& result : report.per_relation) {
    if (result.used) errors.push_back(result.translational_error);
  }
  return errors;
}

ErrorPlotLayout FitErrorPlot(const std::vector<std::vector<double>>& errors) {
  std::size_t most_relations = 0;
  double smallest_positive = std::numeric_limits<double>::infinity();
  double largest = 0.0;
  for (const std::vector<double>& values : errors) {
    most_relations = std::max(most_relations, values.size());
    for (const double error : values) {
      if (error > 0.0) smallest_positive = std::min(smallest_positive, error);
      largest = std::max(largest, error);
    }
  }
  ErrorPlotLayout layout;
  layout.empty = most_relations == 0;
  layout.last_index = most_relations > 1 ? double(most_relations - 1) : 1.0;
  // Decades that hold every error, a millimetre to a metre when there is nothing to show. Errors
  // below 1 µm (rounding noise of a perfect trajectory) are drawn on the lowest decade.
  if (std::isfinite(smallest_positive)) {
    layout.lowest_decade = static_cast<int>(std::floor(std::log10(smallest_positive)));
  }
  layout.lowest_decade = std::max(layout.lowest_decade, -6);
  layout.highest_decade = largest > 0.0 ? static_cast<int>(std::ceil(std::log10(largest))) : 0;
  layout.highest_decade = std::max(layout.highest_decade, layout.lowest_decade + 1);
  return layout;
}

void DrawErrorPlotAxes(const ErrorPlotLayout& layout, fmt::memory_buffer& svg) {
  using L = ErrorPlotLayout;
  auto out = std::back_inserter(svg);
  fmt::format_to(out, "<g class=\"axes\" stroke=\"#bbb\" stroke-width=\"0.5\">\n");
  for (int decade = layout.lowest_decade; decade <= layout.highest_decade; ++decade) {
    const double y = layout.Y(std::pow(10.0, decade));
    fmt::format_to(out, "<line x1=\"{}\" y1=\"{:.2f}\" x2=\"{}\" y2=\"{:.2f}\"/>\n", L::kLeft, y,
                   L::kLeft + L::kInnerWidth, y);
    fmt::format_to(out,
                   "<text x=\"{}\" y=\"{:.2f}\" text-anchor=\"end\" stroke=\"none\" "
                   "fill=\"black\">{:g}</text>\n",
                   L::kLeft - 6.0, y + 4.0, std::pow(10.0, decade));
  }
  const double step = NiceStep(layout.last_index, 8);
  for (double index = 0.0; index <= layout.last_index + 0.5; index += step) {
    const double x = layout.X(static_cast<std::size_t>(index));
    fmt::format_to(out, "<line x1=\"{:.2f}\" y1=\"{}\" x2=\"{:.2f}\" y2=\"{}\"/>\n", x, L::kTop, x,
                   L::kTop + L::kInnerHeight);
    fmt::format_to(out,
                   "<text x=\"{:.2f}\" y=\"{}\" text-anchor=\"middle\" stroke=\"none\" "
                   "fill=\"black\">{}</text>\n",
                   x, L::kTop + L::kInnerHeight + 16.0, static_cast<std::size_t>(index));
  }
  fmt::format_to(out,
                 "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" "
                 "stroke=\"black\"/>\n</g>\n",
                 L::kLeft, L::kTop, L::kInnerWidth, L::kInnerHeight);
  fmt::format_to(out, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">relation</text>\n",
                 L::kLeft + L::kInnerWidth / 2.0, L::kHeight - 10.0);
  fmt::format_to(out,
                 "<text transform=\"translate(16 {}) rotate(-90)\" text-anchor=\"middle\">"
                 "translational error [m]</text>\n",
                 L::kTop + L::kInnerHeight / 2.0);
  if (layout.empty) {
    fmt::format_to(out, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">no relation used</text>\n",
                   L::kLeft + L::kInnerWidth / 2.0, L::kTop + L::kInnerHeight / 2.0);
  }
}

// One curve: a thin line through the relations and one circle per relation.
void DrawErrorPlotSeries(const ErrorPlotLayout& layout, const std::vector<double>& errors,
                         std::size_t number, const std::string& label, fmt::memory_buffer& svg) {
  using L = ErrorPlotLayout;
  auto out = std::back_inserter(svg);
  const char* color = kSeriesColors[number % std::size(kSeriesColors)];
  fmt::format_to(out,
                 "<g class=\"series\" fill=\"{0}\">\n<polyline fill=\"none\" stroke=\"{0}\" "
                 "stroke-width=\"0.6\" points=\"",
                 color);
  for (std::size_t i = 0; i < errors.size(); ++i) {
    fmt::format_to(out, "{}{:.2f},{:.2f}", i == 0 ? "" : " ", layout.X(i), layout.Y(errors[i]));
  }
  fmt::format_to(out, "\"/>\n");
  for (std::size_t i = 0; i < errors.size(); ++i) {
    fmt::format_to(out, "<circle class=\"relation\" cx=\"{:.2f}\" cy=\"{:.2f}\" r=\"1.6\"/>\n",
                   layout.X(i), layout.Y(errors[i]));
  }
  fmt::format_to(out, "</g>\n");
  if (label.empty()) return;
  const double y = L::kTop + 14.0 + 16.0 * number;
  const double x = L::kLeft + L::kInnerWidth - 150.0;
  fmt::format_to(out,
                 "<g class=\"legend\"><rect x=\"{:.2f}\" y=\"{:.2f}\" width=\"12\" height=\"4\" "
                 "fill=\"{}\"/><text x=\"{:.2f}\" y=\"{:.2f}\">{}</text></g>\n",
                 x, y - 4.0, color, x + 18.0, y + 1.0, EscapeXml(label));
}

}  // namespace

void WritePerRelation(const std::filesystem::path& path, const Report& report) {
  fmt::memory_buffer text;
  fmt::format_to(std::back_inserter(text), "# t1 t2 dx dy dtheta trans_err rot_err_deg\n");
  for (const RelationResult& result : report.per_relation) {
    fmt::format_to(std::back_inserter(text), "{:.6f} {:.6f}", result.relation.stamp1,
                   result.relation.stamp2);
    if (result.used) {
      fmt::format_to(std::back_inserter(text), " {:.9g} {:.9g} {:.9g} {:.9g} {:.9g}\n", result.dx,
                     result.dy, result.dtheta, result.translational_error,
                     result.rotational_error_deg);
    } else {
      fmt::format_to(std::back_inserter(text), " nan nan nan nan nan\n");
    }
  }
  WriteText(path, fmt::to_string(text));
}

std::string ErrorPlotSvg(std::span<const ErrorPlotSeries> series) {
  std::vector<std::vector<double>> errors;
  for (const ErrorPlotSeries& curve : series) errors.push_back(UsedErrors(*curve.report));
  const ErrorPlotLayout layout = FitErrorPlot(errors);

  fmt::memory_buffer svg;
  OpenChartSvg(svg, ErrorPlotLayout::kWidth, ErrorPlotLayout::kHeight);
  DrawErrorPlotAxes(layout, svg);
  for (std::size_t s = 0; s < series.size(); ++s) {
    DrawErrorPlotSeries(layout, errors[s], s, series[s].label, svg);
  }
  fmt::format_to(std::back_inserter(svg), "</svg>\n");
  return fmt::to_string(svg);
}

void WriteErrorPlotSvg(const std::filesystem::path& path, std::span<const ErrorPlotSeries> series) {
  WriteText(path, ErrorPlotSvg(series));
}

std::string OverviewSvg(std::span<const io::StampedPose> trajectory, const Report& report,
                        const MapImage* map, const OverviewOptions& options) {
  const PictureFrame frame = FitFrame(trajectory, report, map, options);
  const double line_width = std::max(1.0, std::max(frame.width, frame.height) / 600.0);

  fmt::memory_buffer svg;
  auto out = std::back_inserter(svg);
  OpenPictureSvg(svg, frame.width, frame.height, frame.view_x, frame.view_y, 10.0 * line_width);
  if (map != nullptr) {
    // xlink:href rather than SVG 2's href: every viewer still reads it, older ones only it.
    fmt::format_to(out,
                   "<image class=\"map\" x=\"0\" y=\"0\" width=\"{}\" height=\"{}\" "
                   "style=\"image-rendering:pixelated\" "
                   "xlink:href=\"data:image/png;base64,{}\"/>\n",
                   map->width, map->height, Base64(map->png));
  }

  std::vector<io::StampedPose> ordered(trajectory.begin(), trajectory.end());
  std::stable_sort(ordered.begin(), ordered.end(),
                   [](const auto& a, const auto& b) { return a.stamp < b.stamp; });
  fmt::format_to(out,
                 "<polyline class=\"trajectory\" fill=\"none\" stroke=\"#1f77b4\" "
                 "stroke-width=\"{:.2f}\" stroke-linejoin=\"round\" points=\"",
                 line_width);
  for (std::size_t i = 0; i < ordered.size(); ++i) {
    const geometry::Point2 p = frame.ToPixel(ordered[i].pose.translation());
    fmt::format_to(out, "{}{:.2f},{:.2f}", i == 0 ? "" : " ", p.x, p.y);
  }
  fmt::format_to(out, "\"/>\n");

  std::vector<std::size_t> worst;
  for (std::size_t i = 0; i < report.per_relation.size(); ++i) {
    if (report.per_relation[i].used) worst.push_back(i);
  }
  const std::size_t marked = std::min(options.marked_relations, worst.size());
  std::partial_sort(worst.begin(), worst.begin() + marked, worst.end(),
                    [&](std::size_t a, std::size_t b) {
                      return report.per_relation[a].translational_error >
                             report.per_relation[b].translational_error;
                    });
  for (std::size_t rank = 0; rank < marked; ++rank) {
    const RelationResult& result = report.per_relation[worst[rank]];
    const geometry::Point2 from = frame.ToPixel(result.match1.pose.translation());
    const geometry::Point2 to = frame.ToPixel(result.match2.pose.translation());
    fmt::format_to(out,
                   "<g class=\"worst-relation\" stroke=\"#d62728\" fill=\"#d62728\">"
                   "<title>#{} relation {}: {:.6f} to {:.6f}, {:.3f} m, {:.2f} deg</title>"
                   "<line x1=\"{:.2f}\" y1=\"{:.2f}\" x2=\"{:.2f}\" y2=\"{:.2f}\" "
                   "stroke-width=\"{:.2f}\"/>"
                   "<circle cx=\"{:.2f}\" cy=\"{:.2f}\" r=\"{:.2f}\"/>"
                   "<circle cx=\"{:.2f}\" cy=\"{:.2f}\" r=\"{:.2f}\"/>"
                   "<text x=\"{:.2f}\" y=\"{:.2f}\" stroke=\"none\">{}</text></g>\n",
                   rank + 1, worst[rank], result.relation.stamp1, result.relation.stamp2,
                   result.translational_error, result.rotational_error_deg, from.x, from.y, to.x,
                   to.y, 1.5 * line_width, from.x, from.y, 2.5 * line_width, to.x, to.y,
                   2.5 * line_width, from.x + 4.0 * line_width, from.y - 4.0 * line_width,
                   rank + 1);
  }
  fmt::format_to(out,
                 "<g class=\"legend\"><text x=\"{0:.2f}\" y=\"{1:.2f}\" fill=\"#1f77b4\">"
                 "trajectory</text><text x=\"{0:.2f}\" y=\"{2:.2f}\" fill=\"#d62728\">"
                 "{3} largest translational errors (1 = largest)</text></g>\n",
                 frame.view_x + 12.0 * line_width, frame.view_y + 14.0 * line_width,
                 frame.view_y + 28.0 * line_width, marked);
  fmt::format_to(out, "</svg>\n");
  return fmt::to_string(svg);
}

void WriteOverviewSvg(const std::filesystem::path& path,
                      std::span<const io::StampedPose> trajectory, const Report& report,
                      const MapImage* map, const OverviewOptions& options) {
  WriteText(path, OverviewSvg(trajectory, report, map, options));
}

}  // namespace dgmap::eval
