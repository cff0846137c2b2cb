#include "apps/realtime_replay.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <thread>

#include "realtime/scan_queue.h"

namespace dgmap::apps {
namespace {

struct Arrival {
  std::size_t frame = 0;
  ReplayClock::time_point time;
};

// The feeder's sleep is cut into slices so that a stop request is seen soon.
constexpr auto kStopCheck = std::chrono::milliseconds(50);

}  // namespace

RealtimeReport ReplayInRealTime(std::span<const double> stamps, const RealtimeOptions& options,
                                const ReplayConsumer& consume, const std::atomic<bool>& stop) {
  if (!(options.rate > 0.0) || !std::isfinite(options.rate))
    throw std::invalid_argument("--realtime: the rate must be a positive number, got " +
                                std::to_string(options.rate));
  RealtimeReport report;
  if (stamps.empty()) return report;
  // The frames are in memory already: a dropped scan needs nothing released.
  realtime::ScanQueue<Arrival> queue(options.queue_capacity);
  std::atomic<bool> feeder_stop{false};
  const ReplayClock::time_point start = ReplayClock::now();
  std::thread feeder([&] {
    double latest = stamps.front();
    for (std::size_t i = 0; i < stamps.size(); ++i) {
      latest = std::max(latest, stamps[i]);
      const auto due =
          start + std::chrono::duration_cast<ReplayClock::duration>(
                      std::chrono::duration<double>((latest - stamps.front()) / options.rate));
      for (auto now = ReplayClock::now(); now < due; now = ReplayClock::now()) {
        if (feeder_stop || stop) break;
        std::this_thread::sleep_for(std::min<ReplayClock::duration>(due - now, kStopCheck));
      }
      if (feeder_stop || stop) break;
      queue.Push({i, ReplayClock::now()});
    }
    queue.Close();
  });
  // Whatever happens in `consume`, the feeder is stopped and joined before we return.
  struct JoinFeeder {
    std::atomic<bool>& stop;
    std::thread& thread;
    ~JoinFeeder() {
      stop = true;
      thread.join();
    }
  } join_feeder{feeder_stop, feeder};
  while (!stop) {
    const std::optional<realtime::ScanQueue<Arrival>::Entry> entry = queue.Pop();
    if (!entry) break;
    consume(entry->item.frame, entry->scan_dropped, entry->item.time);
  }
  report.replay_seconds = std::chrono::duration<double>(ReplayClock::now() - start).count();
  report.scans_dropped = queue.dropped();
  report.odometry_forgotten = queue.forgotten();
  report.queue_high_water = queue.high_water();
  return report;
}

}  // namespace dgmap::apps
