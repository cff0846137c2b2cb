#pragma once
// The poses of the scans between two filter updates (ours; slam_gmapping has no trajectory output,
// only the map → odom transform of the last update). Pure functions of the odometry, the corrected
// poses at the updates and the scans, so they can run on any thread in any order.

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "filter/motion_model.h"
#include "geometry/laser_scan.h"
#include "geometry/pose.h"
#include "grid/occupancy_grid.h"
#include "matching/pose_gaussian.h"
#include "matching/scan_matcher.h"

namespace dgmap::filter {

// The frames first … last of the odometry, the updates at `first` (corrected pose `from`) and at
// `last` (`to`): every frame between them moves from "from ⊕ odometry" towards "to ⊖ odometry"
// by the share of the drift the motion model lets accumulate up to it (srr per metre, str per
// radian), so the correction is spread instead of a jump. Each pose comes with its covariance: a
// Brownian bridge of the motion model's noise tied down at both updates. Without `to` (the frames
// after the last update) the poses follow the odometry from `from`, with the noise accumulated
// since. Index 0 of the result is the frame `first`.
std::vector<matching::PoseGaussian> SpreadInterval(std::span<const geometry::Pose2> odometry,
                                                   const geometry::Pose2& from,
                                                   const geometry::Pose2* to,
                                                   const MotionModelOptions& motion);

// A map of the processed scans around an interval, registered at the corrected poses (endpoints
// only, like a particle map).
grid::OccupancyGrid LocalMap(std::span<const geometry::Pose2> poses,
                             std::span<const geometry::LaserScan* const> scans,
                             const matching::MatcherOptions& matcher,
                             const grid::GridOptions& grid);

// What matching one frame's scan against `local` from its spread pose found: the optimum and the
// information about it (zero when the match failed).
struct FrameMatch {
  geometry::Pose2 pose;
  matching::Matrix3 information{};
};
FrameMatch MatchBetweenUpdates(const grid::OccupancyGrid& local, const geometry::Pose2& spread,
                               const geometry::LaserScan& scan,
                               const matching::MatcherOptions& matcher);

// The poses of one interval that agree best, in the least-squares sense, with both the odometry
// increments between consecutive frames (covariance: the motion model's) and the matches (their
// information), the updates held fixed (the last frame is free when `open`). Linearised at the
// spread poses; the frames' poses move together where the odometry is precise and follow their
// matches where it is not, and along a direction no scan pins the odometry decides. Index 0 of
// `odometry`, `spread` and `matches` is the interval's first update.
//
// `timing` adds the odometry's timing error to the motion model's noise of every increment: a
// frame whose stamp is off by e seconds has its odometry off by the robot's velocity times e, so
// an increment between two frames by √2 · jitter · speed (and turn rate), in quadrature. With
// jitter 0 the motion model alone.
struct OdometryTiming {
  double jitter = 0.0;     // [s] the standard deviation of one stamp's error
  double speed = 0.0;      // [m/s] the robot's mean speed over the interval
  double turn_rate = 0.0;  // [rad/s] its mean turn rate over the interval
};
std::vector<geometry::Pose2> SmoothInterval(std::span<const geometry::Pose2> odometry,
                                            std::span<const matching::PoseGaussian> spread,
                                            std::span<const FrameMatch> matches, bool open,
                                            const MotionModelOptions& motion,
                                            const OdometryTiming& timing = {});

// The jitter of a stream's stamps, for a sensor that samples at a fixed rate: a gap between two
// stamps is the period plus the difference of two independent stamp errors, so the errors' spread
// is the gaps' spread over √2. Robust (1.4826 · the median absolute deviation of the gaps) against
// the long gaps of dropped samples; 0 for a regular stream and for fewer than three stamps.
double StampJitter(std::span<const double> stamps);

// The timing of the interval of frames with these stamps and odometry (mean speed and turn rate).
OdometryTiming IntervalTiming(std::span<const geometry::Pose2> odometry, std::span<const double> stamps,
                              double jitter);

}  // namespace dgmap::filter
