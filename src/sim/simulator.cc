#include "sim/simulator.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

namespace dgmap::sim {

namespace {

// Consecutive laps must join up: a closed tour ends where it starts.
constexpr double kClosedTourTolerance = 0.5;  // m

std::vector<geometry::Point2> RepeatTour(std::span<const geometry::Point2> tour, int laps) {
  if (tour.size() < 2) throw std::invalid_argument("a tour needs at least two waypoints");
  if (laps < 1) throw std::invalid_argument("laps must be at least 1");
  const bool closed = geometry::SquaredNorm(tour.front() - tour.back()) <=
                      kClosedTourTolerance * kClosedTourTolerance;
  if (laps > 1 && !closed) {
    throw std::invalid_argument(
        "only a closed tour (ending within 0.5 m of its start) can be driven " +
        std::to_string(laps) + " laps");
  }
  std::vector<geometry::Point2> points(tour.begin(), tour.end());
  for (int lap = 1; lap < laps; ++lap) points.insert(points.end(), tour.begin() + 1, tour.end());
  return points;
}

}  // namespace

SimulationResult Simulate(const World& world, std::span<const geometry::Point2> tour,
                          const SimulationOptions& options) {
  const double dt = options.step;
  if (!(dt > 0.0)) throw std::invalid_argument("simulation step must be positive");
  if (options.laser.rate * dt > 1.0 + 1e-9 || options.odometry.rate * dt > 1.0 + 1e-9) {
    throw std::invalid_argument(
        "laser and odometry rates must not exceed 1 / step = " + std::to_string(1.0 / dt) + " Hz");
  }
  if (options.duration < 0.0) throw std::invalid_argument("duration must not be negative");

  PathFollower follower(Path(RepeatTour(tour, options.laps)), options.controller);
  const LaserModel laser(options.laser, options.seed);
  const OdometryModel odometry(options.odometry, options.seed);

  // Sensors fire on the step nearest to their nominal time, so the true pose of every reading is
  // exact and the stamps jitter by at most half a step, as real ones do.
  const auto step_of = [dt](std::uint64_t n, double rate) {
    return static_cast<std::uint64_t>(std::llround(static_cast<double>(n) / rate / dt));
  };
  const std::uint64_t last_step =
      options.duration > 0.0 ? static_cast<std::uint64_t>(std::floor(options.duration / dt + 1e-9))
                             : std::numeric_limits<std::uint64_t>::max();
  // A robot that cannot follow its tour (a sharp bend it keeps missing) must not loop forever.
  const double patience = follower.path().length() / (0.1 * options.controller.max_speed) + 600.0;
  const auto step_limit = static_cast<std::uint64_t>(patience / dt);

  SimulationResult result;
  geometry::Pose2 truth = follower.path().StartPose();
  geometry::Pose2 odometry_pose;  // the odometry frame starts at the robot's start, as on a robot
  Velocity velocity;
  std::uint64_t scans = 0;
  std::uint64_t odometry_samples = 0;
  for (std::uint64_t step = 0;; ++step) {
    const double stamp = options.start_stamp + static_cast<double>(step) * dt;
    // 1. Record what the sensors see at this instant.
    if (step == step_of(scans, options.laser.rate)) {
      result.log.frames.push_back({laser.Measure(world, truth, stamp, scans), odometry_pose});
      result.log.logged_poses.push_back(odometry_pose);
      result.ground_truth.push_back({stamp, truth});
      ++scans;
    }
    if (step == step_of(odometry_samples, options.odometry.rate)) {
      result.log.odometry.push_back({stamp, odometry_pose});
      ++odometry_samples;
    }
    // 2. Stop when the duration is used up, or the tour is done and the robot stands still.
    if (step >= last_step ||
        (follower.arrived() && velocity.linear == 0.0 && velocity.angular == 0.0)) {
      result.duration = static_cast<double>(step) * dt;
      break;
    }
    if (step >= step_limit) {
      throw std::invalid_argument("the robot did not finish its tour within " +
                                  std::to_string(patience) + " s (is a bend too sharp?)");
    }
    // 3. Command, move exactly along the arc, and let the encoders measure the move.
    velocity = follower.Update(truth, velocity, dt);
    const geometry::Pose2 next = Advance(truth, velocity, dt);
    odometry_pose = geometry::Compose(
        odometry_pose, odometry.MeasureIncrement(geometry::Relative(truth, next), step));
    result.travelled += std::abs(velocity.linear) * dt;
    truth = next;
  }
  SelectedRelations relations = SelectRelations(result.ground_truth, options.relations);
  result.relations = std::move(relations.relations);
  result.revisit_relations = relations.revisits;
  return result;
}

nlohmann::json ToJson(const SimulationOptions& options) {
  const LaserOptions& laser = options.laser;
  const OdometryOptions& odometry = options.odometry;
  const ControllerOptions& controller = options.controller;
  const RelationOptions& relations = options.relations;
  return {
      {"seed", options.seed},
      {"step", options.step},
      {"duration", options.duration},
      {"laps", options.laps},
      {"start_stamp", options.start_stamp},
      {"controller",
       {{"max_speed", controller.max_speed},
        {"max_turn_rate", controller.max_turn_rate},
        {"max_acceleration", controller.max_acceleration},
        {"max_angular_acceleration", controller.max_angular_acceleration},
        {"lookahead", controller.lookahead},
        {"turn_in_place_angle", controller.turn_in_place_angle},
        {"goal_tolerance", controller.goal_tolerance}}},
      {"laser",
       {{"model", laser.model},
        {"angle_min", laser.angle_min},
        {"angle_increment", laser.angle_increment},
        {"beams", laser.beams},
        {"range_min", laser.range_min},
        {"range_max", laser.range_max},
        {"range_noise", laser.range_noise},
        {"range_resolution", laser.range_resolution},
        {"miss_probability", laser.miss_probability},
        {"rate", laser.rate},
        {"mount", {{"x", laser.mount.x}, {"y", laser.mount.y}, {"theta", laser.mount.theta}}}}},
      {"odometry",
       {{"translation_scale_error", odometry.translation_scale_error},
        {"rotation_scale_error", odometry.rotation_scale_error},
        {"heading_bias", odometry.heading_bias},
        {"translation_noise", odometry.translation_noise},
        {"lateral_noise", odometry.lateral_noise},
        {"rotation_noise", odometry.rotation_noise},
        {"rotation_noise_per_metre", odometry.rotation_noise_per_metre},
        {"rate", odometry.rate}}},
      {"relations",
       {{"spacing", relations.spacing},
        {"angular_spacing", relations.angular_spacing},
        {"revisit_max_distance", relations.revisit_max_distance},
        {"revisit_max_angle", relations.revisit_max_angle},
        {"revisit_min_travel", relations.revisit_min_travel},
        {"revisit_spacing", relations.revisit_spacing}}},
  };
}

}  // namespace dgmap::sim
