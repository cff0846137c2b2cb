#pragma once
// Poses with a Gaussian uncertainty, and what a scan match tells about a pose: the information
// the scan's surfaces give, and its fusion with a prior such as the odometry's. Built on the
// matcher's public functions only.

#include <array>

#include "geometry/pose.h"
#include "grid/occupancy_grid.h"
#include "matching/scan_matcher.h"

namespace dgmap::matching {

// Rows and columns x, y, θ (metres, radians), in the world frame.
using Matrix3 = std::array<std::array<double, 3>, 3>;

Matrix3 Diagonal(double xx, double yy, double tt);
Matrix3 Add(const Matrix3& a, const Matrix3& b);
Matrix3 Scale(const Matrix3& a, double factor);
// Inverse of a symmetric positive definite matrix (eigenvalues below `floor` are raised to it).
Matrix3 InverseSymmetric(const Matrix3& a, double floor = 1e-300);
// Eigenvalues (ascending) and the unit eigenvectors as the columns of `vectors`, by Jacobi.
void EigenSymmetric(const Matrix3& a, std::array<double, 3>& values, Matrix3& vectors);
// The nearest positive semi-definite matrix: negative eigenvalues set to 0.
Matrix3 PositivePart(const Matrix3& a);
// R · a · Rᵀ for R the rotation by `theta` about z (x, y turned, θ kept): a covariance given in a
// robot frame, expressed in the world frame.
Matrix3 RotateCovariance(const Matrix3& a, double theta);

struct PoseGaussian {
  geometry::Pose2 mean;
  Matrix3 covariance{};  // world frame
};

// What the scan's shape can tell about the pose, in the robot frame: for every matched beam whose
// endpoint lies on a locally straight surface (with its neighbours' endpoints), the point-to-line
// information Jᵀ(2/lsigma)J of a residual along the surface normal, J = [nₓ, n_y, n · (p⊥)]. A
// corridor's walls give none along the corridor, a corner or a door frame gives some. Free of the
// grid's sampling, and cheap: the curvature of Score itself, by finite differences, is rugged
// along a wall (the cells' mean hit points repeat only cell by cell, far endpoints are sparse), so
// that a featureless corridor came out only 9 times better pinned across than along.
Matrix3 SurfaceInformation(const PreparedScan& scan, const MatcherOptions& options);

// The product of the prior with the match's Gaussian (mean `optimum`, information `information`):
// a weighted mean per direction, the prior's where the match says nothing. Angles are unwrapped
// around the prior.
PoseGaussian FuseWithPrior(const PoseGaussian& prior, const geometry::Pose2& optimum,
                           const Matrix3& information);

// How much one matched beam tells: GMapping's likelihood's 2/lsigma (lsigma is wide on purpose,
// since neighbouring beams are far from independent: a match pins a pose to a centimetre or two),
// or 1/σ² with σ² the mean squared residual of the matched beams at the optimum (the classical
// ICP covariance; far tighter, since it counts every beam as independent).
enum class BeamInformation { kLikelihood, kResiduals };

// What the scan tells about the pose at `pose`, where `fit` is its Likelihood: SurfaceInformation
// scaled per beam as `beam_information` says and by the share of beams that found the map, in the
// world frame (the scan's heading `pose.theta`).
Matrix3 FitInformation(const LikelihoodAndScore& fit, const geometry::Pose2& pose, const PreparedScan& scan,
                       const MatcherOptions& options, BeamInformation beam_information);

struct PriorMatch {
  PoseGaussian posterior;  // the fused estimate
  MatchResult match;       // the hill climbing's optimum (its score, evaluations, …)
  // SurfaceInformation in the world frame, scaled per beam as BeamInformation says and by the
  // share of beams that found the map; zero when the match failed.
  Matrix3 information{};
  bool matched = false;    // the optimum's score beat minimumScore
};


// Hill-climbs from the prior's mean, then fuses the optimum with the prior. A match at or below
// minimumScore gives the prior unchanged.
PriorMatch MatchWithPrior(const grid::OccupancyGrid& map, const PoseGaussian& prior,
                          const PreparedScan& scan, const MatcherOptions& options,
                          BeamInformation beam_information);

}  // namespace dgmap::matching
