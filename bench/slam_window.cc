// A window of a SLAM run, for profiling where in a log the cost per particle goes: runs `dgmap
// run`'s classical filter (default parameters) over a log and, under valgrind with
// --instr-atstart=no, instruments only the frames [--from, --to) and counts only [--collect, --to)
// (the frames in between warm the simulated caches). Natively it prints the CPU time and the map
// memory per window of --every frames.
//
//   slam_window LOG --particles N --seed S [--from A --collect B --to C] [--every F]
//   valgrind --tool=callgrind --instr-atstart=no --collect-atstart=no --cache-sim=yes
//            --LL=33554432,16,64 build/slam_window LOG --particles 90 --from 9000 --collect 9500
//            --to 11000

#include <time.h>

#include <charconv>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <string_view>
#include <unordered_set>

#include "config/parameters.h"
#include "filter/matching_backend.h"
#include "filter/slam_session.h"
#include "io/log_reader.h"

#if __has_include(<valgrind/callgrind.h>)
#include <valgrind/callgrind.h>
#else
#define CALLGRIND_START_INSTRUMENTATION
#define CALLGRIND_STOP_INSTRUMENTATION
#define CALLGRIND_TOGGLE_COLLECT
#endif

namespace {

double CpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

[[noreturn]] void Usage(const char* why) {
  std::fprintf(stderr,
               "slam_window: %s\nusage: slam_window LOG [--particles N] [--seed S] [--from A] "
               "[--collect B] [--to C] [--every F]\n",
               why);
  std::exit(2);
}

std::uint64_t Number(std::string_view text) {
  std::uint64_t value = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (error != std::errc{} || end != text.data() + text.size()) Usage("not a number");
  return value;
}

// What the particle maps hold: distinct patches over all maps, their mean per map, table entries.
struct MapCensus {
  std::size_t distinct = 0;
  double per_map = 0.0;
  double unshared_per_map = 0.0;
  double table_entries = 0.0;
};

MapCensus Census(dgmap::filter::MatchingBackend& backend, int particles) {
  std::unordered_set<const dgmap::grid::Patch*> seen;
  MapCensus census;
  for (int slot = 0; slot < particles; ++slot) {
    const dgmap::grid::OccupancyGrid& map = backend.Map(slot);
    for (int py = map.origin_y(); py < map.origin_y() + map.height(); ++py)
      for (int px = map.origin_x(); px < map.origin_x() + map.width(); ++px)
        if (const dgmap::grid::Patch* patch = map.FindPatch(px, py)) seen.insert(patch);
    census.per_map += map.allocated_patches();
    census.unshared_per_map += map.unshared_patches();
    census.table_entries += static_cast<double>(map.width()) * map.height();
  }
  census.distinct = seen.size();
  census.per_map /= particles;
  census.unshared_per_map /= particles;
  census.table_entries /= particles;
  return census;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) Usage("no log");
  const char* log_path = argv[1];
  std::uint64_t particles = 30, seed = 1, from = 0, collect = 0, to = ~std::uint64_t{0},
                every = 1000;
  for (int i = 2; i < argc; i += 2) {
    if (i + 1 >= argc) Usage("an option without a value");
    const std::string_view name = argv[i];
    const std::uint64_t value = Number(argv[i + 1]);
    if (name == "--particles")
      particles = value;
    else if (name == "--seed")
      seed = value;
    else if (name == "--from")
      from = value;
    else if (name == "--collect")
      collect = value;
    else if (name == "--to")
      to = value;
    else if (name == "--every")
      every = value;
    else
      Usage("unknown option");
  }
  if (collect < from) collect = from;
  if (every == 0) every = 1;

  dgmap::config::Parameters parameters;
  dgmap::config::SetParameter(parameters, "particles", std::to_string(particles), "--particles");
  dgmap::config::SetParameter(parameters, "seed", std::to_string(seed), "--seed");
  const dgmap::io::Log log = dgmap::io::ReadLog(log_path);
  dgmap::filter::InProcessBackend backend;
  dgmap::filter::SlamSession session(parameters.slam, backend);

  const std::uint64_t frames = std::min<std::uint64_t>(log.frames.size(), to);
  double window_start = CpuSeconds();
  std::uint64_t window_processed = 0, collected_processed = 0, collected_resamplings = 0;
  bool instrumenting = false, collecting = false;
  std::printf(
      "frames processed cpu_s ms_per_processed distinct_patches patches_per_map "
      "unshared_per_map table_entries\n");
  for (std::uint64_t i = 0; i < frames; ++i) {
    if (i == from && from > 0) {
      CALLGRIND_START_INSTRUMENTATION;
      instrumenting = true;
    }
    if (i == collect && (from > 0 || collect > 0)) {
      CALLGRIND_TOGGLE_COLLECT;
      collecting = true;
    }
    const dgmap::filter::StepOutcome outcome = session.Add(log.frames[i]);
    window_processed += outcome.processed ? 1 : 0;
    if (collecting) {
      collected_processed += outcome.processed ? 1 : 0;
      collected_resamplings += outcome.resampled ? 1 : 0;
    }
    if ((i + 1) % every == 0 || i + 1 == frames) {
      const double now = CpuSeconds();
      const MapCensus census = Census(backend, static_cast<int>(particles));
      std::printf(
          "%llu %llu %.3f %.2f %zu %.1f %.1f %.0f\n", static_cast<unsigned long long>(i + 1),
          static_cast<unsigned long long>(window_processed), now - window_start,
          window_processed ? 1000.0 * (now - window_start) / static_cast<double>(window_processed)
                           : 0.0,
          census.distinct, census.per_map, census.unshared_per_map, census.table_entries);
      std::fflush(stdout);
      window_processed = 0;
      window_start = CpuSeconds();
    }
  }
  if (collecting) CALLGRIND_TOGGLE_COLLECT;
  if (instrumenting) CALLGRIND_STOP_INSTRUMENTATION;
  std::printf(
      "collected: frames [%llu, %llu), %llu processed, %llu resamplings, N = %llu: "
      "particle-updates %llu\n",
      static_cast<unsigned long long>(collect), static_cast<unsigned long long>(frames),
      static_cast<unsigned long long>(collected_processed),
      static_cast<unsigned long long>(collected_resamplings),
      static_cast<unsigned long long>(particles),
      static_cast<unsigned long long>(collected_processed * particles));
  return 0;
}
