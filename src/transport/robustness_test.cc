// The distributed back ends against real `dgmap worker` processes on 127.0.0.1: identity with the
// classical mode on a prefix of the Intel log for K = 1…4 workers in both architectures, a worker
// killed with SIGKILL mid-run, a worker joining mid-run, a worker restarted mid-run, two main
// robots sharing one Stateless worker, and garbage sent to worker and main sockets.

#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <map>
#include <random>
#include <thread>

#include "io/log_reader.h"
#include "testing/paths.h"
#include "testing/synthetic_room.h"
#include "testing/test_scale.h"
#include "testing/transport_support.h"
#include "transport/distributed_backend.h"

namespace dgmap::transport {
namespace {

constexpr std::size_t kIntelPrefix = 2000;  // scans of the Intel log (130 processed scans)

const std::vector<geometry::SensorFrame>& IntelPrefix() {
  static const std::vector<geometry::SensorFrame> frames = [] {
    io::Log log = io::ReadLog(dgmap::testing::DatasetsDir() / "intel" / "intel.orig.bag");
    log.frames.resize(std::min(log.frames.size(), kIntelPrefix));
    return log.frames;
  }();
  return frames;
}

filter::SlamOptions IntelOptions(int particles = 30) {
  filter::SlamOptions options;  // slam_gmapping's defaults
  options.filter.particles = particles;
  return options;
}

// The classical run of the prefix, computed once.
const test::RunRecord& IntelClassical() {
  static const test::RunRecord record = [] {
    filter::InProcessBackend backend;
    return test::Run(backend, IntelPrefix(), IntelOptions());
  }();
  return record;
}

const std::vector<geometry::SensorFrame> Shorter(std::size_t frames) {
  std::vector<geometry::SensorFrame> prefix = IntelPrefix();
  prefix.resize(frames);
  return prefix;
}

// Short timeouts: a dead worker costs a test little time.
template <typename Options>
Options Fast(std::vector<std::string> endpoints) {
  using std::chrono::milliseconds;
  Options options;
  options.endpoints = std::move(endpoints);
  options.join_wait = milliseconds(1500);
  if constexpr (std::is_same_v<Options, StatelessOptions>) {
    options.request_timeout = milliseconds(600);
    options.retry_interval = milliseconds(100);
  } else {
    options.timeout = milliseconds(600);
    options.resend_after = options.ping_interval = milliseconds(100);
  }
  return options;
}
const auto FastStateless = Fast<StatelessOptions>;
const auto FastStateful = Fast<StatefulOptions>;

double Counter(const nlohmann::json& accounting, const char* name) {
  return accounting.contains(name) ? accounting[name].get<double>() : 0.0;
}

// --- identity on the Intel prefix, K = 1…4 ------------------------------------------------------

struct IdentityCase {
  bool stateful;
  int workers;
};

void PrintTo(const IdentityCase& c, std::ostream* out) {
  *out << (c.stateful ? "Stateful" : "Stateless") << c.workers;
}

class IntelIdentity : public ::testing::TestWithParam<IdentityCase> {
 public:
  static void SetUpTestSuite() { workers_ = new std::vector<WorkerProcess>(test::SpawnWorkers(4)); }
  static void TearDownTestSuite() {
    delete workers_;
    workers_ = nullptr;
  }

 protected:
  std::vector<std::string> Endpoints(int count) const {
    std::vector<std::string> endpoints = test::Endpoints(*workers_);
    endpoints.resize(static_cast<std::size_t>(count));
    return endpoints;
  }
  static std::vector<WorkerProcess>* workers_;
};

std::vector<WorkerProcess>* IntelIdentity::workers_ = nullptr;

TEST_P(IntelIdentity, SameAsClassical) {
  const IdentityCase c = GetParam();
  const test::RunRecord& expected = IntelClassical();
  ASSERT_GT(expected.processed, 100u);
  // The default timeouts: a test machine busy with other tests must not make a worker look dead
  // (that would still give the same result, but not exercise what this test is about).
  std::unique_ptr<DistributedBackend> backend;
  if (c.stateful) {
    StatefulOptions options;
    options.endpoints = Endpoints(c.workers);
    backend = MakeBackend(options);
  } else {
    StatelessOptions options;
    options.endpoints = Endpoints(c.workers);
    backend = MakeBackend(options);
  }
  test::ExpectSameRun(expected, test::Run(*backend, IntelPrefix(), IntelOptions()));
  const nlohmann::json accounting = backend->AccountingJson();
  // Every worker took part.
  ASSERT_EQ(accounting["workers"].size(), static_cast<std::size_t>(c.workers));
  for (const auto& worker : accounting["workers"])
    EXPECT_GT(worker["particles_matched"].get<int>(), 0);
}

INSTANTIATE_TEST_SUITE_P(K1to4, IntelIdentity,
                         ::testing::Values(IdentityCase{false, 1}, IdentityCase{false, 2},
                                           IdentityCase{false, 3}, IdentityCase{false, 4},
                                           IdentityCase{true, 1}, IdentityCase{true, 2},
                                           IdentityCase{true, 3}, IdentityCase{true, 4}),
                         [](const auto& info) {
                           return std::string(info.param.stateful ? "Stateful" : "Stateless") +
                                  std::to_string(info.param.workers);
                         });

// --- workers that die, join and come back --------------------------------------------------------

constexpr std::size_t kShortRun = 900;  // ~60 processed scans

// The run of the tests of workers that die, join and come back, at the test scale
// (testing/test_scale.h), their events at the same fractions of it.
std::size_t ShortRun() {
  static const std::size_t frames = dgmap::testing::Scaled(kShortRun);
  return frames;
}

// The classical run of the first `frames` frames, computed once.
const test::RunRecord& ShortClassical(std::size_t frames = ShortRun()) {
  static std::map<std::size_t, test::RunRecord> records;
  auto record = records.find(frames);
  if (record == records.end()) {
    filter::InProcessBackend backend;
    record = records.emplace(frames, test::Run(backend, Shorter(frames), IntelOptions())).first;
  }
  return record->second;
}

template <typename Options>
void KillOneWorkerMidRun(Options options_for_endpoints(std::vector<std::string>),
                         const char* counter) {
  std::vector<WorkerProcess> workers = test::SpawnWorkers(2);
  auto backend = MakeBackend(options_for_endpoints(test::Endpoints(workers)));
  const test::RunRecord actual =
      test::Run(*backend, Shorter(ShortRun()), IntelOptions(), [&](std::size_t frame) {
        if (frame == ShortRun() / 2) workers[0].Kill();  // SIGKILL: no goodbye, no flushed sockets
      });
  test::ExpectSameRun(ShortClassical(), actual);
  const nlohmann::json accounting = backend->AccountingJson();
  EXPECT_GE(Counter(accounting, counter), 1.0) << accounting.dump(1);
  EXPECT_GT(accounting["workers"][1]["particles_matched"].get<int>(), 0);
}

TEST(WorkerFailure, StatelessSurvivesSigkill) {
  KillOneWorkerMidRun<StatelessOptions>(FastStateless, "worker_failures");
}

TEST(WorkerFailure, StatefulSurvivesSigkill) {
  // Its particles are matched here from the Particle Container (brought up to date lazily).
  KillOneWorkerMidRun<StatefulOptions>(FastStateful, "worker_deaths");
}

template <typename Options>
void WorkerJoinsMidRun(Options options_for_endpoints(std::vector<std::string>)) {
  std::vector<WorkerProcess> workers = test::SpawnWorkers(1);
  const std::string late_port = std::to_string(test::FreePort());
  Options options = options_for_endpoints({workers[0].endpoint(), "tcp://127.0.0.1:" + late_port});
  options.join_wait = std::chrono::milliseconds(100);  // do not wait for the one that is not there
  auto backend = MakeBackend(options);
  const test::RunRecord actual =
      test::Run(*backend, Shorter(ShortRun()), IntelOptions(), [&](std::size_t frame) {
        if (frame == ShortRun() / 3) workers.push_back(test::SpawnWorker({"--quiet"}, late_port));
      });
  test::ExpectSameRun(ShortClassical(), actual);
  const nlohmann::json accounting = backend->AccountingJson();
  EXPECT_GE(Counter(accounting, "worker_joins"), 2.0) << accounting.dump(1);
  EXPECT_GT(accounting["workers"][1]["particles_matched"].get<int>(), 0)
      << "the late worker took no work";
}

TEST(WorkerJoin, StatelessWorkerStartedMidRun) {
  WorkerJoinsMidRun<StatelessOptions>(FastStateless);
}

TEST(WorkerJoin, StatefulWorkerStartedMidRun) { WorkerJoinsMidRun<StatefulOptions>(FastStateful); }

TEST(WorkerJoin, StatefulWorkerRestartedMidRunIsResynchronised) {
  std::vector<WorkerProcess> workers = test::SpawnWorkers(2);
  const std::string port = workers[1].endpoint().substr(workers[1].endpoint().rfind(':') + 1);
  auto backend = MakeBackend(FastStateful(test::Endpoints(workers)));
  const test::RunRecord actual =
      test::Run(*backend, Shorter(ShortRun()), IntelOptions(), [&](std::size_t frame) {
        if (frame == ShortRun() / 4) workers[1].Kill();
        if (frame == ShortRun() / 3) workers[1] = test::SpawnWorker({"--quiet"}, port);
      });
  test::ExpectSameRun(ShortClassical(), actual);
  const nlohmann::json accounting = backend->AccountingJson();
  EXPECT_GE(Counter(accounting, "worker_deaths"), 1.0);
  EXPECT_GE(Counter(accounting, "worker_joins"), 3.0) << accounting.dump(1);
  EXPECT_GT(Counter(accounting, "particles_transferred"), 0.0);
}

// --- one Stateless worker, two main robots -------------------------------------------------------

TEST(SharedWorker, TwoMainRobotsShareOneStatelessWorker) {
  std::vector<WorkerProcess> workers = test::SpawnWorkers(1);
  const auto frames = Shorter(dgmap::testing::Scaled(600));
  filter::SlamOptions first = IntelOptions(12), second = IntelOptions(12);
  first.filter.seed = 1;
  second.filter.seed = 2;  // different particles: a mixed-up patch cache would show
  filter::InProcessBackend reference_first, reference_second;
  const test::RunRecord expected_first = test::Run(reference_first, frames, first);
  const test::RunRecord expected_second = test::Run(reference_second, frames, second);
  test::RunRecord actual_first, actual_second;
  std::thread other([&] {
    auto backend = MakeBackend(FastStateless(test::Endpoints(workers)));
    actual_second = test::Run(*backend, frames, second);
  });
  {
    auto backend = MakeBackend(FastStateless(test::Endpoints(workers)));
    actual_first = test::Run(*backend, frames, first);
  }
  other.join();
  test::ExpectSameRun(expected_first, actual_first);
  test::ExpectSameRun(expected_second, actual_second);
}

// --- garbage ------------------------------------------------------------------------------------

std::vector<std::string> GarbageFrames(std::uint64_t run_id) {
  std::vector<std::string> frames;
  std::mt19937_64 random(42);
  for (int i = 0; i < 20; ++i) {
    std::string bytes(1 + random() % 300, '\0');
    for (char& c : bytes) c = static_cast<char>(random());
    frames.push_back(bytes);
  }
  frames.push_back("");
  // A valid WorkPackage, cut short at every length, and one of another protocol version.
  wire::Envelope package;
  wire::WorkPackage& work = *package.mutable_work_package();
  *work.mutable_scan() =
      ToProto(dgmap::testing::SimulateScan(dgmap::testing::Room(), {0, 0, 0}, 181));
  SetOptions(work, {}, {});
  work.add_slot(2);
  for (int i = 0; i < 3; ++i) work.add_predicted(0.0);
  work.set_patches(
      CompressBundle({{{{1, 2, 3, 4}}}, {{{1, 2, 3, 4}, false, {{5, grid::Cell{1, 2, 3, 4}}}}}}));
  const std::string valid = test::Encoded(package, run_id);
  for (std::size_t length = 1; length < valid.size(); length += 7)
    frames.push_back(valid.substr(0, length));
  wire::Envelope ping;
  ping.mutable_ping();
  frames.push_back(test::Encoded(ping, run_id, kProtocolVersion + 1));
  // Decodable, but with options that would make a worker loop or allocate without end.
  wire::Envelope hostile = package;
  hostile.mutable_work_package()->mutable_matcher()->set_iterations(1 << 30);
  hostile.mutable_work_package()->mutable_matcher()->set_kernel_size(100000);
  frames.push_back(test::Encoded(hostile, run_id));
  // A zstd "bomb": a bundle that claims to inflate to more than the limit.
  wire::Envelope bomb = package;
  std::string bomb_patches = bomb.work_package().patches();
  if (bomb_patches.size() > 12)
    bomb_patches[5] = static_cast<char>(0xff), bomb_patches[6] = static_cast<char>(0xff);
  bomb.mutable_work_package()->set_patches(bomb_patches);
  frames.push_back(test::Encoded(bomb, run_id));
  return frames;
}

bool AnswersPing(const std::string& endpoint) {
  zmq::context_t context;
  zmq::socket_t dealer = test::Socket(context, zmq::socket_type::dealer);
  dealer.connect(endpoint);
  wire::Envelope ping;
  ping.mutable_ping()->set_nonce(9);
  test::SendBytes(dealer, test::Encoded(ping, 77));
  const auto parts = test::ReceiveParts(dealer, std::chrono::milliseconds(3000));
  if (parts.size() != 1) return false;
  const auto envelope = test::Decoded(parts.front(), 77);
  return envelope && envelope->has_pong() && envelope->pong().nonce() == 9;
}

// Raw bytes on a TCP connection, not even the ZMTP greeting.
void SendRawTcp(int port, const std::string& bytes) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  if (connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) == 0) {
    [[maybe_unused]] const ssize_t written = write(fd, bytes.data(), bytes.size());
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  close(fd);
}

int PortOf(const std::string& endpoint) {
  return std::stoi(endpoint.substr(endpoint.rfind(':') + 1));
}

TEST(Garbage, WorkerRejectsGarbageAndTruncatedFramesAndKeepsServing) {
  std::vector<WorkerProcess> workers;
  workers.push_back(test::SpawnWorker({"--quiet", "--max-message-mb", "1"}));
  const std::string endpoint = workers[0].endpoint();
  {
    zmq::context_t context;
    zmq::socket_t dealer = test::Socket(context, zmq::socket_type::dealer);
    dealer.connect(endpoint);
    for (const std::string& frame : GarbageFrames(77)) test::SendBytes(dealer, frame);
    test::SendBytes(dealer, "one", true);  // three parts where two are expected
    test::SendBytes(dealer, "two", true);
    test::SendBytes(dealer, "three");
    // Oversized (the worker was told 1 MB): ZeroMQ drops the connection, the worker goes on.
    test::SendBytes(dealer, std::string(std::size_t{3} << 20, 'x'));
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  SendRawTcp(PortOf(endpoint), "GET / HTTP/1.0\r\n\r\n");
  SendRawTcp(PortOf(endpoint), std::string(100000, '\xff'));
  ASSERT_TRUE(workers[0].Alive());
  EXPECT_TRUE(AnswersPing(endpoint));
  // And it still matches correctly.
  const auto frames = dgmap::testing::RoomTour(60);
  filter::SlamOptions options;
  options.filter.particles = 6;
  filter::InProcessBackend reference;
  auto backend = MakeBackend(FastStateless({endpoint}));
  test::ExpectSameRun(test::Run(reference, frames, options), test::Run(*backend, frames, options));
  EXPECT_TRUE(workers[0].Alive());
}

// Workers whose patch cache holds nothing: every Particles transfer after resampling finds less
// than the main robot believes it holds. The transfer must still complete (the maps built so far
// keep their patches while the rest is asked for) and give the classical result.
TEST(StatefulWorker, TransfersCompleteWithAnEmptyPatchCache) {
  std::vector<WorkerProcess> workers;
  for (int i = 0; i < 2; ++i) workers.push_back(test::SpawnWorker({"--quiet", "--cache-mb", "0"}));
  StatefulOptions options;
  options.endpoints = test::Endpoints(workers);
  options.split = {11, 19};  // uneven, so that resampling moves particles between the workers
  // Nobody dies here, so no silence limit has to be short: one a loaded machine cannot reach
  // (a transfer into an empty cache is slow under load) keeps worker_deaths == 0 a statement about
  // the protocol, not about the scheduler. Start returns as soon as both have answered.
  options.timeout = options.join_wait = std::chrono::minutes(2);
  auto backend = MakeBackend(options);
  test::ExpectSameRun(IntelClassical(), test::Run(*backend, IntelPrefix(), IntelOptions()));
  const nlohmann::json accounting = backend->AccountingJson();
  EXPECT_GT(Counter(accounting, "particles_transferred"), 0.0) << accounting.dump(1);
  EXPECT_GT(Counter(accounting, "missing_patch_rounds"), 0.0) << accounting.dump(1);
  EXPECT_EQ(Counter(accounting, "worker_deaths"), 0.0) << accounting.dump(1);
}

// The same for Stateless: workers that keep no patch outside the maps they hold answer packages
// that name patches of other particles' maps with MissingPatches; every package is still matched
// (the rule of patch_sync.h ends each exchange) and nobody is taken for dead.
TEST(StatelessWorker, PackagesCompleteWithAnEmptyPatchCache) {
  std::vector<WorkerProcess> workers;
  for (int i = 0; i < 2; ++i) workers.push_back(test::SpawnWorker({"--quiet", "--cache-mb", "0"}));
  StatelessOptions options;
  options.endpoints = test::Endpoints(workers);
  options.request_timeout = options.join_wait = std::chrono::minutes(2);  // as above
  auto backend = MakeBackend(options);
  // The full run, at any test scale: a shorter one may resample too little to miss a patch.
  test::ExpectSameRun(ShortClassical(kShortRun),
                      test::Run(*backend, Shorter(kShortRun), IntelOptions()));
  const nlohmann::json accounting = backend->AccountingJson();
  EXPECT_GT(Counter(accounting, "missing_patch_rounds"), 0.0) << accounting.dump(1);
  EXPECT_EQ(Counter(accounting, "worker_failures"), 0.0) << accounting.dump(1);
}

// A WorkPackage that names its map only by a base the worker does not have (it was restarted, or
// never matched that particle) is answered with MissingPatches naming the slot, not matched on an
// empty map; the Stateless main robot then sends the whole table (tested by the suites above).
TEST(StatelessWorker, AsksForTheTableOfABaseMapItDoesNotHave) {
  std::vector<WorkerProcess> workers = test::SpawnWorkers(1);
  zmq::context_t context;
  zmq::socket_t dealer = test::Socket(context, zmq::socket_type::dealer);
  dealer.connect(workers[0].endpoint());
  const auto frames = dgmap::testing::RoomTour(2);
  wire::Envelope request;
  wire::WorkPackage& package = *request.mutable_work_package();
  package.set_step(4);
  package.add_slot(7);
  for (int i = 0; i < 3; ++i) package.add_predicted(0.0);
  *package.mutable_scan() = ToProto(frames.front().scan);
  SetOptions(package, {}, {});
  package.set_patches(CompressBundle({{{}}, {}}));
  package.add_base(4);  // "the map you made for slot 7 at step 3"
  test::SendBytes(dealer, test::Encoded(request, 78));
  const auto parts = test::ReceiveParts(dealer, std::chrono::milliseconds(3000));
  ASSERT_EQ(parts.size(), 1u);
  const auto envelope = test::Decoded(parts.front(), 78);
  ASSERT_TRUE(envelope);
  ASSERT_TRUE(envelope->has_missing_patches());
  EXPECT_EQ(std::vector<std::uint32_t>(envelope->missing_patches().need_table().begin(),
                                       envelope->missing_patches().need_table().end()),
            std::vector<std::uint32_t>{7});
}

// A "worker" that answers every request with garbage: the requester must reject it, time out and
// give the particle to the real worker.
TEST(Garbage, StatelessMainRejectsGarbageReplies) {
  std::vector<WorkerProcess> workers = test::SpawnWorkers(1);
  zmq::context_t context;
  zmq::socket_t liar = test::Socket(context, zmq::socket_type::router);
  liar.bind("tcp://127.0.0.1:*");
  const std::string liar_endpoint = liar.get(zmq::sockopt::last_endpoint);
  std::atomic<bool> stop{false};
  std::thread lying([&] {
    std::vector<std::string> garbage = GarbageFrames(0);
    std::size_t next = 0;
    while (!stop) {
      const auto parts = test::ReceiveParts(liar, std::chrono::milliseconds(20));
      if (parts.size() != 2) continue;
      // Pongs are answered honestly (so it looks alive); work gets garbage.
      const auto envelope = test::Decoded(parts[1], 0);
      std::string reply = garbage[next++ % garbage.size()];
      if (envelope && envelope->has_ping()) {
        wire::Envelope pong;
        pong.mutable_pong();
        reply = test::Encoded(pong, envelope->run_id());
      }
      test::SendBytes(liar, parts[0].to_string(), true);
      test::SendBytes(liar, reply);
    }
  });
  const auto frames = dgmap::testing::RoomTour(50);
  filter::SlamOptions options;
  options.filter.particles = 6;
  filter::InProcessBackend reference;
  StatelessOptions stateless = FastStateless({liar_endpoint, workers[0].endpoint()});
  // Every garbage reply is rejected as it arrives (none is of this run) and fails the liar at
  // once, so the timeout costs nothing here; but a reply that comes after it is never read (the
  // link is reopened), and a slow liar (a sanitizer build on a loaded machine: 200 ms were once
  // not enough under TSan) would leave nothing to reject. So: far longer than its latency.
  stateless.request_timeout = std::chrono::seconds(5);
  const std::uint64_t rejected_before = RejectedFrames();
  {
    auto backend = MakeBackend(stateless);
    test::ExpectSameRun(test::Run(reference, frames, options),
                        test::Run(*backend, frames, options));
  }
  stop = true;
  lying.join();
  EXPECT_GT(RejectedFrames(), rejected_before);
}

TEST(Garbage, StatefulMainRejectsGarbageOnItsSockets) {
  std::vector<WorkerProcess> workers = test::SpawnWorkers(2);
  auto backend = MakeBackend(FastStateful(test::Endpoints(workers)));
  zmq::context_t context;
  zmq::socket_t pusher = test::Socket(context, zmq::socket_type::push);
  const std::uint64_t rejected_before = RejectedFrames();
  const auto frames = Shorter(500);
  filter::InProcessBackend reference;
  const test::RunRecord expected = test::Run(reference, frames, IntelOptions());
  const test::RunRecord actual =
      test::Run(*backend, frames, IntelOptions(), [&](std::size_t frame) {
        if (frame == 1) pusher.connect(backend->ReplyEndpoint());
        if (frame % 50 != 25) return;
        for (const std::string& garbage : GarbageFrames(backend->run_id()))
          test::SendBytes(pusher, garbage);
        // Well-formed, but from another run, or claiming to be a member that does not exist.
        wire::Envelope forged;
        AddResult(*forged.mutable_work_reply(), 0, {});
        test::SendBytes(pusher, test::Encoded(forged, backend->run_id() + 1));
        forged.mutable_work_reply()->set_member(99);
        test::SendBytes(pusher, test::Encoded(forged, backend->run_id()));
        SendRawTcp(PortOf(backend->ReplyEndpoint()), std::string(5000, '\x01'));
      });
  test::ExpectSameRun(expected, actual);
  EXPECT_GT(RejectedFrames(), rejected_before + 20);
  for (WorkerProcess& worker : workers) EXPECT_TRUE(worker.Alive());
}

}  // namespace
}  // namespace dgmap::transport
