#include "matching/pose_gaussian.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

namespace dgmap::matching {

Matrix3 Diagonal(double xx, double yy, double tt) {
  Matrix3 m{};
  m[0][0] = xx;
  m[1][1] = yy;
  m[2][2] = tt;
  return m;
}

Matrix3 Add(const Matrix3& a, const Matrix3& b) {
  Matrix3 m{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m[i][j] = a[i][j] + b[i][j];
  return m;
}

Matrix3 Scale(const Matrix3& a, double factor) {
  Matrix3 m{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m[i][j] = a[i][j] * factor;
  return m;
}

void EigenSymmetric(const Matrix3& a, std::array<double, 3>& values, Matrix3& vectors) {
  Matrix3 m = a;
  vectors = Diagonal(1.0, 1.0, 1.0);
  // Cyclic Jacobi rotations; a 3 × 3 matrix converges to double precision in a few sweeps.
  for (int sweep = 0; sweep < 32; ++sweep) {
    const double off = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
    const double diagonal = m[0][0] * m[0][0] + m[1][1] * m[1][1] + m[2][2] * m[2][2];
    if (off <= 1e-30 * diagonal || off == 0.0) break;
    for (int p = 0; p < 2; ++p) {
      for (int q = p + 1; q < 3; ++q) {
        if (m[p][q] == 0.0) continue;
        const double tau = (m[q][q] - m[p][p]) / (2.0 * m[p][q]);
        const double t = (tau >= 0.0 ? 1.0 : -1.0) / (std::abs(tau) + std::sqrt(1.0 + tau * tau));
        const double c = 1.0 / std::sqrt(1.0 + t * t), s = t * c;
        for (int k = 0; k < 3; ++k) {  // m ← Jᵀ m J, columns then rows
          const double mkp = m[k][p], mkq = m[k][q];
          m[k][p] = c * mkp - s * mkq;
          m[k][q] = s * mkp + c * mkq;
        }
        for (int k = 0; k < 3; ++k) {
          const double mpk = m[p][k], mqk = m[q][k];
          m[p][k] = c * mpk - s * mqk;
          m[q][k] = s * mpk + c * mqk;
        }
        for (int k = 0; k < 3; ++k) {
          const double vkp = vectors[k][p], vkq = vectors[k][q];
          vectors[k][p] = c * vkp - s * vkq;
          vectors[k][q] = s * vkp + c * vkq;
        }
      }
    }
  }
  std::array<int, 3> order = {0, 1, 2};
  std::sort(order.begin(), order.end(), [&](int i, int j) { return m[i][i] < m[j][j]; });
  const Matrix3 unsorted = vectors;
  for (int k = 0; k < 3; ++k) {
    values[static_cast<std::size_t>(k)] = m[order[k]][order[k]];
    for (int row = 0; row < 3; ++row) vectors[row][k] = unsorted[row][order[k]];
  }
}

namespace {

// V · diag(f(λ)) · Vᵀ.
template <typename F>
Matrix3 MapEigenvalues(const Matrix3& a, F f) {
  std::array<double, 3> values{};
  Matrix3 vectors{};
  EigenSymmetric(a, values, vectors);
  Matrix3 m{};
  for (int k = 0; k < 3; ++k) {
    const double value = f(values[static_cast<std::size_t>(k)]);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) m[i][j] += vectors[i][k] * value * vectors[j][k];
  }
  return m;
}

}  // namespace

Matrix3 InverseSymmetric(const Matrix3& a, double floor) {
  return MapEigenvalues(a, [floor](double value) { return 1.0 / std::max(value, floor); });
}

Matrix3 PositivePart(const Matrix3& a) {
  return MapEigenvalues(a, [](double value) { return std::max(value, 0.0); });
}

Matrix3 RotateCovariance(const Matrix3& a, double theta) {
  const double c = std::cos(theta), s = std::sin(theta);
  const Matrix3 r = {{{c, -s, 0.0}, {s, c, 0.0}, {0.0, 0.0, 1.0}}};
  Matrix3 ra{}, m{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) ra[i][j] += r[i][k] * a[k][j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) m[i][j] += ra[i][k] * r[j][k];
  return m;
}

namespace {

// hypot(dx, dy) > limit, with hypot (a libm call) only where the squared distance is within
// rounding of the limit's square: the same answer, a fraction of the cost.
bool Farther(double dx, double dy, double limit) {
  const double squared = dx * dx + dy * dy, limit_squared = limit * limit;
  if (squared > limit_squared * (1.0 + 1e-9)) return true;
  if (squared < limit_squared * (1.0 - 1e-9)) return false;
  return std::hypot(dx, dy) > limit;
}

}  // namespace

Matrix3 SurfaceInformation(const PreparedScan& scan, const MatcherOptions& options) {
  // Endpoints in the robot frame, NaN for beams that are not matched.
  const std::size_t count = scan.beams.size();
  std::vector<geometry::Point2> points(count, {std::nan(""), std::nan("")});
  for (std::size_t i = 0; i < count; ++i) {
    const PreparedScan::Beam& beam = scan.beams[i];
    if (!beam.matched) continue;
    points[i] = {scan.mount.x + beam.range * beam.cos_angle, scan.mount.y + beam.range * beam.sin_angle};
  }
  constexpr int kNeighbours = 2;      // a window of five endpoints along the scan
  constexpr double kGate = 0.5;       // m: farther neighbours are another surface
  constexpr double kFlatness = 0.05;  // the spread across the fitted line, relative to along it
  const double per_beam = 2.0 / options.lsigma;
  Matrix3 information{};
  for (std::size_t i = 0; i < count; ++i) {
    const geometry::Point2 p = points[i];
    if (std::isnan(p.x)) continue;
    double sx = 0.0, sy = 0.0;
    // (On the stack: a heap vector here was 630 allocations per scan, which the matching threads
    // contended for in one malloc arena.)
    geometry::Point2 near[2 * kNeighbours + 1];
    std::size_t near_count = 0;
    for (int k = -kNeighbours; k <= kNeighbours; ++k) {
      const std::ptrdiff_t j = static_cast<std::ptrdiff_t>(i) + k;
      if (j < 0 || j >= static_cast<std::ptrdiff_t>(count)) continue;
      const geometry::Point2 q = points[static_cast<std::size_t>(j)];
      if (std::isnan(q.x) || Farther(q.x - p.x, q.y - p.y, kGate)) continue;
      near[near_count++] = q;
      sx += q.x;
      sy += q.y;
    }
    if (near_count < 3) continue;
    const double mx = sx / static_cast<double>(near_count), my = sy / static_cast<double>(near_count);
    double cxx = 0.0, cxy = 0.0, cyy = 0.0;
    for (std::size_t n = 0; n < near_count; ++n) {
      const geometry::Point2& q = near[n];
      cxx += (q.x - mx) * (q.x - mx);
      cxy += (q.x - mx) * (q.y - my);
      cyy += (q.y - my) * (q.y - my);
    }
    // The line's direction is the 2 × 2 scatter's major axis; the normal is the minor one.
    const double half_trace = 0.5 * (cxx + cyy);
    const double root = std::sqrt(0.25 * (cxx - cyy) * (cxx - cyy) + cxy * cxy);
    const double major = half_trace + root, minor = half_trace - root;
    if (!(major > 0.0) || minor > kFlatness * kFlatness * major) continue;
    const double angle = 0.5 * std::atan2(2.0 * cxy, cxx - cyy);  // of the major axis
    const double nx = -std::sin(angle), ny = std::cos(angle);
    const double jacobian[3] = {nx, ny, nx * -p.y + ny * p.x};
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) information[a][b] += per_beam * jacobian[a] * jacobian[b];
  }
  return information;
}

PoseGaussian FuseWithPrior(const PoseGaussian& prior, const geometry::Pose2& optimum,
                           const Matrix3& information) {
  // Covariances below (1 µm)² or (1 µrad)² are taken as that: a prior without motion is exact.
  const Matrix3 prior_information = InverseSymmetric(prior.covariance, 1e-12);
  PoseGaussian posterior;
  posterior.covariance = InverseSymmetric(Add(prior_information, information));
  const double difference[3] = {optimum.x - prior.mean.x, optimum.y - prior.mean.y,
                                geometry::NormalizeAngle(optimum.theta - prior.mean.theta)};
  // μ = μp + Σ Λm (xm − μp).
  double pulled[3] = {0.0, 0.0, 0.0};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) pulled[i] += information[i][j] * difference[j];
  double shift[3] = {0.0, 0.0, 0.0};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) shift[i] += posterior.covariance[i][j] * pulled[j];
  posterior.mean = {prior.mean.x + shift[0], prior.mean.y + shift[1],
                    geometry::NormalizeAngle(prior.mean.theta + shift[2])};
  return posterior;
}

Matrix3 FitInformation(const LikelihoodAndScore& fit, const geometry::Pose2& pose, const PreparedScan& scan,
                       const MatcherOptions& options, BeamInformation beam_information) {
  int usable = 0;
  for (const PreparedScan::Beam& beam : scan.beams) usable += beam.matched ? 1 : 0;
  if (fit.matched_beams == 0 || usable == 0) return {};
  // SurfaceInformation counts 2/lsigma per beam; beams that found no map count for nothing.
  double factor = static_cast<double>(fit.matched_beams) / usable;
  if (beam_information == BeamInformation::kResiduals) {
    // σ²: what the likelihood sums, −lsigma · Σ −d²/lsigma, with the misses' share taken out. A mean
    // squared residual below (1 mm)² is taken as that: noise-free scans would otherwise be
    // trusted without limit.
    const int misses = usable - fit.matched_beams;
    const double squared_distances = -options.lsigma * fit.log_likelihood - 0.5 * misses;
    constexpr double kSmallestVariance = 1e-6;
    const double variance = std::max(squared_distances / fit.matched_beams, kSmallestVariance);
    factor *= options.lsigma / (2.0 * variance);
  }
  return RotateCovariance(Scale(SurfaceInformation(scan, options), factor), pose.theta);
}

PriorMatch MatchWithPrior(const grid::OccupancyGrid& map, const PoseGaussian& prior,
                          const PreparedScan& scan, const MatcherOptions& options,
                          BeamInformation beam_information) {
  PriorMatch result;
  result.match = HillClimb(map, prior.mean, scan, options);
  result.posterior = prior;
  if (!(result.match.score > options.minimumScore)) return result;
  result.matched = true;
  const LikelihoodAndScore fit = Likelihood(map, result.match.pose, scan, options);
  ++result.match.evaluations;
  result.match.matched_beams = fit.matched_beams;
  if (fit.matched_beams == 0) return result;
  result.information = FitInformation(fit, result.match.pose, scan, options, beam_information);
  result.posterior = FuseWithPrior(prior, result.match.pose, result.information);
  return result;
}

}  // namespace dgmap::matching
