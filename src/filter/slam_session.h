#pragma once
// One SLAM run over a stream of frames: the particle filter plus the bookkeeping that outputs need
// (stamps and odometry of every frame, the processed scans). Pure: no I/O, threads or clocks.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "filter/particle_filter.h"

namespace dgmap::filter {

struct StampedFramePose {
  double stamp = 0.0;
  geometry::Pose2 pose;
  bool processed = false;  // the filter updated on this frame
};

class SlamSession {
 public:
  SlamSession(const SlamOptions& options, MatchingBackend& backend);

  // Adds the next frame. A frame whose odometry lies more than kOdometryJumpLimit from the
  // previous frame's is taken as an odometry reset or a corrupt sample: the filter sees no motion
  // for it, and the odometry after it continues from there (StepOutcome::odometry_jump reports it).
  StepOutcome Add(const geometry::SensorFrame& frame);

  // GMapping prints "the odometry has a big jump here" when the odometry moved more than 20 m
  // between two filter updates, and goes on, wherever the bad value leads (a sample at 1e6 m grows
  // every particle's map to match and runs out of memory). 20 m between two scans is no motion a
  // robot makes, so here the step is dropped instead.
  static constexpr double kOdometryJumpLimit = 20.0;
  // What a front end tells its user of StepOutcome::odometry_jump.
  static std::string OdometryJumpWarning(double metres, double stamp);

  const ParticleFilter& filter() const { return filter_; }
  std::uint64_t frames() const { return odometry_.size(); }

  // One pose per frame, from the best particle's trajectory: its corrected pose on processed
  // frames, and between them what options.trajectory.between_updates says (by default the last
  // corrected pose composed with the odometry increment). The processed frames' poses are the same
  // in every mode; the other modes look at later processed scans, so they suit offline output.
  std::vector<StampedFramePose> BestTrajectory() const;

  // The map as slam_gmapping publishes it: the processed scans registered along the best
  // trajectory with free space traced along every beam.
  grid::OccupancyGrid BuildMap() const;

 private:
  // Processed scans on each side of a frame's last update that make up the map it is matched
  // against in BetweenUpdates::kMatched (about five metres of travel at the default linearUpdate).
  static constexpr std::size_t kMatchWindow = 5;

  void SpreadCorrections(const std::vector<TrajectoryPoint>& corrected,
                         std::vector<StampedFramePose>& poses) const;
  void MatchBetweenUpdates(const std::vector<TrajectoryPoint>& corrected,
                           std::vector<StampedFramePose>& poses) const;

  // The input odometry re-anchored after jumps (see Add), and the step dropped as a jump or 0.
  struct Reanchoring {
    geometry::Pose2 pose;
    double jump = 0.0;
  };
  Reanchoring Reanchor(const geometry::Pose2& raw);

  ParticleFilter filter_;
  std::optional<LaserOdometry> laser_odometry_;  // when options.laser_odometry.enabled
  std::optional<geometry::Pose2> last_raw_odometry_;
  geometry::Pose2 odometry_offset_;  // identity until the first jump
  std::optional<geometry::Pose2> last_reanchored_;  // the previous frame's re-anchored odometry
  std::vector<double> stamps_;
  // The odometry the filter took: the input's (re-anchored), or the laser odometry's.
  std::vector<geometry::Pose2> odometry_;
  std::vector<geometry::LaserScan> processed_scans_;  // in processing order
  std::vector<std::uint64_t> processed_frames_;
  // Every frame's scan, kept only for BetweenUpdates::kMatched (empty entries for processed frames,
  // whose scans are in processed_scans_).
  std::vector<geometry::LaserScan> between_scans_;
};

}  // namespace dgmap::filter
