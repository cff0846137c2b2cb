#include "filter/laser_odometry.h"

#include <algorithm>
#include <cmath>

namespace dgmap::filter {

using geometry::Pose2;
using matching::Matrix3;

namespace {

// χ² with 3 degrees of freedom at 0.999.
constexpr double kGate = 16.27;

// The innovation's squared Mahalanobis distance, νᵀ (Σ_prior + Λ_match⁻¹)⁻¹ ν, in the information
// form (Woodbury), so that a direction the match does not pin counts for nothing.
double MahalanobisSquared(const matching::PoseGaussian& prior, const matching::PriorMatch& match) {
  const Matrix3 prior_information = matching::InverseSymmetric(prior.covariance, 1e-18);
  const Matrix3 posterior = matching::InverseSymmetric(matching::Add(prior_information, match.information));
  Matrix3 inner{}, weight{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) inner[i][j] += prior_information[i][k] * posterior[k][j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double value = prior_information[i][j];
      for (int k = 0; k < 3; ++k) value -= inner[i][k] * prior_information[k][j];
      weight[i][j] = value;
    }
  const double nu[3] = {match.match.pose.x - prior.mean.x, match.match.pose.y - prior.mean.y,
                        geometry::NormalizeAngle(match.match.pose.theta - prior.mean.theta)};
  double d2 = 0.0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) d2 += nu[i] * weight[i][j] * nu[j];
  return d2;
}

}  // namespace

LaserOdometry::LaserOdometry(const LaserOdometryOptions& options, const MotionModelOptions& motion,
                             const matching::MatcherOptions& matcher, const grid::GridOptions& grid)
    : options_(options), motion_(motion), matcher_(matcher), grid_(grid) {
  // The odometry's increment over one scan is close to the truth: the hill climbing starts at a
  // quarter of the filter's steps with two halvings fewer, and ends at the same resolution.
  matcher_.lstep = matcher.lstep / 4.0;
  matcher_.astep = matcher.astep / 4.0;
  matcher_.iterations = std::max(1, matcher.iterations - 2);
}

LaserOdometryStep LaserOdometry::Add(const geometry::SensorFrame& frame) {
  if (last_odometry_ && !options_.enabled && !engaged_) {
    // Only checking: a scan is matched once the wheels have moved check_step_distance or
    // check_step_angle since the last matched one (on Intel a quarter of its scans); the frames in
    // between move the front end by the wheels, as a dropped scan does.
    const Pose2 since = geometry::Relative(last_matched_odometry_, frame.odometry);
    if (std::hypot(since.x, since.y) < options_.check_step_distance &&
        std::abs(since.theta) < options_.check_step_angle)
      return *AddOdometry(frame.odometry);
  }
  last_matched_odometry_ = frame.odometry;
  const matching::PreparedScan prepared = matching::PrepareScan(frame.scan, matcher_);
  LaserOdometryStep step;
  if (!last_odometry_) {
    // The first scan starts the local map where the wheel odometry starts.
    last_odometry_ = frame.odometry;
    pose_ = {frame.odometry, {}};
    Insert(pose_.mean, prepared);
    step.pose = pose_.mean;
    step.filter_odometry = options_.enabled ? pose_.mean : frame.odometry;
    step.engaged = options_.enabled;
    last_filter_odometry_ = step.filter_odometry;
    return step;
  }
  const Pose2 increment = geometry::Relative(*last_odometry_, frame.odometry);
  last_odometry_ = frame.odometry;
  const std::array<double, 3> sigma = MotionSigmas(increment, motion_);
  const Matrix3 motion = matching::Diagonal(sigma[0] * sigma[0], sigma[1] * sigma[1], sigma[2] * sigma[2]);

  // 1. Predict with the wheels: the previous pose's uncertainty plus the increment's.
  const Pose2 previous = pose_.mean;
  matching::PoseGaussian prior;
  prior.mean = geometry::Compose(previous, increment);
  prior.covariance = matching::Add(pose_.covariance, matching::RotateCovariance(motion, previous.theta));

  // 2. Match against the local map and fuse, direction by direction, unless the match lies
  // farther from the prediction than both their uncertainties allow (a wrong local optimum, a
  // map spoilt by people walking by): then the wheels alone.
  const matching::PriorMatch match = matching::MatchWithPrior(*older_, prior, prepared, matcher_, matching::BeamInformation::kResiduals);
  step.evaluations = match.match.evaluations;
  step.matched = match.matched && MahalanobisSquared(prior, match) <= kGate;
  pose_ = step.matched ? match.posterior : prior;
  step.pose = pose_.mean;
  Check(increment, geometry::NormalizeAngle(pose_.mean.theta - previous.theta), previous, frame.odometry,
        step);

  // 3. What is left of the increment's uncertainty: the motion model's, shrunk in every direction
  // by the share of the prior's uncertainty the match removed (Σ_post Σ_prior⁻¹), in the previous
  // pose's frame.
  const Matrix3 remaining = matching::RotateCovariance(
      [&] {
        const Matrix3 ratio_world = [&] {
          const Matrix3 inverse_prior = matching::InverseSymmetric(prior.covariance, 1e-18);
          Matrix3 product{};
          for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j)
              for (int k = 0; k < 3; ++k) product[i][j] += pose_.covariance[i][k] * inverse_prior[k][j];
          return product;
        }();
        const Matrix3 motion_world = matching::RotateCovariance(motion, previous.theta);
        Matrix3 shrunk{};
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k) shrunk[i][j] += ratio_world[i][k] * motion_world[k][j];
        Matrix3 symmetric{};
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) symmetric[i][j] = 0.5 * (shrunk[i][j] + shrunk[j][i]);
        return matching::PositivePart(symmetric);
      }(),
      -previous.theta);
  step.increment_covariance = remaining;

  // 4. A scan that has moved on far enough joins the local map.
  const Pose2 since = geometry::Relative(*last_keyframe_, pose_.mean);
  if (std::hypot(since.x, since.y) >= options_.keyframe_distance ||
      std::abs(since.theta) >= options_.keyframe_angle) {
    Insert(pose_.mean, prepared);
  }
  return step;
}

std::optional<LaserOdometryStep> LaserOdometry::AddOdometry(const Pose2& odometry) {
  if (!last_odometry_) return std::nullopt;
  const Pose2 increment = geometry::Relative(*last_odometry_, odometry);
  last_odometry_ = odometry;
  const std::array<double, 3> sigma = MotionSigmas(increment, motion_);
  const Matrix3 motion = matching::Diagonal(sigma[0] * sigma[0], sigma[1] * sigma[1], sigma[2] * sigma[2]);
  const Pose2 previous = pose_.mean;
  pose_.mean = geometry::Compose(previous, increment);
  pose_.covariance = matching::Add(pose_.covariance, matching::RotateCovariance(motion, previous.theta));
  LaserOdometryStep step;
  step.pose = pose_.mean;
  step.increment_covariance = motion;  // nothing matched: all of the wheels' uncertainty is left
  Check(increment, increment.theta, previous, odometry, step);
  return step;
}

void LaserOdometry::Check(const Pose2& increment, double front_end_turn, const Pose2& previous_pose,
                          const Pose2& odometry, LaserOdometryStep& step) {
  if (!options_.enabled && options_.check && !engaged_) {
    const double sigma = MotionSigmas(increment, motion_)[2];
    window_.push_back({std::hypot(increment.x, increment.y),
                       geometry::NormalizeAngle(front_end_turn - increment.theta), sigma * sigma});
    // Summed afresh on every frame (the window holds a few metres of frames): no drift of running
    // sums over a long log.
    const auto sum = [&] {
      window_distance_ = window_disagreement_ = window_variance_ = 0.0;
      for (const CheckFrame& f : window_) {
        window_distance_ += f.distance;
        window_disagreement_ += f.disagreement;
        window_variance_ += f.variance;
      }
    };
    sum();
    while (window_.size() > 1 && window_distance_ - window_.front().distance >= options_.check_distance) {
      window_.pop_front();
      sum();
    }
    if (window_distance_ >= options_.check_distance && window_variance_ > 0.0 &&
        std::abs(window_disagreement_) > options_.check_sigmas * std::sqrt(window_variance_)) {
      // From here on the filter takes the front end's increments, continued from the pose it took
      // on the previous frame.
      engaged_ = true;
      step.engaged_now = true;
      offset_ = geometry::Compose(last_filter_odometry_, geometry::Inverse(previous_pose));
      window_.clear();
    }
  }
  step.engaged = options_.enabled || engaged_;
  step.filter_odometry =
      options_.enabled ? pose_.mean : engaged_ ? geometry::Compose(offset_, pose_.mean) : odometry;
  last_filter_odometry_ = step.filter_odometry;
}

void LaserOdometry::Insert(const Pose2& pose, const matching::PreparedScan& scan) {
  last_keyframe_ = pose;
  const int half = std::max(1, options_.keyframes_per_map / 2);
  if (!older_) older_.emplace(grid_);
  matching::IntegrateScan(*older_, pose, scan);
  ++older_count_;
  if (older_count_ > half) {
    if (!newer_) newer_.emplace(grid_);
    matching::IntegrateScan(*newer_, pose, scan);
    ++newer_count_;
  }
  if (newer_count_ >= half && older_count_ >= options_.keyframes_per_map) {
    older_ = std::move(newer_);
    older_count_ = newer_count_;
    newer_.reset();
    newer_count_ = 0;
  }
}

}  // namespace dgmap::filter
