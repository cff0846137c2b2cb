#pragma once
// The whole `dgmap run` job as a function, so tests and benchmarks call what users run.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "apps/progress.h"
#include "config/parameters.h"
#include "io/log_reader.h"

namespace dgmap::apps {

struct RunRequest {
  std::filesystem::path log;
  std::filesystem::path out;
  config::Parameters parameters;
  io::LogReadOptions read;
  std::filesystem::path relations;         // empty: no evaluation
  std::optional<std::uint64_t> max_scans;  // stop after this many frames
  int spawn_workers = 0;
  // Replay the log in real time at this rate (× the log's speed); empty: offline, every scan.
  std::optional<double> realtime_rate;
  Progress::Style progress = Progress::Style::kQuiet;
};

struct RunSummary {
  std::uint64_t scans_read = 0;
  std::uint64_t scans_processed = 0;
  double slam_seconds = 0.0;
  bool interrupted = false;  // SIGINT/SIGTERM: outputs hold what was processed
  std::uint64_t scans_dropped = 0;  // --realtime: scans the filter had no time for
  // What the input made the run do that a user should hear of (odometry jumps, map writes beyond
  // the grid's extent), one line each; also in stats.json.
  std::vector<std::string> warnings;
};

// Reads the log, runs SLAM, writes into request.out: map.pgm, map.yaml, map.png, trajectory.tum,
// corrected.clf (the corrected CARMEN log) and stats.json. Throws on bad input or parameters
// before anything is written; a failure while writing leaves the files already written.
RunSummary RunSlam(const RunRequest& request);

}  // namespace dgmap::apps
