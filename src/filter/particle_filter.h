#pragma once
// The Rao-Blackwellized particle filter of GMapping, run on the main robot. The per-particle work
// is handed to a MatchingBackend; everything here is serial and pure (no I/O, threads or clocks).

#include <cstdint>
#include <optional>
#include <vector>

#include "filter/counter_random.h"
#include "filter/laser_odometry.h"
#include "filter/matching_backend.h"
#include "filter/motion_model.h"
#include "filter/trajectory_tree.h"
#include "geometry/laser_scan.h"
#include "grid/occupancy_grid.h"
#include "matching/scan_matcher.h"

namespace dgmap::filter {

struct FilterOptions {
  int particles = 30;
  double linearUpdate = 1.0;      // metres travelled before the next processed scan
  double angularUpdate = 0.5;     // radians turned before the next processed scan
  double temporalUpdate = -1.0;   // seconds; < 0 disables the time trigger
  double resampleThreshold = 0.5; // resample when N_eff < resampleThreshold · N
  double ogain = 3.0;             // weights are smoothed by 1 / (ogain · N)
  std::uint64_t seed = 0;

  friend bool operator==(const FilterOptions&, const FilterOptions&) = default;
};

// Where the trajectory puts the scans between two filter updates (ours; slam_gmapping has no
// trajectory output, only the map → odom transform of the last update).
enum class BetweenUpdates {
  kOdometry,  // the last corrected pose composed with the odometry increment (map → odom ⊕ odom)
  kInterpolated,  // each update's correction spread over the scans since the previous update
  // Each scan matched against the best trajectory's nearby processed scans and fused with the
  // odometry between the scans (SmoothInterval); the best on every log and world tested (issue 15).
  kMatched,
};

struct TrajectoryOptions {
  BetweenUpdates between_updates = BetweenUpdates::kMatched;
  // kMatched: the odometry between consecutive scans is weighed in the smoothing with the motion
  // model's standard deviations times this factor (1: the model's; larger trusts the matches more
  // where the scans constrain the pose; along a direction no scan pins, the odometry still decides).
  double matched_odometry_noise = 1.0;
  // kMatched: after the run, match every scan between updates against the map of all processed
  // scans at the best particle's final poses (instead of a window of nearby scans during the
  // run), fused with the odometry as before. Needs the caller's scans (SlamSession::ScanSource:
  // `dgmap run` gives its log's); without them (the node) the window during the run.
  bool matched_final_map = true;
  // kMatched: the odometry's timing error (its stamps' jitter, StampJitter, times the robot's
  // speed) is added to the motion model's noise of the increments in the smoothing; a regular
  // stream (jitter 0) changes nothing.
  bool matched_timing_noise = true;
  friend bool operator==(const TrajectoryOptions&, const TrajectoryOptions&) = default;
};

// All options of one SLAM run, one struct per component.
struct SlamOptions {
  FilterOptions filter;
  MotionModelOptions motion;
  matching::MatcherOptions matcher;
  grid::GridOptions grid;
  TrajectoryOptions trajectory;
  LaserOdometryOptions laser_odometry;
};

struct Particle {
  geometry::Pose2 pose;
  double log_weight = 0.0;  // accumulated since the last resampling
  double weight_sum = 0.0;  // accumulated over the particle's whole lineage
  TrajectoryHandle trajectory;
};

struct StepOutcome {
  bool processed = false;  // the scan triggered a filter update
  bool resampled = false;
  double neff = 0.0;
  int best_particle = 0;
  int score_evaluations = 0;  // summed over particles
  // The observation log-likelihood the particles were weighted by on this scan, averaged over them
  // (0 when the scan was not matched): how well the scans fit the maps, without ground truth.
  double mean_log_likelihood = 0.0;
  // SlamSession: the length (m) of an odometry step it dropped as a jump before this scan, or 0.
  double odometry_jump = 0.0;
  // SlamSession: readings of this scan beyond geometry::kMaxPlausibleRange (taken as no return).
  std::size_t implausible_ranges = 0;
  // ProcessOdometry: the filter was due for an update at this frame, but it had no scan.
  bool update_due = false;
  // SlamSession: the odometry heading check (LaserOdometryOptions::check) fired on this frame; the
  // filter takes the laser-odometry front end from here on.
  bool heading_check_fired = false;
};

class ParticleFilter {
 public:
  ParticleFilter(const SlamOptions& options, MatchingBackend& backend);

  // Steps 1–6 for one scan (see the .cc). Frames must come in stamp order. `motion_covariance`,
  // when given, replaces the motion model's noise for this frame's odometry increment (a
  // covariance in the previous odometry pose's frame: the laser-odometry front end's).
  StepOutcome ProcessScan(const geometry::SensorFrame& frame,
                          const std::optional<matching::Matrix3>& motion_covariance = std::nullopt);
  // Step 1 only, for a frame whose scan was dropped (a real-time front end fell behind): its
  // odometry step reaches the motion model as every frame's does (with the same random numbers as
  // when the scan is there; `motion_covariance` as in ProcessScan). An update it was due for waits
  // for the next scan.
  StepOutcome ProcessOdometry(double stamp, const geometry::Pose2& odometry,
                              const std::optional<matching::Matrix3>& motion_covariance = std::nullopt);

  const std::vector<Particle>& particles() const { return particles_; }
  const std::vector<double>& normalized_weights() const { return weights_; }
  int best_particle() const;
  std::uint64_t frames_seen() const { return frames_seen_; }
  std::uint64_t processed_scans() const { return processed_scans_; }
  // The best particle's trajectory: one point per processed scan, oldest first.
  std::vector<TrajectoryPoint> BestTrajectory() const { return Unroll(particles_[best_particle()].trajectory); }
  const SlamOptions& options() const { return options_; }

 private:
  bool ShouldProcess(double stamp) const;
  // Step 1; returns the frame's index.
  std::uint64_t Predict(const geometry::Pose2& odometry,
                        const std::optional<matching::Matrix3>& motion_covariance);
  void NormalizeWeights();
  std::vector<int> LowVarianceResample(std::uint64_t frame) const;

  SlamOptions options_;
  MatchingBackend& backend_;
  CounterRandom random_;
  std::vector<Particle> particles_;
  std::vector<double> weights_;  // normalised, from the last update
  double neff_ = 0.0;
  std::optional<geometry::Pose2> last_odometry_;
  double linear_distance_ = 0.0;
  double angular_distance_ = 0.0;
  double last_update_stamp_ = 0.0;
  std::uint64_t frames_seen_ = 0;
  std::uint64_t processed_scans_ = 0;
};

}  // namespace dgmap::filter
