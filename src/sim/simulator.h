#pragma once
// One simulated run: the robot drives a tour through a world at a fixed simulation step while its
// laser and wheel encoders record, and the true pose is kept at every scan for the evaluation.
// Pure computation: no files (see output.h for what gets written).

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/relation.h"
#include "geometry/pose.h"
#include "io/log.h"
#include "sim/controller.h"
#include "sim/laser.h"
#include "sim/odometry.h"
#include "sim/relations.h"
#include "sim/world.h"

namespace dgmap::sim {

struct SimulationOptions {
  std::uint64_t seed = 1;
  double step = 0.01;     // s between control updates; scans and odometry fall on steps
  double duration = 0.0;  // s of simulated time at most; 0: until the tour ends
  int laps = 1;           // times the tour is driven (a closed tour only)
  // Stamp of the first step: a plausible Unix time, because ROS treats time 0 as "unset".
  double start_stamp = 1.0e9;
  ControllerOptions controller;
  LaserOptions laser;
  OdometryOptions odometry;
  RelationOptions relations;
};

struct SimulationResult {
  // What the robot recorded: every scan with the odometry pose at its stamp (also as the logged
  // pose, as a robot without a localiser logs it), and the odometry stream at its own rate.
  io::Log log;
  std::vector<io::StampedPose> ground_truth;  // the true pose at every scan stamp
  std::vector<eval::Relation> relations;
  std::size_t revisit_relations = 0;  // how many relations pair revisits of a place
  double travelled = 0.0;             // metres driven
  double duration = 0.0;              // seconds simulated
};

// Drives `tour` (waypoints, world frame) through `world`. Throws std::invalid_argument for bad
// options or a tour that cannot be driven (fewer than two points, laps of an open tour).
SimulationResult Simulate(const World& world, std::span<const geometry::Point2> tour,
                          const SimulationOptions& options);

// Every option, for the record a run leaves next to its outputs.
nlohmann::json ToJson(const SimulationOptions& options);

}  // namespace dgmap::sim
