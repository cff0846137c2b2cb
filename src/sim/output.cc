#include "sim/output.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "eval/trajectory_io.h"
#include "io/atomic_file.h"
#include "io/carmen_writer.h"
#include "sim/bag_writer.h"

namespace dgmap::sim {
namespace {

void WriteText(const std::filesystem::path& path, std::string_view text) {
  io::AtomicFile file(path);
  file.Write(text);
  file.Commit();
}

}  // namespace

void WriteRelations(const std::filesystem::path& path, std::span<const eval::Relation> relations) {
  std::string text;
  text.reserve(relations.size() * 96);
  for (const eval::Relation& r : relations) {
    fmt::format_to(std::back_inserter(text),
                   "{:.6f} {:.6f} {:.6f} {:.6f} 0.000000 0.000000 0.000000 {:.6f}\n", r.stamp1,
                   r.stamp2, r.motion.x, r.motion.y, r.motion.theta);
  }
  WriteText(path, text);
}

std::string WorldSvg(const World& world, std::span<const io::StampedPose> path,
                     std::string_view title) {
  constexpr double kPixelsPerMetre = 20.0;
  constexpr double kMargin = 1.0;  // m around the world
  Bounds box = world.bounds();
  for (const io::StampedPose& p : path) {
    box.min = {std::min(box.min.x, p.pose.x), std::min(box.min.y, p.pose.y)};
    box.max = {std::max(box.max.x, p.pose.x), std::max(box.max.y, p.pose.y)};
  }
  const double width = (box.max.x - box.min.x + 2.0 * kMargin) * kPixelsPerMetre;
  const double height = (box.max.y - box.min.y + 2.0 * kMargin) * kPixelsPerMetre;
  // Picture coordinates: x to the right, y down, so world y is flipped.
  const auto px = [&](double x) { return (x - box.min.x + kMargin) * kPixelsPerMetre; };
  const auto py = [&](double y) { return (box.max.y - y + kMargin) * kPixelsPerMetre; };

  std::string svg;
  auto out = std::back_inserter(svg);
  fmt::format_to(out,
                 "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{:.0f}\" height=\"{:.0f}\" "
                 "viewBox=\"0 0 {:.1f} {:.1f}\">\n<title>{}</title>\n"
                 "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n",
                 std::ceil(width), std::ceil(height), width, height, title);
  svg +=
      "<path class=\"walls\" fill=\"none\" stroke=\"black\" stroke-width=\"2\" "
      "stroke-linecap=\"square\" d=\"";
  for (const Segment& s : world.outline()) {
    fmt::format_to(out, "M{:.1f} {:.1f}L{:.1f} {:.1f}", px(s.a.x), py(s.a.y), px(s.b.x), py(s.b.y));
  }
  svg += "\"/>\n";
  if (!path.empty()) {
    svg +=
        "<polyline class=\"ground-truth\" fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"1.5\" "
        "stroke-linejoin=\"round\" points=\"";
    // One vertex per 5 cm of travel is plenty for a picture and keeps long runs small.
    geometry::Point2 last{1e300, 1e300};
    for (const io::StampedPose& p : path) {
      if (geometry::SquaredNorm(p.pose.translation() - last) < 0.05 * 0.05) continue;
      last = p.pose.translation();
      fmt::format_to(out, "{:.1f},{:.1f} ", px(p.pose.x), py(p.pose.y));
    }
    fmt::format_to(out, "{:.1f},{:.1f}\"/>\n", px(path.back().pose.x), py(path.back().pose.y));
    const geometry::Pose2& start = path.front().pose;
    fmt::format_to(
        out,
        "<circle class=\"start\" cx=\"{:.1f}\" cy=\"{:.1f}\" r=\"6\" fill=\"#2ca02c\"/>\n"
        "<line class=\"start-heading\" x1=\"{:.1f}\" y1=\"{:.1f}\" x2=\"{:.1f}\" "
        "y2=\"{:.1f}\" stroke=\"#2ca02c\" stroke-width=\"3\"/>\n",
        px(start.x), py(start.y), px(start.x), py(start.y),
        px(start.x + 0.8 * std::cos(start.theta)), py(start.y + 0.8 * std::sin(start.theta)));
  }
  fmt::format_to(out,
                 "<text x=\"8\" y=\"{:.1f}\" font-family=\"sans-serif\" font-size=\"14\">{} "
                 "(1 m = {:.0f} px; blue: ground truth, green: start)</text>\n</svg>\n",
                 height - 6.0, title, kPixelsPerMetre);
  return svg;
}

void WriteBag(const std::filesystem::path& path, const io::Log& log) {
  bag::Contents contents;
  for (std::size_t i = 0; i < log.frames.size(); ++i) {
    const geometry::LaserScan& scan = log.frames[i].scan;
    const double period = i + 1 < log.frames.size() ? log.frames[i + 1].scan.stamp - scan.stamp
                          : i > 0                   ? scan.stamp - log.frames[i - 1].scan.stamp
                                                    : 0.0;
    contents.scans.push_back(
        {scan.stamp, static_cast<float>(scan.angle_min), static_cast<float>(scan.angle_increment),
         static_cast<float>(scan.range_min), static_cast<float>(scan.range_max),
         static_cast<float>(period), scan.ranges});
  }
  for (std::size_t i = 0; i < log.odometry.size(); ++i) {
    const io::OdometrySample& sample = log.odometry[i];
    bag::Odometry odometry{sample.stamp, sample.pose.x, sample.pose.y, sample.pose.theta, 0.0, 0.0};
    // The encoders' velocity: the last increment over its duration.
    if (i > 0 && sample.stamp > log.odometry[i - 1].stamp) {
      const double dt = sample.stamp - log.odometry[i - 1].stamp;
      const geometry::Pose2 step = geometry::Relative(log.odometry[i - 1].pose, sample.pose);
      odometry.linear_velocity = step.x / dt;
      odometry.angular_velocity = step.theta / dt;
    }
    contents.odometry.push_back(odometry);
  }
  if (!log.frames.empty()) {
    const geometry::Pose2& mount = log.frames.front().scan.mount;
    contents.laser_mount = {mount.x, mount.y, mount.theta};
  }
  bag::WriteBagFile(path.string(), contents);
}

void WriteSimulation(const std::filesystem::path& directory, const SimulationResult& result,
                     const World& world, nlohmann::json record, bool with_bag) {
  std::filesystem::create_directories(directory);
  io::WriteCarmenLog(directory / kLogFile, result.log);
  eval::WriteTum(directory / kGroundTruthFile, result.ground_truth);
  WriteRelations(directory / kRelationsFile, result.relations);
  const std::string title = record.value("world", std::string("world"));
  WriteText(directory / kPictureFile, WorldSvg(world, result.ground_truth, title));

  nlohmann::json files = {{"log", kLogFile},
                          {"ground_truth", kGroundTruthFile},
                          {"relations", kRelationsFile},
                          {"picture", kPictureFile}};
  if (with_bag) files["bag"] = kBagFile;
  record["files"] = files;
  record["summary"] = {
      {"scans", result.log.frames.size()},    {"odometry_messages", result.log.odometry.size()},
      {"duration", result.duration},          {"travelled", result.travelled},
      {"relations", result.relations.size()}, {"revisit_relations", result.revisit_relations}};
  WriteText(directory / kRecordFile, record.dump(2) + "\n");
  if (with_bag) WriteBag(directory / kBagFile, result.log);
}

}  // namespace dgmap::sim
