#pragma once
// `dgmap run --realtime`: the log's scans arrive at their stamps (RATE times faster), as from a
// sensor, while the filter works through them. What arrives while the filter is busy waits in the
// ROS node's bounded queue (realtime/scan_queue.h); what overflows loses its scan but not its
// odometry. Which scans are dropped depends on this machine's speed at the time, so a real-time
// run is not reproducible bit for bit; without drops it gives the offline run's bits.

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>

namespace dgmap::apps {

struct RealtimeOptions {
  double rate = 1.0;                 // stamps pass this many times faster than in the log
  std::size_t queue_capacity = 100;  // scans that may wait (the node's scan_queue_size)
};

struct RealtimeReport {
  std::uint64_t scans_dropped = 0;
  std::uint64_t odometry_forgotten = 0;  // dropped scans whose odometry could not wait either
  std::size_t queue_high_water = 0;
  double replay_seconds = 0.0;  // from the first arrival until the last frame was done
};

using ReplayClock = std::chrono::steady_clock;

// Called on the caller's thread for every frame, in order: `scan_dropped` says that only its
// odometry is left; `arrival` is when the frame arrived.
using ReplayConsumer =
    std::function<void(std::size_t frame, bool scan_dropped, ReplayClock::time_point arrival)>;

// Replays frames with the given stamps (seconds; a stamp older than the one before arrives at
// once): a feeder thread pushes frame indexes into the scan queue at stamp / rate, while `consume`
// runs here. Returns when every frame was consumed (or forgotten), or soon after `stop` is set.
// Throws std::invalid_argument for a rate that is not positive and finite.
RealtimeReport ReplayInRealTime(std::span<const double> stamps, const RealtimeOptions& options,
                                const ReplayConsumer& consume, const std::atomic<bool>& stop);

}  // namespace dgmap::apps
