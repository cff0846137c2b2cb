#include "filter/between_updates.h"

#include <algorithm>
#include <cassert>
#include <cmath>

namespace dgmap::filter {
namespace {

using geometry::Pose2;
using matching::Matrix3;

// How much the robot's position can have drifted on one odometry step, in the motion model's
// terms: its translational noise grows by srr per metre and str per radian.
double DriftWeight(const Pose2& step, const MotionModelOptions& motion) {
  return motion.srr * std::hypot(step.x, step.y) + motion.str * std::abs(step.theta);
}

Matrix3 Multiply(const Matrix3& a, const Matrix3& b) {
  Matrix3 m{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) m[i][j] += a[i][k] * b[k][j];
  return m;
}

}  // namespace

std::vector<matching::PoseGaussian> SpreadInterval(std::span<const Pose2> odometry,
                                                   const Pose2& from, const Pose2* to,
                                                   const MotionModelOptions& motion) {
  const std::size_t count = odometry.size();
  assert(count > 0);
  // Accumulated drift weight and motion noise (world frame) up to each frame.
  std::vector<double> drift(count, 0.0);
  std::vector<Matrix3> noise(count);
  for (std::size_t i = 1; i < count; ++i) {
    const Pose2 step = geometry::Relative(odometry[i - 1], odometry[i]);
    drift[i] = drift[i - 1] + DriftWeight(step, motion);
    const std::array<double, 3> sigma = MotionSigmas(step, motion);
    const double heading = from.theta + geometry::Relative(odometry[0], odometry[i - 1]).theta;
    noise[i] = matching::Add(
        noise[i - 1],
        matching::RotateCovariance(
            matching::Diagonal(sigma[0] * sigma[0], sigma[1] * sigma[1], sigma[2] * sigma[2]),
            heading));
  }
  std::vector<matching::PoseGaussian> poses(count);
  const Matrix3 total_inverse = to ? matching::InverseSymmetric(noise.back(), 1e-18) : Matrix3{};
  for (std::size_t i = 0; i < count; ++i) {
    const Pose2 from_previous =
        geometry::Compose(from, geometry::Relative(odometry[0], odometry[i]));
    if (to == nullptr) {
      poses[i] = {from_previous, noise[i]};
      continue;
    }
    // Without motion there is no drift to share: then by the frame count.
    const double share = drift.back() > 0.0
                             ? drift[i] / drift.back()
                             : static_cast<double>(i) / static_cast<double>(count - 1);
    const Pose2 from_next =
        geometry::Compose(*to, geometry::Relative(odometry.back(), odometry[i]));
    // The bridge: F − F T⁻¹ F, F the noise up to the frame and T over the whole interval.
    const Matrix3 tied = Multiply(Multiply(noise[i], total_inverse), noise[i]);
    poses[i] = {geometry::Interpolate(from_previous, from_next, share),
                matching::PositivePart(matching::Add(noise[i], matching::Scale(tied, -1.0)))};
  }
  return poses;
}

grid::OccupancyGrid LocalMap(std::span<const Pose2> poses,
                             std::span<const geometry::LaserScan* const> scans,
                             const matching::MatcherOptions& matcher,
                             const grid::GridOptions& grid) {
  assert(poses.size() == scans.size());
  grid::OccupancyGrid map(grid);
  for (std::size_t i = 0; i < poses.size(); ++i)
    matching::IntegrateScan(map, poses[i], matching::PrepareScan(*scans[i], matcher));
  return map;
}

FrameMatch MatchBetweenUpdates(const grid::OccupancyGrid& local, const Pose2& spread,
                               const geometry::LaserScan& scan,
                               const matching::MatcherOptions& matcher) {
  const matching::PreparedScan prepared = matching::PrepareScan(scan, matcher);
  // The prior only decides where to start: the smoothing weighs the match against the odometry.
  const matching::PriorMatch match = matching::MatchWithPrior(
      local, {spread, {}}, prepared, matcher, matching::BeamInformation::kLikelihood);
  return {match.match.pose, match.information};
}

namespace {

using Vector3 = std::array<double, 3>;

Vector3 Apply(const Matrix3& a, const Vector3& v) {
  Vector3 r{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      r[static_cast<std::size_t>(i)] += a[i][j] * v[static_cast<std::size_t>(j)];
  return r;
}

Matrix3 Transpose(const Matrix3& a) {
  Matrix3 t{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) t[i][j] = a[j][i];
  return t;
}

// The inverse of a general 3 × 3 matrix (the blocks of a positive definite system), by cofactors.
Matrix3 Inverse(const Matrix3& m) {
  const double c00 = m[1][1] * m[2][2] - m[1][2] * m[2][1];
  const double c01 = m[1][2] * m[2][0] - m[1][0] * m[2][2];
  const double c02 = m[1][0] * m[2][1] - m[1][1] * m[2][0];
  const double determinant = m[0][0] * c00 + m[0][1] * c01 + m[0][2] * c02;
  const double f = 1.0 / determinant;
  return {{{c00 * f, (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * f,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * f},
           {c01 * f, (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * f,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * f},
           {c02 * f, (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * f,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * f}}};
}

}  // namespace

std::vector<Pose2> SmoothInterval(std::span<const Pose2> odometry,
                                  std::span<const matching::PoseGaussian> spread,
                                  std::span<const FrameMatch> matches, bool open,
                                  const MotionModelOptions& motion, const OdometryTiming& timing) {
  const std::size_t count = spread.size();
  assert(odometry.size() == count && matches.size() == count);
  std::vector<Pose2> poses(count);
  for (std::size_t i = 0; i < count; ++i) poses[i] = spread[i].mean;
  if (count < 3 && !(open && count == 2)) return poses;
  // Unknowns: corrections δ (x, y, θ, world frame) of frames 1 … last, last = count − 2, or
  // count − 1 when open. Normal equations H δ = g, H block-tridiagonal.
  const std::size_t last = open ? count - 1 : count - 2;
  const std::size_t unknowns = last;  // frames 1 … last
  std::vector<Matrix3> diagonal(unknowns + 1), upper(unknowns + 1);
  std::vector<Vector3> rhs(unknowns + 1);
  // Match terms: (δ_i − (z_i − s_i))ᵀ Λ_i (δ_i − (z_i − s_i)).
  for (std::size_t i = 1; i <= last; ++i) {
    const Matrix3& information = matches[i].information;
    const Vector3 offset = {matches[i].pose.x - poses[i].x, matches[i].pose.y - poses[i].y,
                            geometry::NormalizeAngle(matches[i].pose.theta - poses[i].theta)};
    diagonal[i] = matching::Add(diagonal[i], information);
    const Vector3 pulled = Apply(information, offset);
    for (std::size_t k = 0; k < 3; ++k) rhs[i][k] += pulled[k];
  }
  // Odometry terms between i and i + 1: r = e + A δ_i + B δ_{i+1} in frame i, weight Q⁻¹.
  for (std::size_t i = 0; i + 1 < count && i < count; ++i) {
    if (i + 1 > last + 1) break;
    const Pose2 increment = geometry::Relative(odometry[i], odometry[i + 1]);
    std::array<double, 3> sigma = MotionSigmas(increment, motion);
    if (timing.jitter > 0.0) {
      const double translation = std::sqrt(2.0) * timing.jitter * timing.speed;
      const double rotation = std::sqrt(2.0) * timing.jitter * timing.turn_rate;
      sigma = {std::hypot(sigma[0], translation), std::hypot(sigma[1], translation),
               std::hypot(sigma[2], rotation)};
    }
    // A step without motion ties its frames together firmly, but not infinitely.
    constexpr double kSmallestSigma = 1e-4;
    const auto inverse_variance = [&](std::size_t k) {
      return 1.0 / std::pow(std::max(sigma[k], kSmallestSigma), 2);
    };
    const Matrix3 weight =
        matching::Diagonal(inverse_variance(0), inverse_variance(1), inverse_variance(2));
    const Pose2 measured = geometry::Relative(poses[i], poses[i + 1]);
    const Vector3 error = {measured.x - increment.x, measured.y - increment.y,
                           geometry::NormalizeAngle(measured.theta - increment.theta)};
    const double c = std::cos(poses[i].theta), s = std::sin(poses[i].theta);
    const double dx = poses[i + 1].x - poses[i].x, dy = poses[i + 1].y - poses[i].y;
    // t = Rᵢᵀ (p_{i+1} − p_i): ∂t/∂p_{i+1} = Rᵢᵀ, ∂t/∂p_i = −Rᵢᵀ, ∂t/∂θ_i = −Rᵢᵀ J d.
    const Matrix3 b = {{{c, s, 0.0}, {-s, c, 0.0}, {0.0, 0.0, 1.0}}};
    const Matrix3 a = {{{-c, -s, -s * dx + c * dy}, {s, -c, -c * dx - s * dy}, {0.0, 0.0, -1.0}}};
    const bool first_free = i >= 1, second_free = i + 1 <= last;
    const Matrix3 at_w = Transpose(a), bt_w = Transpose(b);
    Matrix3 atw{}, btw{};
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) {
        atw[r][k] = at_w[r][k] * weight[k][k];
        btw[r][k] = bt_w[r][k] * weight[k][k];
      }
    const Vector3 weighted_error = {weight[0][0] * error[0], weight[1][1] * error[1],
                                    weight[2][2] * error[2]};
    if (first_free) {
      diagonal[i] = matching::Add(diagonal[i], Multiply(atw, a));
      const Vector3 g = Apply(Transpose(a), weighted_error);
      for (std::size_t k = 0; k < 3; ++k) rhs[i][k] -= g[k];
    }
    if (second_free) {
      diagonal[i + 1] = matching::Add(diagonal[i + 1], Multiply(btw, b));
      const Vector3 g = Apply(Transpose(b), weighted_error);
      for (std::size_t k = 0; k < 3; ++k) rhs[i + 1][k] -= g[k];
    }
    if (first_free && second_free)
      upper[i] = Multiply(atw, b);  // block (i, i + 1); (i + 1, i) is its transpose
  }
  // Block Thomas: forward elimination, back substitution.
  std::vector<Matrix3> inverse(unknowns + 1);
  std::vector<Vector3> y(unknowns + 1);
  for (std::size_t i = 1; i <= last; ++i) {
    Matrix3 d = diagonal[i];
    Vector3 r = rhs[i];
    if (i > 1) {
      const Matrix3 lower = Transpose(upper[i - 1]);
      const Matrix3 factor = [&] {
        Matrix3 m{};
        for (int p = 0; p < 3; ++p)
          for (int q = 0; q < 3; ++q)
            for (int k = 0; k < 3; ++k) m[p][q] += lower[p][k] * inverse[i - 1][k][q];
        return m;
      }();
      for (int p = 0; p < 3; ++p)
        for (int q = 0; q < 3; ++q)
          for (int k = 0; k < 3; ++k) d[p][q] -= factor[p][k] * upper[i - 1][k][q];
      const Vector3 carried = Apply(factor, y[i - 1]);
      for (std::size_t k = 0; k < 3; ++k) r[k] -= carried[k];
    }
    inverse[i] = Inverse(d);
    y[i] = r;
  }
  std::vector<Vector3> delta(unknowns + 2);
  for (std::size_t i = last; i >= 1; --i) {
    Vector3 r = y[i];
    if (i < last) {
      const Vector3 next = Apply(upper[i], delta[i + 1]);
      for (std::size_t k = 0; k < 3; ++k) r[k] -= next[k];
    }
    delta[i] = Apply(inverse[i], r);
  }
  for (std::size_t i = 1; i <= last; ++i)
    poses[i] = {poses[i].x + delta[i][0], poses[i].y + delta[i][1],
                geometry::NormalizeAngle(poses[i].theta + delta[i][2])};
  return poses;
}

double StampJitter(std::span<const double> stamps) {
  if (stamps.size() < 3) return 0.0;
  std::vector<double> gaps(stamps.size() - 1);
  for (std::size_t i = 0; i + 1 < stamps.size(); ++i) gaps[i] = stamps[i + 1] - stamps[i];
  const auto median = [](std::vector<double>& values) {
    const auto middle = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
    std::nth_element(values.begin(), middle, values.end());
    return *middle;
  };
  const double typical = median(gaps);
  for (double& gap : gaps) gap = std::abs(gap - typical);
  return 1.4826 * median(gaps) / std::sqrt(2.0);
}

OdometryTiming IntervalTiming(std::span<const Pose2> odometry, std::span<const double> stamps, double jitter) {
  assert(odometry.size() == stamps.size());
  OdometryTiming timing;
  if (jitter <= 0.0 || stamps.size() < 2) return timing;
  const double duration = stamps.back() - stamps.front();
  if (!(duration > 0.0)) return timing;
  double path = 0.0, turned = 0.0;
  for (std::size_t i = 1; i < odometry.size(); ++i) {
    const Pose2 step = geometry::Relative(odometry[i - 1], odometry[i]);
    path += std::hypot(step.x, step.y);
    turned += std::abs(step.theta);
  }
  timing.jitter = jitter;
  timing.speed = path / duration;
  timing.turn_rate = turned / duration;
  return timing;
}

}  // namespace dgmap::filter
