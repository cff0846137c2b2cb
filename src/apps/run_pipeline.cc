#include "apps/run_pipeline.h"

#include <malloc.h>
#include <sys/resource.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <fstream>

#include <nlohmann/json.hpp>

#include "apps/backend_factory.h"
#include "apps/realtime_replay.h"
#include "apps/stop_signals.h"
#include "eval/metric.h"
#include "eval/trajectory_io.h"
#include "filter/slam_session.h"
#include "grid/patch_pool.h"
#include "io/carmen_writer.h"
#include "io/map_writer.h"
#include "io/packed_ranges.h"

#ifndef DGMAP_VERSION
#define DGMAP_VERSION "unknown"
#endif

namespace dgmap::apps {
namespace {

constexpr const char* kRealtimeNotice =
    "real-time replay: which scans the filter had time for depends on how fast this machine "
    "was during the run, so this result is not reproducible bit for bit (without drops it equals "
    "the offline run's)";

double PeakMemoryMegabytes() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<double>(usage.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB on Linux
}

double Seconds(std::chrono::steady_clock::duration d) { return std::chrono::duration<double>(d).count(); }

void WriteJson(const std::filesystem::path& path, const nlohmann::json& json) {
  const std::filesystem::path temporary = path.string() + ".tmp";
  {
    std::ofstream out(temporary);
    out << json.dump(2) << '\n';
    if (!out) throw std::runtime_error(path.string() + ": cannot write");
  }
  std::filesystem::rename(temporary, path);
}

}  // namespace

RunSummary RunSlam(const RunRequest& request) {
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  if (request.realtime_rate &&
      !(*request.realtime_rate > 0.0 && std::isfinite(*request.realtime_rate)))
    throw config::ParameterError("--realtime: the rate must be a positive number, got " +
                                 std::to_string(*request.realtime_rate));
  io::ReadReport report;
  io::LogReadOptions read = request.read;
  if (request.parameters.node.keep_scan_angles && !read.bag.layout)
    read.bag.layout = io::BeamLayoutOverride{io::BeamLayoutOverride::Kind::kRecorded, 0.0};
  io::Log log = io::ReadLog(request.log, read, &report);
  if (request.max_scans && log.frames.size() > *request.max_scans) {
    log.frames.resize(*request.max_scans);
    if (!log.logged_poses.empty()) log.logged_poses.resize(*request.max_scans);
  }
  // The ranges wait packed (Intel: 2.7 instead of 9.8 MB at the particle maps' peak); each frame
  // gets its own back while the session takes it, and all of them after the run (the corrected log
  // and the matching against the final map read them).
  const io::PackedRanges packed_ranges(log.frames);
  const auto frame_at = [&log, &packed_ranges](std::size_t i) {
    geometry::SensorFrame frame = log.frames[i];
    packed_ranges.Unpack(i, frame.scan);
    return frame;
  };
  const auto read_done = Clock::now();
  std::vector<eval::Relation> relations;
  if (!request.relations.empty()) relations = eval::ReadRelations(request.relations);

  std::filesystem::create_directories(request.out);
  BackendHandle backend = MakeBackend(request.parameters, request.spawn_workers);
  // The log index of every frame the session took, or kNoScan for a frame whose scan was dropped:
  // the session matches the frames between updates against the final map from the log's scans
  // (matched_final_map) instead of keeping a copy of them.
  constexpr std::size_t kNoScan = static_cast<std::size_t>(-1);
  std::vector<std::size_t> frame_scans;
  filter::SlamSession session(
      request.parameters.slam, *backend.backend,
      [&log, &frame_scans](std::uint64_t frame) -> const geometry::LaserScan* {
        if (frame >= frame_scans.size() || frame_scans[frame] == kNoScan) return nullptr;
        return &log.frames[frame_scans[frame]].scan;
      });

  RunSummary summary;
  summary.warnings = report.warnings;
  summary.scans_read = log.frames.size();
  std::vector<double> step_ms;
  std::vector<double> processed_stamps;  // of the scans that updated the filter
  std::uint64_t resamplings = 0, evaluations = 0;
  nlohmann::json odometry_jumps = nlohmann::json::array();
  std::uint64_t implausible_ranges = 0;
  nlohmann::json heading_check_fired;  // null, or the scan and stamp where the check fired
  double log_likelihood_sum = 0.0;  // over the matched scans' mean_log_likelihood
  std::uint64_t matched_scans = 0;
  double slam_seconds = 0.0;
  // --realtime: per processed scan its arrival-to-done time; the dropped scans as stamp ranges.
  std::vector<double> latency_ms;
  nlohmann::json dropped_ranges = nlohmann::json::array();
  std::uint64_t updates_delayed = 0;
  bool update_waiting = false;  // a dropped scan was due for an update that has not happened yet
  Progress progress(request.progress, log.frames.size());
  // One frame, offline or in real time; `scan_dropped`: only its odometry reaches the filter.
  const auto step = [&](std::size_t i, bool scan_dropped) {
    const geometry::SensorFrame& frame = log.frames[i];  // without its ranges
    const auto step_start = Clock::now();
    const filter::StepOutcome outcome =
        scan_dropped ? session.AddOdometry(frame.scan.stamp, frame.odometry) : session.Add(frame_at(i));
    frame_scans.push_back(scan_dropped ? kNoScan : i);
    const double seconds = Seconds(Clock::now() - step_start);
    slam_seconds += seconds;
    if (outcome.odometry_jump > 0.0) {
      odometry_jumps.push_back(
          {{"scan", i}, {"stamp", frame.scan.stamp}, {"metres", outcome.odometry_jump}});
      summary.warnings.push_back(
          "scan " + std::to_string(i) + ": " +
          filter::SlamSession::OdometryJumpWarning(outcome.odometry_jump, frame.scan.stamp));
    }
    implausible_ranges += outcome.implausible_ranges;
    if (outcome.heading_check_fired) {
      heading_check_fired = {{"scan", i}, {"stamp", frame.scan.stamp}};
      summary.warnings.push_back(
          "scan " + std::to_string(i) +
          ": the wheel odometry's heading disagrees with the scans beyond its noise "
          "model (odometry_heading_check); the filter takes the laser odometry from here on");
    }
    if (scan_dropped) {
      if (!dropped_ranges.empty() && dropped_ranges.back()[2].get<std::size_t>() + 1 == i) {
        dropped_ranges.back()[1] = frame.scan.stamp;
        dropped_ranges.back()[2] = i;
      } else {
        dropped_ranges.push_back({frame.scan.stamp, frame.scan.stamp, i});
      }
      if (outcome.update_due && !update_waiting) ++updates_delayed;
      update_waiting = update_waiting || outcome.update_due;
    }
    if (outcome.processed) {
      update_waiting = false;
      step_ms.push_back(1000.0 * seconds);
      processed_stamps.push_back(frame.scan.stamp);
      resamplings += outcome.resampled ? 1 : 0;
      evaluations += static_cast<std::uint64_t>(outcome.score_evaluations);
      if (session.filter().processed_scans() > 1) {  // the first scan is only registered
        log_likelihood_sum += outcome.mean_log_likelihood;
        ++matched_scans;
      }
    }
    progress.Update(i + 1, session.filter().processed_scans());
    return outcome.processed;
  };
  std::optional<RealtimeReport> realtime;
  {
    // Ctrl-C / SIGTERM: stop after this scan and write what was computed, within 1 s.
    const StopSignals stop_signals("dgmap run");
    const std::atomic<bool>& stop_requested = StopSignals::flag();
    if (request.realtime_rate) {
      std::vector<double> stamps;
      stamps.reserve(log.frames.size());
      for (const geometry::SensorFrame& frame : log.frames) stamps.push_back(frame.scan.stamp);
      const RealtimeOptions options{
          *request.realtime_rate,
          static_cast<std::size_t>(request.parameters.node.scan_queue_size)};
      realtime = ReplayInRealTime(
          stamps, options,
          [&](std::size_t i, bool scan_dropped, ReplayClock::time_point arrival) {
            if (step(i, scan_dropped))
              latency_ms.push_back(
                  1000.0 * std::chrono::duration<double>(ReplayClock::now() - arrival).count());
          },
          stop_requested);
      summary.scans_dropped = realtime->scans_dropped;
    } else {
      // The front end (laser odometry, the heading check) runs ahead of the filter on the
      // matching threads (SlamSession::Announce); the announcing counts as SLAM time.
      const auto announce = [&](std::size_t i) {
        if (i >= log.frames.size()) return;
        const auto start = Clock::now();
        session.Announce(frame_at(i));
        slam_seconds += Seconds(Clock::now() - start);
      };
      for (std::size_t i = 0; i < filter::SlamSession::kAnnounceAhead; ++i) announce(i);
      for (std::size_t i = 0; i < log.frames.size() && !stop_requested; ++i) {
        announce(i + filter::SlamSession::kAnnounceAhead);
        step(i, false);
      }
    }
    const std::uint64_t accounted =
        session.frames() + (realtime ? realtime->odometry_forgotten : 0);
    summary.interrupted = stop_requested && accounted < log.frames.size();
    progress.Finish(session.frames(), session.filter().processed_scans());
  }
  summary.scans_processed = session.filter().processed_scans();
  summary.slam_seconds = slam_seconds;
  const auto slam_done = Clock::now();
  const double peak_memory_slam = PeakMemoryMegabytes();
  // The particle maps are done with: freed, with the pool's idle blocks and the allocator's free
  // pages given back to the system, so that the outputs below (the trajectory, the map and its
  // image, large allocations of their own) do not raise the peak (Intel, N = 30, by 2.2 MiB).
  backend.backend->ReleaseMaps();
  grid::ReleaseIdlePatchBlocks();
  malloc_trim(0);
  for (std::size_t i = 0; i < log.frames.size(); ++i) packed_ranges.Unpack(i, log.frames[i].scan);

  // Outputs: the trajectory first (cheapest and most valuable), then the map, the log, the stats.
  // BestTrajectory matches the frames between updates against the final map (matched_final_map):
  // SLAM work done after the filter, reported apart as trajectory_seconds (part of write_seconds).
  std::vector<io::StampedPose> trajectory;
  const auto trajectory_start = Clock::now();
  for (const filter::StampedFramePose& pose : session.BestTrajectory()) trajectory.push_back({pose.stamp, pose.pose});
  const double trajectory_seconds = Seconds(Clock::now() - trajectory_start);
  eval::WriteTum(request.out / "trajectory.tum", trajectory);
  io::MapWriteOptions map_options;
  map_options.occ_thresh = request.parameters.node.occ_thresh;
  if (implausible_ranges > 0) {
    summary.warnings.push_back(
        std::to_string(implausible_ranges) + " readings beyond " +
        std::to_string(static_cast<int>(geometry::kMaxPlausibleRange)) +
        " m (below the log's range_max) were taken as no return: no laser measures that far");
  }
  const grid::OccupancyGrid map = session.BuildMap();
  if (map.dropped_writes() > 0) {
    summary.warnings.push_back(
        std::to_string(map.dropped_writes()) +
        " map cells were left out: they lie beyond the largest map a grid holds (2^18 "
        "patches of 32 × 32 cells, 819 m square at 5 cm): readings far from the rest of "
        "the map, or a map that needs a larger delta");
  }
  io::WriteMapFiles(map, request.out / "map", map_options);
  // Frames without a corrected pose (after an interruption) are left out of the corrected log.
  io::WriteCorrectedCarmenLog(request.out / "corrected.clf", log, trajectory);
  const auto write_done = Clock::now();

  nlohmann::json stats;
  stats["version"] = DGMAP_VERSION;
  stats["input"] = request.log.string();
  stats["seed"] = request.parameters.slam.filter.seed;
  stats["particles"] = request.parameters.slam.filter.particles;
  stats["mode"] = config::ModeName(request.parameters.distributed.mode);
  stats["scans_read"] = summary.scans_read;
  stats["scans_processed"] = summary.scans_processed;
  stats["interrupted"] = summary.interrupted;
  stats["resamplings"] = resamplings;
  stats["score_evaluations"] = evaluations;
  // Where the wheel odometry's heading was found off and the laser odometry took over, or null.
  stats["odometry_heading_check_fired"] = heading_check_fired;
  // Mean over the matched scans and their particles: higher when the scans fit the maps better, so
  // a user can compare beam layouts or mounts without ground truth (docs/ACCURACY-ANALYSIS.md).
  stats["mean_log_likelihood"] =
      matched_scans > 0 ? log_likelihood_sum / static_cast<double>(matched_scans) : 0.0;
  stats["time"] = {{"read_seconds", Seconds(read_done - start)},
                   {"slam_seconds", slam_seconds},
                   {"write_seconds", Seconds(write_done - slam_done)},
                   {"trajectory_seconds", trajectory_seconds},
                   {"total_seconds", Seconds(write_done - start)},
                   {"ms_per_processed_scan", step_ms.empty() ? 0.0 : 1000.0 * slam_seconds / static_cast<double>(step_ms.size())}};
  stats["processed_scan_ms"] = step_ms;
  stats["processed_scan_stamps"] = processed_stamps;
  stats["peak_memory_mb"] = PeakMemoryMegabytes();
  stats["peak_memory_mb_after_slam"] = peak_memory_slam;
  stats["parameters"] = config::ToJson(request.parameters);
  stats["reader"] = {{"skipped", report.skipped}, {"odometry_clamped", report.odometry_clamped},
                     {"reordered", report.reordered}, {"notes", report.notes}};
  stats["odometry_jumps"] = odometry_jumps;
  stats["map_cells_dropped"] = map.dropped_writes();
  stats["implausible_ranges"] = implausible_ranges;
  stats["warnings"] = summary.warnings;
  // A real-time run's result depends on how fast this machine was at the time.
  stats["timing_dependent"] = realtime.has_value();
  if (realtime) {
    for (nlohmann::json& range : dropped_ranges) range.erase(2);  // the frame index was for joining
    stats["realtime"] = {
        {"notice", kRealtimeNotice},
        {"rate", *request.realtime_rate},
        {"queue_capacity", request.parameters.node.scan_queue_size},
        {"scans_dropped", realtime->scans_dropped},
        {"updates_delayed", updates_delayed},
        {"odometry_forgotten", realtime->odometry_forgotten},
        {"queue_high_water", realtime->queue_high_water},
        {"replay_seconds", realtime->replay_seconds},
        {"log_seconds",
         log.frames.empty() ? 0.0 : log.frames.back().scan.stamp - log.frames.front().scan.stamp},
        {"arrival_to_done_ms", latency_ms},
        {"dropped_stamp_ranges", dropped_ranges}};
  }
  if (backend.accounting) stats["distributed"] = backend.accounting();
  if (!relations.empty()) {
    const eval::Report evaluation = eval::Evaluate(trajectory, relations, {}, log.odometry);
    stats["evaluation"] = eval::ToJson(evaluation);
    stats["evaluation"]["relations_file"] = request.relations.string();
  }
  WriteJson(request.out / "stats.json", stats);
  return summary;
}

}  // namespace dgmap::apps
