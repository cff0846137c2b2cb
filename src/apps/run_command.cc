// `dgmap run LOG --out DIR`: SLAM over a CARMEN log or a ROS bag, writing the map, the trajectory,
// the corrected log and stats.json.

#include <sys/resource.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <numbers>
#include <optional>

#include "apps/command.h"
#include "apps/progress.h"
#include "apps/run_pipeline.h"
#include "io/beam_layout.h"

namespace dgmap::apps {
namespace {

struct RunArguments {
  std::string log;
  std::string out;
  std::string config;
  std::optional<int> particles;
  std::optional<std::uint64_t> seed;
  std::vector<std::string> settings;  // name=value
  std::string relations;
  std::optional<std::uint64_t> max_scans;
  std::string mode;
  std::string workers;
  std::optional<int> local_workers;
  std::optional<int> heartbeat_ms;
  std::optional<int> spawn_workers;
  std::string split;
  std::string secret_key;
  bool insecure = false;
  std::optional<double> carmen_fov_degrees;
  std::string beam_layout;
  std::string odom_at_scan;
  std::optional<double> realtime_rate;
  io::LogReadOptions read;
  bool quiet = false;
};

void Setup(CLI::App& program) {
  auto arguments = std::make_shared<RunArguments>();
  CLI::App* run = program.add_subcommand("run", "SLAM over a CARMEN log (.clf/.log/.gz) or a ROS 1 bag");
  run->add_option("log", arguments->log, "input log")->required()->check(CLI::ExistingFile);
  run->add_option("--out", arguments->out, "output directory (created)")->required();
  run->add_option("--config", arguments->config, "YAML file of slam_gmapping parameters")->check(CLI::ExistingFile);
  run->add_option("--particles", arguments->particles, "number of particles (default 30)");
  run->add_option("--seed", arguments->seed, "random seed (default 0)");
  run->add_option("--set", arguments->settings, "NAME=VALUE: any parameter by its slam_gmapping name");
  run->add_option("--relations", arguments->relations, "ground-truth relations: evaluate into stats.json")
      ->check(CLI::ExistingFile);
  run->add_option("--max-scans", arguments->max_scans, "stop after this many scans of the log");
  run->add_option("--mode", arguments->mode,
                  "threads (default: one matching thread per core) | classical (one thread) | stateless | stateful");
  run->add_option("--workers", arguments->workers,
                  "comma-separated workers, each ENDPOINT@FILE: tcp://HOST:PORT and the worker's "
                  "public key file (dgmap keygen); ENDPOINT alone with --insecure");
  run->add_option("--secret-key", arguments->secret_key,
                  "this robot's key file (NAME.key from dgmap keygen NAME) for the links to workers");
  run->add_flag("--insecure", arguments->insecure,
                "plaintext links without authentication (a trusted network only)");
  run->add_option("--local-workers", arguments->local_workers, "matching threads on this computer");
  run->add_option("--heartbeat-ms", arguments->heartbeat_ms,
                  "ping a worker sent nothing this long (default 1000 ms; 0: never)");
  run->add_option("--spawn-workers", arguments->spawn_workers, "start K worker processes on loopback");
  run->add_option("--split", arguments->split, "stateful: auto or counts per worker, e.g. 10,10,10");
  run->add_option("--scan-topic", arguments->read.bag.scan_topic, "bag: LaserScan topic");
  run->add_option("--odom-topic", arguments->read.bag.odom_topic, "bag: Odometry topic");
  run->add_flag("--odom-from-tf", arguments->read.bag.use_tf, "bag: odometry from /tf odom → base_link");
  run->add_option("--base-frame", arguments->read.bag.base_frame, "bag: robot frame");
  run->add_option("--odom-frame", arguments->read.bag.odom_frame, "bag: odometry frame");
  run->add_option("--carmen-range-max", arguments->read.carmen.range_max, "CARMEN FLASER max range (m)");
  run->add_option("--carmen-fov", arguments->carmen_fov_degrees,
                  "CARMEN FLASER field of view in degrees when the log has no PARAM line for it "
                  "(default: a 180° scanner's beams, by their count)")
      ->check(CLI::Range(1.0, 360.0));
  run->add_option("--beam-layout", arguments->beam_layout,
                  "replace every scan's beam layout (a bag's LaserScan angles, a PARAM line): "
                  "half-circle (a 180° scanner's beams by their count: odd n from -90° to +90°, "
                  "even n centred at 180°/n), a field of view in degrees, both ends included, or "
                  "recorded (the log's own angles; without the option a bag whose scans have an "
                  "even n over exactly 180°, a converter's guess, gets half-circle, with a warning)")
      ->check([](const std::string& value) {
        return io::ParseBeamLayout(value) ? std::string()
                                          : "expected half-circle, recorded or degrees in (0, 360], not '" + value + "'";
      });
  run->add_option("--odom-at-scan", arguments->odom_at_scan,
                  "odometry of a scan: interpolated (default) at its stamp, or the previous sample "
                  "(for logs whose stamps come in bursts; CARMEN: from the ODOM lines)")
      ->check(CLI::IsMember({"interpolated", "previous"}));
  run->add_option("--realtime", arguments->realtime_rate,
                  "replay the log at its stamps, RATE times faster (default 1), as a sensor would: "
                  "scans arriving while the filter is busy wait in a queue of scan_queue_size, the "
                  "oldest is dropped when it is full (the result then depends on timing)")
      ->expected(0, 1)
      ->default_str("1");
  run->add_flag("--quiet", arguments->quiet, "no progress output");
  run->callback([arguments] {
    RunRequest request;
    request.log = arguments->log;
    request.out = arguments->out;
    request.read = arguments->read;
    if (arguments->carmen_fov_degrees)
      request.read.carmen.fov = *arguments->carmen_fov_degrees * std::numbers::pi / 180.0;
    if (!arguments->beam_layout.empty()) {
      request.read.carmen.layout = request.read.bag.layout = io::ParseBeamLayout(arguments->beam_layout);
    }
    if (arguments->odom_at_scan == "previous") {
      request.read.bag.odometry_at_scan = io::OdometryAtScan::kPrevious;
      request.read.carmen.odometry_at_scan = io::OdometryAtScan::kPrevious;
    }
    request.relations = arguments->relations;
    request.max_scans = arguments->max_scans;
    request.spawn_workers = arguments->spawn_workers.value_or(0);
    request.realtime_rate = arguments->realtime_rate;
    config::Parameters& p = request.parameters;
    if (!arguments->config.empty()) config::ApplyYamlFile(p, arguments->config);
    for (const std::string& setting : arguments->settings) {
      const auto equals = setting.find('=');
      if (equals == std::string::npos) throw config::ParameterError("--set " + setting + ": expected NAME=VALUE");
      config::SetParameter(p, setting.substr(0, equals), setting.substr(equals + 1), "--set");
    }
    if (arguments->particles) config::SetParameter(p, "particles", std::to_string(*arguments->particles), "--particles");
    if (arguments->seed) config::SetParameter(p, "seed", std::to_string(*arguments->seed), "--seed");
    if (!arguments->mode.empty()) config::SetParameter(p, "mode", arguments->mode, "--mode");
    if (!arguments->workers.empty()) config::SetParameter(p, "workers", arguments->workers, "--workers");
    if (arguments->local_workers)
      config::SetParameter(p, "local_workers", std::to_string(*arguments->local_workers), "--local-workers");
    if (!arguments->split.empty()) config::SetParameter(p, "split", arguments->split, "--split");
    if (arguments->heartbeat_ms)
      config::SetParameter(p, "heartbeat_ms", std::to_string(*arguments->heartbeat_ms), "--heartbeat-ms");
    if (!arguments->secret_key.empty())
      config::SetParameter(p, "secret_key", arguments->secret_key, "--secret-key");
    if (arguments->insecure) config::SetParameter(p, "insecure", "true", "--insecure");
    request.progress = Progress::DetectStyle(stderr, arguments->quiet);
    const RunSummary summary = RunSlam(request);
    constexpr std::size_t kShownWarnings = 10;
    for (std::size_t i = 0; i < summary.warnings.size() && i < kShownWarnings; ++i)
      std::fprintf(stderr, "dgmap run: warning: %s\n", summary.warnings[i].c_str());
    if (summary.warnings.size() > kShownWarnings)
      std::fprintf(stderr, "dgmap run: warning: and %zu more (stats.json \"warnings\")\n",
                   summary.warnings.size() - kShownWarnings);
    if (!arguments->quiet) {
      std::fprintf(stderr, "dgmap run: %llu scans read, %llu processed in %.2f s of SLAM (%.1f ms per processed scan); outputs in %s\n",
                   static_cast<unsigned long long>(summary.scans_read),
                   static_cast<unsigned long long>(summary.scans_processed), summary.slam_seconds,
                   summary.scans_processed ? 1000.0 * summary.slam_seconds / static_cast<double>(summary.scans_processed) : 0.0,
                   arguments->out.c_str());
      if (request.realtime_rate)
        std::fprintf(
            stderr,
            "dgmap run: real time at %g×: %llu scans dropped (the result depends on timing)\n",
            *request.realtime_rate, static_cast<unsigned long long>(summary.scans_dropped));
    }
    if (summary.interrupted) throw std::runtime_error("interrupted: outputs hold the scans processed so far");
  });
}

const CommandRegistration registration{"run", Setup};

}  // namespace
}  // namespace dgmap::apps
