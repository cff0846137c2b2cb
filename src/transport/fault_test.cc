// Faults mid-run, without root (a user-space relay and signals; this kernel has no netem): a
// worker SIGSTOPped and continued, a link held (cut) and restored, 300 ms ± 100 ms of delay each
// way, and a main robot SIGKILLed (the worker's session count, from its Pong, returns to 0). Each
// run completes with the classical bits: the architectures guarantee them whoever matches.

#include <gtest/gtest.h>

#include <thread>

#include "io/log_reader.h"
#include "testing/paths.h"
#include "testing/processes.h"
#include "testing/tcp_relay.h"
#include "testing/temporary_directory.h"
#include "testing/test_scale.h"
#include "testing/transport_support.h"
#include "transport/distributed_backend.h"
#include "transport/link.h"

namespace dgmap::transport {
namespace {

using namespace std::chrono_literals;

std::vector<geometry::SensorFrame> Frames(std::size_t count) {
  io::Log log = io::ReadLog(dgmap::testing::DatasetsDir() / "intel" / "intel.orig.bag");
  log.frames.resize(std::min(log.frames.size(), count));
  return log.frames;
}

filter::SlamOptions Options() {
  filter::SlamOptions options;
  options.filter.particles = 10;
  return options;
}

test::RunRecord Classical(const std::vector<geometry::SensorFrame>& frames) {
  filter::InProcessBackend backend;
  return test::Run(backend, frames, Options());
}

int Port(const std::string& endpoint) { return static_cast<int>(EndpointPort(endpoint)); }

template <typename BackendOptions>
BackendOptions Through(std::vector<std::string> endpoints) {
  BackendOptions options;
  options.endpoints = std::move(endpoints);
  options.local_threads = 1;  // someone must match while the worker cannot
  options.join_wait = 3000ms;
  return options;
}

TEST(Faults, AWorkerStoppedAndContinuedMidRunChangesNoBit) {
  // At the test scale (testing/test_scale.h), the fault at the same fractions of the run.
  const std::vector<geometry::SensorFrame> frames = Frames(dgmap::testing::Scaled(600));
  const std::size_t stop_at = frames.size() / 4, continue_at = frames.size() * 2 / 3;  // 150, 400
  const test::RunRecord expected = Classical(frames);
  for (bool stateful : {false, true}) {
    std::vector<WorkerProcess> workers = test::SpawnWorkers(2);
    std::unique_ptr<DistributedBackend> backend =
        stateful ? MakeBackend(Through<StatefulOptions>(test::Endpoints(workers)))
                 : MakeBackend(Through<StatelessOptions>(test::Endpoints(workers)));
    std::optional<dgmap::testing::Suspended> stopped;
    const test::RunRecord record = test::Run(*backend, frames, Options(), [&](std::size_t frame) {
      if (frame == stop_at) stopped.emplace(workers[0].pid());
      if (frame == continue_at) stopped.reset();  // SIGCONT
    });
    test::ExpectSameRun(expected, record);
    EXPECT_TRUE(workers[0].Alive());
  }
}

TEST(Faults, ALinkCutAndRestoredMidRunChangesNoBit) {
  // Not at the test scale: the link must come back while the run goes on, which a shorter run in
  // a fast build can end first.
  const std::vector<geometry::SensorFrame> frames = Frames(600);
  const std::size_t cut_at = 150, restore_at = 300;
  const test::RunRecord expected = Classical(frames);
  for (bool stateful : {false, true}) {
    std::vector<WorkerProcess> workers = test::SpawnWorkers(1);
    dgmap::testing::TcpRelay relay("127.0.0.1", Port(workers[0].endpoint()));
    std::unique_ptr<DistributedBackend> backend =
        stateful ? MakeBackend(Through<StatefulOptions>({relay.endpoint()}))
                 : MakeBackend(Through<StatelessOptions>({relay.endpoint()}));
    const test::RunRecord record = test::Run(*backend, frames, Options(), [&](std::size_t frame) {
      if (frame == cut_at) relay.Pause();
      if (frame == restore_at) relay.CutConnections(), relay.Resume();
    });
    test::ExpectSameRun(expected, record);
    EXPECT_GT(relay.counters().connections, 1U) << "the link was never re-established";
  }
}

TEST(Faults, ThreeHundredMillisecondsOfDelayWithJitterChangeNoBit) {
  const std::vector<geometry::SensorFrame> frames = Frames(160);
  const test::RunRecord expected = Classical(frames);
  for (bool stateful : {false, true}) {
    std::vector<WorkerProcess> workers = test::SpawnWorkers(1);
    dgmap::testing::TcpRelay relay("127.0.0.1", Port(workers[0].endpoint()),
                                   {.delay = 300ms, .jitter = 100ms, .seed = 3});
    std::unique_ptr<DistributedBackend> backend =
        stateful ? MakeBackend(Through<StatefulOptions>({relay.endpoint()}))
                 : MakeBackend(Through<StatelessOptions>({relay.endpoint()}));
    test::ExpectSameRun(expected, test::Run(*backend, frames, Options()));
    const auto counters = relay.counters();
    EXPECT_GE(counters.min_delay, 190ms);
    EXPECT_GT(counters.bytes_forwarded, 0U);
  }
}

// The Pong of `endpoint` to a ping of a run of our own: its session and run counts.
std::optional<wire::Pong> PingWorker(zmq::context_t& context, const std::string& endpoint) {
  zmq::socket_t socket = test::Socket(context, zmq::socket_type::dealer);
  socket.connect(endpoint);
  wire::Envelope ping;
  ping.mutable_ping()->set_nonce(1);
  test::SendBytes(socket, test::Encoded(ping, 0x7e57));
  const std::vector<zmq::message_t> parts = test::ReceiveParts(socket, 2s);
  if (parts.empty()) return std::nullopt;
  std::optional<wire::Envelope> reply = test::Decoded(parts.back(), 0x7e57);
  if (!reply || !reply->has_pong()) return std::nullopt;
  return reply->pong();
}

// The application heartbeat: a main robot that processes no scans (no filter update comes: a
// robot standing still) keeps its session, pinging every 500 ms; killed, it loses it within the
// idle limit.
TEST(Faults, AMainRobotKilledLeavesNoSessionOnItsWorkerAfterTheIdleLimit) {
  std::vector<WorkerProcess> workers;
  workers.push_back(test::SpawnWorker({"--quiet", "--session-idle-s", "2"}));
  const dgmap::testing::TemporaryDirectory scratch("dgmap_fault_main");  // removed pass or fail
  const std::filesystem::path out = scratch.path() / "out";
  dgmap::testing::ChildProcess main = dgmap::testing::ChildProcess::Start(
      {test::DgmapProgram().string(),
       "run",
       (dgmap::testing::DatasetsDir() / "intel" / "intel.derived.clf.gz").string(),
       "--out",
       out.string(),
       "--quiet",
       "--particles",
       "40",
       "--mode",
       "stateful",
       "--workers",
       workers[0].endpoint(),
       "--insecure",
       "--heartbeat-ms",
       "500",
       "--realtime",
       "--set",
       "linearUpdate=1000",
       "--set",
       "angularUpdate=1000",
       "--set",
       "temporalUpdate=-1"},
      out.string() + ".log");
  zmq::context_t context;
  std::optional<wire::Pong> pong;
  for (int i = 0; i < 100 && !(pong && pong->sessions() > 0); ++i) {
    std::this_thread::sleep_for(100ms);
    pong = PingWorker(context, workers[0].endpoint());
  }
  ASSERT_TRUE(pong && pong->sessions() == 1) << main.Output();
  // Twice the idle limit without a filter update: the pings keep the session.
  for (const auto alive = std::chrono::steady_clock::now();
       std::chrono::steady_clock::now() - alive < 4s;) {
    std::this_thread::sleep_for(250ms);
    pong = PingWorker(context, workers[0].endpoint());
    ASSERT_TRUE(pong && pong->sessions() == 1) << "an alive main robot lost its session";
  }
  const std::size_t resident_in_session = dgmap::testing::ResidentBytes(workers[0].pid());
  main.Signal(SIGKILL);
  ASSERT_TRUE(main.WaitFor(2s));
  const auto killed = std::chrono::steady_clock::now();
  while (pong && pong->sessions() > 0 && std::chrono::steady_clock::now() - killed < 10s) {
    std::this_thread::sleep_for(200ms);
    pong = PingWorker(context, workers[0].endpoint());
  }
  ASSERT_TRUE(pong) << "the worker stopped answering";
  EXPECT_EQ(pong->sessions(), 0U);
  EXPECT_EQ(pong->runs(), 0U);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  EXPECT_LT(seconds, 5.0);
  std::printf("session gone %.1f s after SIGKILL of the main robot; worker RSS %zu MB in session\n",
              seconds, resident_in_session >> 20);
}

}  // namespace
}  // namespace dgmap::transport
