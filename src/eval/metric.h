#pragma once
// The relations metric of Kümmerle et al. (2009) as Freiburg's metricEvaluator computes it: for
// every ground-truth relation δ* between stamps t1 and t2, the estimated relation δ = T1⁻¹·T2 is
// compared with δ* component by component (see README-eval.md for the exact convention).

#include <cstddef>
#include <span>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/relation.h"
#include "geometry/pose.h"
#include "io/log.h"

namespace dgmap::eval {

struct EvaluateOptions {
  // A trajectory pose this close to a relation stamp (seconds) is used as the pose at that stamp.
  double stamp_tolerance = 0.1;
  // A relation stamp farther than this (seconds) before the trajectory's first or after its last
  // stamp is unmatched.
  double span_margin = 1.0;
  // Let odometry also carry the first or last pose to stamps outside that span. Off: past the end
  // of a cut-short run it would measure the odometry, not the SLAM result.
  bool odometry_beyond_span = false;
};

// How the pose at one relation stamp was found.
enum class PoseSource {
  kTrajectory,              // the nearest trajectory pose, within stamp_tolerance
  kOdometry,                // the nearest trajectory pose moved by the odometry increment
  kNearestBeyondTolerance,  // the nearest trajectory pose, farther than stamp_tolerance (a warning)
  kNone,                    // no pose: the relation is unmatched
};

struct PoseMatch {
  PoseSource source = PoseSource::kNone;
  double gap = 0.0;      // seconds between the wanted stamp and the nearest trajectory stamp
  geometry::Pose2 pose;  // in the trajectory's frame (meaningless for kNone)
};

struct RelationResult {
  Relation relation;
  PoseMatch match1;
  PoseMatch match2;
  bool used = false;                 // both stamps matched; the errors below are set only then
  geometry::Pose2 estimated_motion;  // T1⁻¹·T2
  double dx = 0.0;                   // estimated − ground truth, metres
  double dy = 0.0;
  double dtheta = 0.0;                // wrapped to [−π, π), radians
  double translational_error = 0.0;   // √(dx² + dy²), metres
  double rotational_error_deg = 0.0;  // |dtheta| in degrees
};

// Population statistics (divide by count) of one error series; NaN everywhere when count is 0.
struct ErrorStatistics {
  double mean = 0.0;
  double std = 0.0;
  double min = 0.0;
  double max = 0.0;
  std::size_t count = 0;
};

ErrorStatistics ComputeStatistics(std::span<const double> values);

struct Report {
  std::size_t relations = 0;  // relations given
  std::size_t used = 0;       // relations with both poses found
  std::size_t unmatched = 0;  // relations == used + unmatched
  // Relation endpoints (two per used relation) by how their pose was found.
  std::size_t endpoints_from_odometry = 0;
  std::size_t endpoints_beyond_tolerance = 0;
  double largest_gap_beyond_tolerance = 0.0;  // seconds, over the kNearestBeyondTolerance endpoints
  ErrorStatistics translational_abs;          // m
  ErrorStatistics translational_sq;           // m²
  ErrorStatistics rotational_abs_deg;         // deg
  ErrorStatistics rotational_sq_deg2;         // deg²
  std::vector<RelationResult> per_relation;   // one per given relation, in the given order
};

// Evaluates a trajectory against the relations. Odometry, when given, bridges relation stamps that
// lie between the trajectory's poses (e.g. a SLAM output that holds only the processed scans).
// Neither needs to be in stamp order.
Report Evaluate(std::span<const io::StampedPose> trajectory, std::span<const Relation> relations,
                const EvaluateOptions& options, std::span<const io::OdometrySample> odometry = {});

// {relations, used, unmatched, trans_abs, trans_sq, rot_abs_deg, rot_sq_deg2}, the last four each
// {mean, std, min, max} (null when nothing was used). Read by scripts and CI: keep the keys stable.
nlohmann::json ToJson(const Report& report);

}  // namespace dgmap::eval
