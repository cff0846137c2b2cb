// `dgmap simulate`: drives a simulated robot through a world and writes a log with exact ground
// truth (log.clf, ground_truth.tum, relations, world.svg, sim.json and optionally log.bag).

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <numbers>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "apps/command.h"
#include "sim/builtin_worlds.h"
#include "sim/output.h"
#include "sim/simulator.h"
#include "sim/world_files.h"

namespace dgmap::apps {
namespace {

constexpr double kDegree = std::numbers::pi / 180.0;

struct SimulateArguments {
  std::string world;
  std::filesystem::path out;
  std::filesystem::path waypoints;
  double resolution = 0.05;  // m per pixel of an occupancy image
  bool bag = false;
  std::string laser;  // empty: the world's own
  // Laser values that override the preset; applied only when given.
  double fov_degrees = 0.0;
  int beams = 0;
  double max_range = 0.0;
  double range_noise = 0.0;
  double miss_probability = 0.0;
  double rate = 0.0;
  std::vector<double> mount;  // x y yaw_degrees
  CLI::Option* fov_option = nullptr;
  CLI::Option* beams_option = nullptr;
  CLI::Option* max_range_option = nullptr;
  CLI::Option* range_noise_option = nullptr;
  CLI::Option* miss_option = nullptr;
  CLI::Option* rate_option = nullptr;
  // The odometry: a preset, then the values given on the command line.
  std::string odometry;  // empty: the world's
  sim::OdometryOptions odometry_values;
  std::vector<std::pair<CLI::Option*, double sim::OdometryOptions::*>> odometry_options;
  // Everything else goes straight into the options, whose in-class values are the defaults.
  sim::SimulationOptions options;
};

sim::LaserOptions ChooseLaser(const SimulateArguments& arguments, const std::string& world_laser) {
  const std::string name = arguments.laser.empty() ? world_laser : arguments.laser;
  const bool layout_given =
      *arguments.fov_option || *arguments.beams_option || *arguments.max_range_option;
  sim::LaserOptions laser;
  if (name == "custom") {
    if (!*arguments.fov_option || !*arguments.beams_option || !*arguments.max_range_option) {
      throw CLI::ValidationError("--laser custom", "needs --fov, --beams and --max-range");
    }
    laser = sim::CustomLaser(arguments.fov_degrees * kDegree, arguments.beams, arguments.max_range);
  } else {
    if (layout_given) {
      throw CLI::ValidationError("--fov/--beams/--max-range",
                                 "only with --laser custom (the " + name + " preset fixes them)");
    }
    laser = sim::LaserPreset(name);
  }
  if (*arguments.range_noise_option) laser.range_noise = arguments.range_noise;
  if (*arguments.miss_option) laser.miss_probability = arguments.miss_probability;
  if (*arguments.rate_option) laser.rate = arguments.rate;
  if (!arguments.mount.empty()) {
    laser.mount = {arguments.mount[0], arguments.mount[1], arguments.mount[2] * kDegree};
  }
  return laser;
}

void RunSimulate(SimulateArguments& arguments) {
  const auto started = std::chrono::steady_clock::now();
  nlohmann::json record = {{"command", "simulate"}};

  // 1. The world and its tour: built in, or from the user's files.
  std::unique_ptr<sim::World> world;
  std::vector<geometry::Point2> tour;
  std::string world_laser = sim::LaserOptions{}.model;
  std::string world_odometry = "default";
  if (const auto builtin = sim::FindBuiltinWorld(arguments.world)) {
    world = std::make_unique<sim::SegmentWorld>(builtin->walls);
    tour = builtin->tour;
    world_laser = builtin->laser;
    world_odometry = builtin->odometry;
    record["world"] = builtin->name;
  } else {
    if (!std::filesystem::exists(arguments.world)) {
      throw std::invalid_argument("--world '" + arguments.world +
                                  "' is neither a built-in world (arena, office, corridor) nor a file");
    }
    world = sim::ReadWorldFile(arguments.world, arguments.resolution);
    record["world"] = std::filesystem::path(arguments.world).filename().string();
    record["world_file"] = arguments.world;
    record["resolution"] = arguments.resolution;
  }
  if (!arguments.waypoints.empty()) {
    tour = sim::ReadWaypoints(arguments.waypoints);
    record["waypoints"] = arguments.waypoints.string();
  } else if (tour.empty()) {
    throw std::invalid_argument("--world " + arguments.world +
                                " has no built-in tour: give one with --waypoints FILE");
  }

  // 2. The sensors, then the run.
  sim::SimulationOptions& options = arguments.options;
  options.laser = ChooseLaser(arguments, world_laser);
  options.odometry = sim::OdometryPreset(arguments.odometry.empty() ? world_odometry : arguments.odometry);
  for (const auto& [option, member] : arguments.odometry_options) {
    if (*option) options.odometry.*member = arguments.odometry_values.*member;
  }
  record["options"] = sim::ToJson(options);
  const sim::SimulationResult result = sim::Simulate(*world, tour, options);

  // 3. The files.
  sim::WriteSimulation(arguments.out, result, *world, record, arguments.bag);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  std::printf(
      "simulate: %s with %s: %zu scans over %.1f s, %.1f m driven, %zu relations (%zu revisits) "
      "-> %s (%.2f s)\n",
      record["world"].get<std::string>().c_str(), options.laser.model.c_str(),
      result.log.frames.size(), result.duration, result.travelled, result.relations.size(),
      result.revisit_relations, arguments.out.string().c_str(), seconds);
}

void SetUpSimulate(CLI::App& program) {
  auto arguments = std::make_shared<SimulateArguments>();
  SimulateArguments& a = *arguments;
  sim::SimulationOptions& o = a.options;
  CLI::App* command = program.add_subcommand(
      "simulate",
      "Simulate a robot run in a world: CARMEN log (and bag), exact ground truth, relations");
  command
      ->add_option("--world", a.world,
                   "Built-in world (arena, office, corridor), polygon file or PNG/PGM image")
      ->required();
  command->add_option("--out", a.out, "Output directory")->required();
  command->add_option("--seed", o.seed, "Seed of every random number")->capture_default_str();
  command->add_option("--waypoints", a.waypoints, "Tour as \"x y\" lines (default: the world's)")
      ->check(CLI::ExistingFile);
  command->add_option("--resolution", a.resolution, "Metres per pixel of an occupancy image")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  command
      ->add_option("--duration", o.duration,
                   "Stop after this many simulated seconds (0: end of tour)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  command->add_option("--laps", o.laps, "Drive the (closed) tour this many times")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  command->add_option("--step", o.step, "Simulation step, seconds")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  command->add_flag("--bag", a.bag, "Also write log.bag (ROS 1)");

  command
      ->add_option("--laser", a.laser,
                   "lms200, lms360, urg04lx or custom (default: arena urg04lx, corridor lms360, "
                   "office and files lms200)")
      ->check(CLI::IsMember({"lms200", "lms360", "urg04lx", "custom"}));
  a.fov_option = command->add_option("--fov", a.fov_degrees, "Custom laser field of view, degrees")
                     ->check(CLI::Range(0.0, 360.0));
  a.beams_option = command->add_option("--beams", a.beams, "Custom laser beam count")
                       ->check(CLI::Range(2, 100000));
  a.max_range_option =
      command->add_option("--max-range", a.max_range, "Custom laser maximum range, m")
          ->check(CLI::PositiveNumber);
  a.range_noise_option = command->add_option("--range-noise", a.range_noise, "Range noise sigma, m")
                             ->check(CLI::NonNegativeNumber);
  a.miss_option = command
                      ->add_option("--miss-probability", a.miss_probability,
                                   "Probability that a beam returns nothing")
                      ->check(CLI::Range(0.0, 1.0));
  a.rate_option =
      command->add_option("--rate", a.rate, "Laser scans per second (default: the laser's)")
          ->check(CLI::PositiveNumber);
  command->add_option("--laser-mount", a.mount, "Laser in the robot frame: x y yaw_degrees")
      ->expected(3);

  sim::ControllerOptions& c = o.controller;
  command->add_option("--max-speed", c.max_speed, "m/s")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  command->add_option("--max-turn-rate", c.max_turn_rate, "rad/s")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  command->add_option("--max-acceleration", c.max_acceleration, "m/s^2")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  command->add_option("--max-angular-acceleration", c.max_angular_acceleration, "rad/s^2")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);

  command
      ->add_option("--odometry", a.odometry,
                   "Odometry preset: default or heading-drift (default: the world's; corridor "
                   "heading-drift, the others default); the options below override its values")
      ->check(CLI::IsMember({"default", "heading-drift"}));
  sim::OdometryOptions& d = a.odometry_values;
  const auto given = [&a](CLI::Option* option, double sim::OdometryOptions::*member) {
    a.odometry_options.push_back({option, member});
    return option;
  };
  given(command->add_option("--odometry-rate", d.rate, "Odometry messages per second"),
        &sim::OdometryOptions::rate)
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  given(command->add_option("--translation-scale-error", d.translation_scale_error, "Odometry distance scale error (0.01: reports 1% too much)"),
        &sim::OdometryOptions::translation_scale_error)
      ->capture_default_str();
  given(command->add_option("--rotation-scale-error", d.rotation_scale_error, "Odometry turn scale error"),
        &sim::OdometryOptions::rotation_scale_error)
      ->capture_default_str();
  given(command->add_option("--heading-bias", d.heading_bias, "Odometry heading drift, rad per metre driven"),
        &sim::OdometryOptions::heading_bias)
      ->capture_default_str();
  given(command->add_option("--translation-noise", d.translation_noise, "Odometry distance noise, m/sqrt(m)"),
        &sim::OdometryOptions::translation_noise)
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  given(command->add_option("--lateral-noise", d.lateral_noise, "Odometry sideways noise, m/sqrt(m)"),
        &sim::OdometryOptions::lateral_noise)
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  given(command->add_option("--rotation-noise", d.rotation_noise, "Odometry turn noise, rad/sqrt(rad)"),
        &sim::OdometryOptions::rotation_noise)
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  given(command->add_option("--rotation-noise-per-metre", d.rotation_noise_per_metre, "Odometry heading noise from driving, rad/sqrt(m)"),
        &sim::OdometryOptions::rotation_noise_per_metre)
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);

  sim::RelationOptions& r = o.relations;
  command->add_option("--relation-spacing", r.spacing, "Metres of travel between short relations")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  command
      ->add_option("--revisit-spacing", r.revisit_spacing,
                   "Metres of travel between revisit relations")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);

  command->callback([arguments]() { RunSimulate(*arguments); });
}

}  // namespace

static CommandRegistration registration{"simulate", SetUpSimulate};

}  // namespace dgmap::apps
