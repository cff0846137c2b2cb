#include "apps/realtime_replay.h"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <thread>
#include <vector>

namespace dgmap::apps {
namespace {

using namespace std::chrono_literals;

struct Consumed {
  std::size_t frame;
  bool scan_dropped;
  ReplayClock::time_point arrival;
};

std::vector<double> Stamps(std::size_t count, double spacing) {
  std::vector<double> stamps;
  for (std::size_t i = 0; i < count; ++i)
    stamps.push_back(100.0 + spacing * static_cast<double>(i));
  return stamps;
}

TEST(ReplayInRealTime, FramesArriveAtTheirStampsDividedByTheRate) {
  const std::vector<double> stamps = Stamps(20, 0.1);  // 1.9 s of log
  std::vector<Consumed> consumed;
  const std::atomic<bool> stop{false};
  const auto start = ReplayClock::now();
  const RealtimeReport report = ReplayInRealTime(
      stamps, {.rate = 10.0, .queue_capacity = 100},
      [&](std::size_t frame, bool dropped, ReplayClock::time_point arrival) {
        consumed.push_back({frame, dropped, arrival});
      },
      stop);
  ASSERT_EQ(consumed.size(), stamps.size());
  EXPECT_EQ(report.scans_dropped, 0u);
  for (std::size_t i = 0; i < consumed.size(); ++i) {
    EXPECT_EQ(consumed[i].frame, i);
    EXPECT_FALSE(consumed[i].scan_dropped);
    // Never early; the due time is (stamp − first stamp) / rate after the start.
    const double due = (stamps[i] - stamps[0]) / 10.0;
    EXPECT_GE(std::chrono::duration<double>(consumed[i].arrival - start).count(), due - 1e-3) << i;
  }
  EXPECT_GE(report.replay_seconds, 0.19 - 1e-3);
}

// A consumer slower than the arrivals: the queue holds at most its capacity, the oldest scans are
// dropped, and every frame still comes out once, in order.
TEST(ReplayInRealTime, ASlowConsumerGetsTheDroppedScansAsOdometryInOrder) {
  const std::vector<double> stamps = Stamps(60, 0.01);  // a frame every 10 ms
  std::vector<Consumed> consumed;
  const std::atomic<bool> stop{false};
  const RealtimeReport report = ReplayInRealTime(
      stamps, {.rate = 1.0, .queue_capacity = 3},
      [&](std::size_t frame, bool dropped, ReplayClock::time_point arrival) {
        consumed.push_back({frame, dropped, arrival});
        if (!dropped) std::this_thread::sleep_for(25ms);  // a busy filter
      },
      stop);
  ASSERT_EQ(consumed.size(), stamps.size());
  std::uint64_t dropped = 0;
  for (std::size_t i = 0; i < consumed.size(); ++i) {
    EXPECT_EQ(consumed[i].frame, i);
    dropped += consumed[i].scan_dropped ? 1 : 0;
  }
  EXPECT_EQ(report.scans_dropped, dropped);
  // 25 ms per scan against 10 ms per arrival: well over a third cannot be kept.
  EXPECT_GT(dropped, 20u);
  EXPECT_LE(report.queue_high_water, 3u);
  EXPECT_EQ(report.odometry_forgotten, 0u);
}

TEST(ReplayInRealTime, StopEndsTheReplaySoon) {
  const std::vector<double> stamps = Stamps(100, 10.0);  // a frame every 10 s
  std::atomic<bool> stop{false};
  std::size_t consumed = 0;
  const auto start = ReplayClock::now();
  std::thread stopper([&] {
    std::this_thread::sleep_for(100ms);
    stop = true;
  });
  ReplayInRealTime(
      stamps, {.rate = 1.0, .queue_capacity = 10},
      [&](std::size_t, bool, ReplayClock::time_point) { ++consumed; }, stop);
  stopper.join();
  EXPECT_EQ(consumed, 1u);  // only the first frame is due within 100 ms
  EXPECT_LT(ReplayClock::now() - start, 2s);
}

TEST(ReplayInRealTime, AnExceptionInTheConsumerStopsTheFeeder) {
  const std::vector<double> stamps = Stamps(100, 1.0);
  const std::atomic<bool> stop{false};
  const auto start = ReplayClock::now();
  EXPECT_THROW(
      ReplayInRealTime(
          stamps, {},
          [](std::size_t, bool, ReplayClock::time_point) { throw std::runtime_error("bad frame"); },
          stop),
      std::runtime_error);
  EXPECT_LT(ReplayClock::now() - start, 2s);
}

TEST(ReplayInRealTime, ARateThatIsNotPositiveIsAnError) {
  const std::vector<double> stamps = Stamps(3, 1.0);
  const std::atomic<bool> stop{false};
  for (const double rate : {0.0, -2.0, std::nan(""), HUGE_VAL})
    EXPECT_THROW(ReplayInRealTime(
                     stamps, {.rate = rate, .queue_capacity = 10},
                     [](std::size_t, bool, ReplayClock::time_point) {}, stop),
                 std::invalid_argument);
}

}  // namespace
}  // namespace dgmap::apps
