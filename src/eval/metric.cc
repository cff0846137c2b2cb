#include "eval/metric.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>

namespace dgmap::eval {
namespace {

constexpr double kDegreesPerRadian = 180.0 / std::numbers::pi;

// The odometry pose at `stamp`, interpolated between the neighbouring samples; empty when the stamp
// lies outside the stream by more than `slack` seconds.
std::optional<geometry::Pose2> OdometryAt(std::span<const io::OdometrySample> odometry,
                                          double stamp, double slack) {
  if (odometry.empty()) return std::nullopt;
  if (stamp < odometry.front().stamp - slack || stamp > odometry.back().stamp + slack) {
    return std::nullopt;
  }
  const auto after =
      std::lower_bound(odometry.begin(), odometry.end(), stamp,
                       [](const io::OdometrySample& sample, double t) { return sample.stamp < t; });
  if (after == odometry.begin()) return odometry.front().pose;
  if (after == odometry.end()) return odometry.back().pose;
  const io::OdometrySample& before = *(after - 1);
  const double interval = after->stamp - before.stamp;
  const double fraction = interval > 0.0 ? (stamp - before.stamp) / interval : 0.0;
  return geometry::Interpolate(before.pose, after->pose, fraction);
}

// Finds the trajectory's pose at a relation stamp by the rules of EvaluateOptions.
class PoseLookup {
 public:
  PoseLookup(std::span<const io::StampedPose> trajectory,
             std::span<const io::OdometrySample> odometry, const EvaluateOptions& options)
      : trajectory_(trajectory.begin(), trajectory.end()),
        odometry_(odometry.begin(), odometry.end()),
        options_(options) {
    // Callers may hand poses in any order (e.g. a tree walk); binary search needs them sorted.
    const auto by_stamp = [](const auto& a, const auto& b) { return a.stamp < b.stamp; };
    std::stable_sort(trajectory_.begin(), trajectory_.end(), by_stamp);
    std::stable_sort(odometry_.begin(), odometry_.end(), by_stamp);
  }

  PoseMatch Find(double stamp) const {
    if (trajectory_.empty()) return {};
    const io::StampedPose& nearest = Nearest(stamp);
    const double gap = std::abs(nearest.stamp - stamp);
    if (gap <= options_.stamp_tolerance) return {PoseSource::kTrajectory, gap, nearest.pose};
    const bool within_span = stamp >= trajectory_.front().stamp - options_.span_margin &&
                             stamp <= trajectory_.back().stamp + options_.span_margin;
    if (!within_span && !options_.odometry_beyond_span) return {PoseSource::kNone, gap, {}};
    const auto odometry_from = OdometryAt(odometry_, nearest.stamp, options_.stamp_tolerance);
    const auto odometry_to = OdometryAt(odometry_, stamp, options_.stamp_tolerance);
    if (odometry_from && odometry_to) {
      const geometry::Pose2 increment = geometry::Relative(*odometry_from, *odometry_to);
      return {PoseSource::kOdometry, gap, geometry::Compose(nearest.pose, increment)};
    }
    if (within_span) return {PoseSource::kNearestBeyondTolerance, gap, nearest.pose};
    return {PoseSource::kNone, gap, {}};
  }

 private:
  // The pose with the stamp closest to `stamp`; on a tie the earlier one.
  const io::StampedPose& Nearest(double stamp) const {
    const auto after =
        std::lower_bound(trajectory_.begin(), trajectory_.end(), stamp,
                         [](const io::StampedPose& pose, double t) { return pose.stamp < t; });
    if (after == trajectory_.begin()) return *after;
    if (after == trajectory_.end()) return trajectory_.back();
    const auto before = after - 1;
    return stamp - before->stamp <= after->stamp - stamp ? *before : *after;
  }

  std::vector<io::StampedPose> trajectory_;
  std::vector<io::OdometrySample> odometry_;
  EvaluateOptions options_;
};

void CountSource(const PoseMatch& match, Report& report) {
  if (match.source == PoseSource::kOdometry) ++report.endpoints_from_odometry;
  if (match.source == PoseSource::kNearestBeyondTolerance) {
    ++report.endpoints_beyond_tolerance;
    report.largest_gap_beyond_tolerance = std::max(report.largest_gap_beyond_tolerance, match.gap);
  }
}

nlohmann::json StatisticsToJson(const ErrorStatistics& statistics) {
  if (statistics.count == 0) {
    return {{"mean", nullptr}, {"std", nullptr}, {"min", nullptr}, {"max", nullptr}};
  }
  return {{"mean", statistics.mean},
          {"std", statistics.std},
          {"min", statistics.min},
          {"max", statistics.max}};
}

}  // namespace

ErrorStatistics ComputeStatistics(std::span<const double> values) {
  ErrorStatistics statistics;
  statistics.count = values.size();
  if (values.empty()) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    statistics.mean = statistics.std = statistics.min = statistics.max = nan;
    return statistics;
  }
  double sum = 0.0;
  for (const double value : values) sum += value;
  statistics.mean = sum / static_cast<double>(values.size());
  // Two passes: the squared errors span many decades, and E[x²] − E[x]² would cancel badly.
  double squared_deviations = 0.0;
  for (const double value : values) {
    squared_deviations += (value - statistics.mean) * (value - statistics.mean);
  }
  statistics.std = std::sqrt(squared_deviations / static_cast<double>(values.size()));
  const auto [min, max] = std::minmax_element(values.begin(), values.end());
  statistics.min = *min;
  statistics.max = *max;
  return statistics;
}

Report Evaluate(std::span<const io::StampedPose> trajectory, std::span<const Relation> relations,
                const EvaluateOptions& options, std::span<const io::OdometrySample> odometry) {
  const PoseLookup lookup(trajectory, odometry, options);
  Report report;
  report.relations = relations.size();
  report.per_relation.reserve(relations.size());
  std::vector<double> translational, translational_sq, rotational, rotational_sq;
  for (const Relation& relation : relations) {
    RelationResult& result = report.per_relation.emplace_back();
    result.relation = relation;
    result.match1 = lookup.Find(relation.stamp1);
    result.match2 = lookup.Find(relation.stamp2);
    if (result.match1.source == PoseSource::kNone || result.match2.source == PoseSource::kNone) {
      ++report.unmatched;
      continue;
    }
    result.used = true;
    ++report.used;
    CountSource(result.match1, report);
    CountSource(result.match2, report);

    // metricEvaluator's convention: the difference of the two relative poses, component by
    // component, not the pose δ*⁻¹·δ (see README-eval.md).
    result.estimated_motion = geometry::Relative(result.match1.pose, result.match2.pose);
    result.dx = result.estimated_motion.x - relation.motion.x;
    result.dy = result.estimated_motion.y - relation.motion.y;
    result.dtheta = geometry::NormalizeAngle(result.estimated_motion.theta - relation.motion.theta);
    result.translational_error = std::hypot(result.dx, result.dy);
    result.rotational_error_deg = std::abs(result.dtheta) * kDegreesPerRadian;

    translational.push_back(result.translational_error);
    translational_sq.push_back(result.translational_error * result.translational_error);
    rotational.push_back(result.rotational_error_deg);
    rotational_sq.push_back(result.rotational_error_deg * result.rotational_error_deg);
  }
  report.translational_abs = ComputeStatistics(translational);
  report.translational_sq = ComputeStatistics(translational_sq);
  report.rotational_abs_deg = ComputeStatistics(rotational);
  report.rotational_sq_deg2 = ComputeStatistics(rotational_sq);
  return report;
}

nlohmann::json ToJson(const Report& report) {
  return {{"relations", report.relations},
          {"used", report.used},
          {"unmatched", report.unmatched},
          {"trans_abs", StatisticsToJson(report.translational_abs)},
          {"trans_sq", StatisticsToJson(report.translational_sq)},
          {"rot_abs_deg", StatisticsToJson(report.rotational_abs_deg)},
          {"rot_sq_deg2", StatisticsToJson(report.rotational_sq_deg2)}};
}

}  // namespace dgmap::eval
