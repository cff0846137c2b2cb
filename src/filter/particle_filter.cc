#include "filter/particle_filter.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>

namespace dgmap::filter {

using geometry::Pose2;

ParticleFilter::ParticleFilter(const SlamOptions& options, MatchingBackend& backend)
    : options_(options), backend_(backend), random_(options.filter.seed) {
  assert(options.filter.particles > 0);
  particles_.resize(static_cast<std::size_t>(options.filter.particles));
  weights_.assign(particles_.size(), 1.0 / static_cast<double>(particles_.size()));
  backend_.Start(options.filter.particles, options.matcher, options.grid);
}

bool ParticleFilter::ShouldProcess(double stamp) const {
  if (processed_scans_ == 0) return true;  // the first scan is registered at once
  const FilterOptions& o = options_.filter;
  return linear_distance_ >= o.linearUpdate || angular_distance_ >= o.angularUpdate ||
         (o.temporalUpdate >= 0.0 && stamp - last_update_stamp_ > o.temporalUpdate);
}

std::uint64_t ParticleFilter::Predict(const Pose2& odometry,
                                      const std::optional<matching::Matrix3>& motion_covariance) {
  const std::uint64_t frame_index = frames_seen_++;
  const Pose2 odometry_before = last_odometry_.value_or(odometry);
  const std::optional<matching::Matrix3> factor =
      motion_covariance ? std::optional(CholeskyFactor(*motion_covariance)) : std::nullopt;
  for (std::size_t slot = 0; slot < particles_.size(); ++slot) {
    const std::array<double, 3> z = {random_.Gaussian(RandomStream::kMotion, frame_index, slot, 0),
                                     random_.Gaussian(RandomStream::kMotion, frame_index, slot, 1),
                                     random_.Gaussian(RandomStream::kMotion, frame_index, slot, 2)};
    particles_[slot].pose =
        factor ? SampleCorrelatedMotion(particles_[slot].pose, odometry_before, odometry, *factor, z)
               : SampleMotion(particles_[slot].pose, odometry_before, odometry, options_.motion, z);
  }
  linear_distance_ += std::hypot(odometry.x - odometry_before.x, odometry.y - odometry_before.y);
  angular_distance_ += std::abs(geometry::NormalizeAngle(odometry.theta - odometry_before.theta));
  last_odometry_ = odometry;
  return frame_index;
}

StepOutcome ParticleFilter::ProcessOdometry(double stamp, const Pose2& odometry,
                                            const std::optional<matching::Matrix3>& motion_covariance) {
  Predict(odometry, motion_covariance);
  StepOutcome outcome;
  outcome.update_due = ShouldProcess(stamp);
  outcome.best_particle = best_particle();
  return outcome;
}

StepOutcome ParticleFilter::ProcessScan(const geometry::SensorFrame& frame,
                                        const std::optional<matching::Matrix3>& motion_covariance) {
  StepOutcome outcome;

  // 1. Predict: move every particle by the motion model, on every scan.
  const std::uint64_t frame_index = Predict(frame.odometry, motion_covariance);

  // 2. Decide whether this scan updates the filter.
  if (!ShouldProcess(frame.scan.stamp)) {
    outcome.best_particle = best_particle();
    return outcome;
  }
  outcome.processed = true;

  // 3. Scan-match every particle and register the scan into its map (in the back end).
  const matching::PreparedScan prepared = matching::PrepareScan(frame.scan, options_.matcher);
  const ScanStep step{processed_scans_, &frame.scan, &prepared, processed_scans_ > 0};
  std::vector<ParticleWork> work(particles_.size());
  for (std::size_t slot = 0; slot < particles_.size(); ++slot) {
    work[slot].predicted = particles_[slot].pose;
    if (options_.matcher.improved_proposal) {
      for (std::uint64_t k = 0; k < 3; ++k)
        work[slot].noise[k] = random_.Gaussian(RandomStream::kProposal, frame_index, slot, k);
    }
  }
  const std::vector<matching::MatchResult> results = backend_.ProcessParticles(step, work);
  for (std::size_t slot = 0; slot < particles_.size(); ++slot) {
    Particle& particle = particles_[slot];
    particle.pose = results[slot].pose;
    particle.log_weight += results[slot].log_likelihood;
    particle.weight_sum += results[slot].log_likelihood;
    outcome.score_evaluations += results[slot].evaluations;
    outcome.mean_log_likelihood += results[slot].log_likelihood;
  }
  outcome.mean_log_likelihood /= static_cast<double>(particles_.size());

  // 4. Normalise the weights and compute N_eff.
  NormalizeWeights();
  outcome.neff = neff_;

  // 5. Resample when N_eff drops below the threshold (never on the first scan).
  std::vector<int> parents(particles_.size());
  for (std::size_t i = 0; i < parents.size(); ++i) parents[i] = static_cast<int>(i);
  if (step.match && neff_ < options_.filter.resampleThreshold * static_cast<double>(particles_.size())) {
    parents = LowVarianceResample(frame_index);
    ApplyParents(particles_, parents);
    for (Particle& particle : particles_) particle.log_weight = 0.0;  // the lineage sum stays
    outcome.resampled = true;
  }
  backend_.Resample(parents);

  // 6. Extend every particle's trajectory (its map already holds the scan).
  for (Particle& particle : particles_)
    particle.trajectory = std::make_shared<const TrajectoryNode>(particle.pose, frame_index, particle.trajectory);

  linear_distance_ = 0.0;
  angular_distance_ = 0.0;
  last_update_stamp_ = frame.scan.stamp;
  ++processed_scans_;
  outcome.best_particle = best_particle();
  return outcome;
}

void ParticleFilter::NormalizeWeights() {
  // GMapping's smoothing: w_i ∝ exp(gain · (l_i − max l)), gain = 1 / (ogain · N).
  const double gain = 1.0 / (options_.filter.ogain * static_cast<double>(particles_.size()));
  double max_log = -std::numeric_limits<double>::infinity();
  for (const Particle& particle : particles_) max_log = std::max(max_log, particle.log_weight);
  double total = 0.0;
  for (std::size_t i = 0; i < particles_.size(); ++i) {
    weights_[i] = std::exp(gain * (particles_[i].log_weight - max_log));
    total += weights_[i];
  }
  double sum_of_squares = 0.0;
  for (double& w : weights_) {
    w /= total;
    sum_of_squares += w * w;
  }
  neff_ = 1.0 / sum_of_squares;
}

std::vector<int> ParticleFilter::LowVarianceResample(std::uint64_t frame) const {
  // Systematic resampling: N equally spaced pointers with one random offset.
  const std::size_t n = particles_.size();
  const double interval = 1.0 / static_cast<double>(n);
  double target = interval * random_.Uniform(RandomStream::kResampling, frame, 0, 0);
  std::vector<int> parents;
  parents.reserve(n);
  double cumulative = 0.0;
  for (std::size_t i = 0; i < n && parents.size() < n; ++i) {
    cumulative += weights_[i];
    while (cumulative > target && parents.size() < n) {
      parents.push_back(static_cast<int>(i));
      target += interval;
    }
  }
  while (parents.size() < n) parents.push_back(static_cast<int>(n - 1));  // rounding at the end
  return parents;
}

int ParticleFilter::best_particle() const {
  int best = 0;
  for (std::size_t i = 1; i < particles_.size(); ++i)
    if (particles_[i].weight_sum > particles_[static_cast<std::size_t>(best)].weight_sum) best = static_cast<int>(i);
  return best;
}

}  // namespace dgmap::filter
