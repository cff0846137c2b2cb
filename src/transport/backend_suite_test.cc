// One test suite for every MatchingBackend: in-process (classical), local threads, Stateless and
// Stateful with real `dgmap worker` processes on 127.0.0.1. Each must give the classical results
// bit for bit, for any number of workers and any split.

#include <gtest/gtest.h>

#include <functional>
#include <memory>

#include "filter/threads_backend.h"
#include "testing/synthetic_room.h"
#include "testing/transport_support.h"
#include "transport/distributed_backend.h"

namespace dgmap::transport {
namespace {

using BackendFactory = std::function<std::unique_ptr<filter::MatchingBackend>(
    const std::vector<std::string>& workers)>;

struct BackendKind {
  std::string name;
  BackendFactory make;
};

// Workers shared by the whole suite: long-running, they serve one run after the other, as on a
// robot that helps several missions.
class SharedWorkers : public ::testing::Environment {
 public:
  static std::vector<std::string> Get(std::size_t count) {
    if (workers().size() < count) {
      for (WorkerProcess& worker : test::SpawnWorkers(static_cast<int>(count - workers().size())))
        workers().push_back(std::move(worker));
    }
    std::vector<std::string> endpoints = test::Endpoints(workers());
    endpoints.resize(count);
    return endpoints;
  }
  void TearDown() override { workers().clear(); }

 private:
  static std::vector<WorkerProcess>& workers() {
    static std::vector<WorkerProcess> processes;
    return processes;
  }
};

const ::testing::Environment* const kWorkers =
    ::testing::AddGlobalTestEnvironment(new SharedWorkers);

BackendKind Stateless(int workers, int local) {
  return {"Stateless" + std::to_string(workers) + "W" + std::to_string(local) + "L",
          [=](const auto&) {
            StatelessOptions options;
            options.endpoints = SharedWorkers::Get(static_cast<std::size_t>(workers));
            options.local_threads = local;
            return MakeBackend(options);
          }};
}

BackendKind Stateful(int workers, int local, std::vector<int> split, std::string label) {
  return {"Stateful" + std::to_string(workers) + "W" + std::to_string(local) + "L" + label,
          [=](const auto&) {
            StatefulOptions options;
            options.endpoints = SharedWorkers::Get(static_cast<std::size_t>(workers));
            options.local_threads = local;
            options.split = split;
            options.rebalance_interval = 3;  // move particles often: more handshakes to check
            return MakeBackend(options);
          }};
}

std::vector<BackendKind> Kinds() {
  return {
      {"InProcess", [](const auto&) { return std::make_unique<filter::InProcessBackend>(); }},
      {"Threads3", [](const auto&) { return std::make_unique<filter::ThreadsBackend>(3); }},
      Stateless(1, 0),
      Stateless(3, 0),
      Stateless(2, 1),
      Stateful(1, 0, {}, "Auto"),
      Stateful(3, 0, {}, "Auto"),
      Stateful(2, 1, {}, "Auto"),
      Stateful(2, 0, {3, 4}, "Split34"),
  };
}

void PrintTo(const BackendKind& kind, std::ostream* out) { *out << kind.name; }

class BackendSuite : public ::testing::TestWithParam<BackendKind> {};

filter::SlamOptions RoomOptions(int particles, bool improved_proposal) {
  filter::SlamOptions options;
  options.filter.particles = particles;
  options.filter.seed = 7;
  options.filter.linearUpdate = 0.3;
  options.filter.angularUpdate = 0.2;
  // Resample often (peaked weights, noisy motion): the handshakes are the hard part.
  options.filter.resampleThreshold = 0.8;
  options.filter.ogain = 0.05;
  options.motion = {0.3, 0.4, 0.3, 0.4};
  options.matcher.improved_proposal = improved_proposal;
  options.grid.delta = 0.05;
  return options;
}

TEST_P(BackendSuite, SameAsClassicalOnRoomTour) {
  const auto frames = dgmap::testing::RoomTour(160);
  const filter::SlamOptions options = RoomOptions(10, false);
  filter::InProcessBackend reference_backend;
  const test::RunRecord expected = test::Run(reference_backend, frames, options);
  int resamplings = 0;
  for (const auto& outcome : expected.outcomes) resamplings += outcome.resampled;
  ASSERT_GT(resamplings, 2) << "the tour should exercise resampling";
  auto backend = GetParam().make({});
  test::ExpectSameRun(expected, test::Run(*backend, frames, options));
}

TEST_P(BackendSuite, SameAsClassicalWithImprovedProposal) {
  // The proposal's noise comes from the main robot: it must reach the workers intact.
  const auto frames = dgmap::testing::RoomTour(80);
  const filter::SlamOptions options = RoomOptions(7, true);
  filter::InProcessBackend reference_backend;
  const test::RunRecord expected = test::Run(reference_backend, frames, options);
  auto backend = GetParam().make({});
  test::ExpectSameRun(expected, test::Run(*backend, frames, options));
}

TEST_P(BackendSuite, SameAsClassicalWithLaserOdometryAndMatchedPoses) {
  // The laser-odometry front end runs on the main robot before the filter; the matched poses
  // between updates on the back end's threads (ForEach) while the run goes on.
  const auto frames = dgmap::testing::RoomTour(80);
  filter::SlamOptions options = RoomOptions(7, false);
  options.laser_odometry.enabled = true;
  options.trajectory.between_updates = filter::BetweenUpdates::kMatched;
  filter::InProcessBackend reference_backend;
  const test::RunRecord expected = test::Run(reference_backend, frames, options);
  auto backend = GetParam().make({});
  test::ExpectSameRun(expected, test::Run(*backend, frames, options));
}

TEST_P(BackendSuite, ScriptedResamplingKeepsEveryMapInStep) {
  // Drives the interface directly with arbitrary parents, including identity steps (GoOn) and
  // one particle taking over, and compares every result and, now and then, every map.
  const auto frames = dgmap::testing::RoomTour(40);
  const int n = 9;
  filter::SlamOptions options = RoomOptions(n, false);
  filter::InProcessBackend reference;
  auto backend = GetParam().make({});
  reference.Start(n, options.matcher, options.grid);
  backend->Start(n, options.matcher, options.grid);
  std::uint64_t lcg = 12345;
  auto next = [&lcg](int bound) {
    lcg = lcg * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<int>((lcg >> 33) % static_cast<std::uint64_t>(bound));
  };
  for (std::size_t s = 0; s < frames.size(); ++s) {
    const matching::PreparedScan prepared = matching::PrepareScan(frames[s].scan, options.matcher);
    const filter::ScanStep step{s, &frames[s].scan, &prepared, s > 0};
    std::vector<filter::ParticleWork> work(n);
    for (int i = 0; i < n; ++i)
      work[static_cast<std::size_t>(i)].predicted = {frames[s].odometry.x + 0.01 * (i % 3),
                                                     frames[s].odometry.y - 0.01 * (i % 2),
                                                     frames[s].odometry.theta + 0.005 * (i % 4)};
    const auto expected = reference.ProcessParticles(step, work);
    const auto actual = backend->ProcessParticles(step, work);
    ASSERT_EQ(expected.size(), actual.size());
    for (int i = 0; i < n; ++i)
      ASSERT_EQ(expected[static_cast<std::size_t>(i)], actual[static_cast<std::size_t>(i)])
          << "step " << s << " slot " << i;
    std::vector<int> parents(n);
    const int kind = next(4);
    for (int i = 0; i < n; ++i)
      parents[static_cast<std::size_t>(i)] = kind == 0 ? i : kind == 1 ? 0 : next(n);
    reference.Resample(parents);
    backend->Resample(parents);
    if (s % 13 == 12 || s + 1 == frames.size()) {
      for (int i = 0; i < n; ++i) {
        ASSERT_TRUE(test::SameGrid(reference.Map(i), backend->Map(i)))
            << "step " << s << " slot " << i;
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllBackends, BackendSuite, ::testing::ValuesIn(Kinds()),
                         [](const ::testing::TestParamInfo<BackendKind>& info) {
                           return info.param.name;
                         });

}  // namespace
}  // namespace dgmap::transport
