// CURVE on every link, on 127.0.0.1: secure runs of both architectures give the classical bits;
// a peer with an unknown key, or a plaintext one, gets no reply within 3 s and its refusal is
// logged; a run belongs to the key that started it; a worker cannot forge another member's
// replies; a secure worker serves nothing to a plaintext main robot, whose run still completes on
// its own CPU with the classical bits.

#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <thread>

#include <spdlog/sinks/base_sink.h>

#include "io/log_reader.h"
#include "security/link_security.h"
#include "testing/paths.h"
#include "testing/tcp_relay.h"
#include "testing/transport_support.h"
#include "transport/distributed_backend.h"
#include "transport/link.h"
#include "transport/worker_server.h"

namespace dgmap::transport {
namespace {

using namespace std::chrono_literals;

constexpr std::size_t kFrames = 500;  // of the Intel log

const std::vector<geometry::SensorFrame>& Frames() {
  static const std::vector<geometry::SensorFrame> frames = [] {
    io::Log log = io::ReadLog(dgmap::testing::DatasetsDir() / "intel" / "intel.orig.bag");
    log.frames.resize(std::min(log.frames.size(), kFrames));
    return log.frames;
  }();
  return frames;
}

filter::SlamOptions Options() {
  filter::SlamOptions options;
  options.filter.particles = 12;
  return options;
}

const test::RunRecord& Classical() {
  static const test::RunRecord record = [] {
    filter::InProcessBackend backend;
    return test::Run(backend, Frames(), Options());
  }();
  return record;
}

// A main robot's key pair and `count` secure workers that accept only it.
struct SecureWorkers {
  security::KeyPair main = security::KeyPair::Generate();
  security::ThrowawayKeys keys;
  std::vector<WorkerProcess> workers;

  explicit SecureWorkers(int count) : keys(main, count) {
    for (int k = 0; k < count; ++k) {
      std::vector<std::string> extra = {"--quiet"};
      for (const std::string& argument : keys.WorkerArguments(k)) extra.push_back(argument);
      workers.push_back(test::SpawnWorker(extra));
    }
  }

  template <typename BackendOptions>
  BackendOptions Secure(BackendOptions options) const {
    options.endpoints = test::Endpoints(workers);
    options.join_wait = 3000ms;
    std::vector<security::AllowedKey> allowed;
    for (std::size_t k = 0; k < workers.size(); ++k) {
      options.security.worker_keys.push_back(keys.worker_key(static_cast<int>(k)).public_key());
      allowed.push_back({keys.worker_key(static_cast<int>(k)).public_key(), "w", {}});
    }
    options.security.links.own = main;
    options.security.links.allowed = security::AllowList(std::move(allowed));
    return options;
  }
};

TEST(Secure, BothArchitecturesGiveTheClassicalBitsOverCurve) {
  SecureWorkers secure(2);
  {
    auto backend = MakeBackend(secure.Secure(StatelessOptions{}));
    test::ExpectSameRun(Classical(), test::Run(*backend, Frames(), Options()));
    const nlohmann::json accounting = backend->AccountingJson();
    EXPECT_GT(accounting["workers"][0]["particles_matched"].get<double>(), 0.0) << accounting;
  }
  {
    auto backend = MakeBackend(secure.Secure(StatefulOptions{}));
    test::ExpectSameRun(Classical(), test::Run(*backend, Frames(), Options()));
  }
}

TEST(Secure, APlaintextMainRobotGetsNothingFromASecureWorkerAndCompletesOnItsOwnCpu) {
  SecureWorkers secure(1);
  StatelessOptions options;
  options.endpoints = test::Endpoints(secure.workers);
  options.local_threads = 1;
  options.join_wait = 500ms;
  auto backend = MakeBackend(options);
  test::ExpectSameRun(Classical(), test::Run(*backend, Frames(), Options()));
  const nlohmann::json accounting = backend->AccountingJson();
  EXPECT_EQ(accounting["workers"][0].value("particles_matched", 0.0), 0.0) << accounting;
}

// Keeps what is logged, for a test to read.
class KeptLog final : public spdlog::sinks::base_sink<std::mutex> {
 public:
  std::string Text() {
    std::lock_guard lock(text_mutex_);
    return text_;
  }

 protected:
  void sink_it_(const spdlog::details::log_msg& message) override {
    std::lock_guard lock(text_mutex_);
    text_.append(message.payload.data(), message.payload.size());
    text_ += '\n';
  }
  void flush_() override {}

 private:
  std::mutex text_mutex_;
  std::string text_;
};

// An in-process secure worker whose log lines a test can read.
class LoggedWorker {
 public:
  explicit LoggedWorker(security::AllowList allowed)
      : key_(security::KeyPair::Generate()), sink_(std::make_shared<KeptLog>()) {
    spdlog::set_level(spdlog::level::info);
    spdlog::default_logger()->sinks().push_back(sink_);
    WorkerOptions options;
    options.endpoint = "tcp://127.0.0.1:*";
    options.security.own = key_;
    options.security.allowed = std::move(allowed);
    server_ = std::make_unique<WorkerServer>(options);
    thread_ = std::thread([this] { server_->Serve(stop_); });
  }
  ~LoggedWorker() {
    stop_ = true;
    thread_.join();
    server_.reset();
    auto& sinks = spdlog::default_logger()->sinks();
    sinks.erase(std::remove(sinks.begin(), sinks.end(), sink_), sinks.end());
  }
  const security::KeyPair& key() const { return key_; }
  std::string endpoint() const { return server_->endpoint(); }
  std::string Log() { return sink_->Text(); }

 private:
  security::KeyPair key_;
  std::shared_ptr<KeptLog> sink_;
  std::unique_ptr<WorkerServer> server_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// A DEALER to `worker`: CURVE with `own` (or plaintext without), sends one envelope of `run`
// and returns the reply if one comes within `timeout`.
std::optional<wire::Envelope> Ask(zmq::context_t& context, const LoggedWorker& worker,
                                  const security::KeyPair* own, wire::Envelope envelope,
                                  std::uint64_t run, std::chrono::milliseconds timeout) {
  zmq::socket_t socket = test::Socket(context, zmq::socket_type::dealer);
  if (own != nullptr) security::ConfigureCurveClient(socket, *own, worker.key().public_key());
  socket.connect(worker.endpoint());
  test::SendBytes(socket, test::Encoded(std::move(envelope), run));
  const std::vector<zmq::message_t> parts = test::ReceiveParts(socket, timeout);
  if (parts.empty()) return std::nullopt;
  return test::Decoded(parts.back(), run);
}

wire::Envelope PingEnvelope() {
  wire::Envelope envelope;
  envelope.mutable_ping()->set_nonce(7);
  return envelope;
}

TEST(Secure, UnknownAndPlaintextPeersGetNoReplyWithinThreeSecondsAndAreLogged) {
  const security::KeyPair allowed = security::KeyPair::Generate();
  LoggedWorker worker(security::AllowList({{allowed.public_key(), "main", {}}}));
  zmq::context_t context;
  const security::KeyPair stranger = security::KeyPair::Generate();
  const auto start = std::chrono::steady_clock::now();
  std::thread plaintext(
      [&] { EXPECT_FALSE(Ask(context, worker, nullptr, PingEnvelope(), 1, 3s)); });
  EXPECT_FALSE(Ask(context, worker, &stranger, PingEnvelope(), 1, 3s));
  plaintext.join();
  EXPECT_GE(std::chrono::steady_clock::now() - start, 3s);
  const std::string log = worker.Log();
  EXPECT_NE(log.find("refused a CURVE peer from 127.0.0.1 with key " + stranger.public_key().z85()),
            std::string::npos)
      << log;
  // The allowed key is answered (the check above could not pass by silence alone).
  const std::optional<wire::Envelope> pong = Ask(context, worker, &allowed, PingEnvelope(), 1, 3s);
  ASSERT_TRUE(pong && pong->has_pong());
}

TEST(Secure, ARunBelongsToTheKeyThatStartedIt) {
  const security::KeyPair first = security::KeyPair::Generate();
  const security::KeyPair second = security::KeyPair::Generate();
  LoggedWorker worker(security::AllowList(
      {{first.public_key(), "first", {}}, {second.public_key(), "second", {}}}));
  // `first` runs a Stateless main robot through the worker: the run is its.
  StatelessOptions options;
  options.endpoints = {worker.endpoint()};
  options.security.links.own = first;
  options.security.worker_keys = {worker.key().public_key()};
  auto backend = MakeBackend(options);
  std::vector<geometry::SensorFrame> frames = Frames();
  frames.resize(150);
  test::Run(*backend, frames, Options());
  EXPECT_GT(backend->AccountingJson()["workers"][0]["particles_matched"].get<double>(), 0.0);
  zmq::context_t context;
  EXPECT_FALSE(Ask(context, worker, &second, PingEnvelope(), backend->run_id(), 1s));
  EXPECT_NE(worker.Log().find("not from the key that started the run"), std::string::npos)
      << worker.Log();
  EXPECT_TRUE(Ask(context, worker, &second, PingEnvelope(), backend->run_id() + 1, 3s));
}

TEST(Secure, AWorkerCannotForgeAnotherMembersReplies) {
  SecureWorkers secure(2);
  StatefulOptions options = secure.Secure(StatefulOptions{});
  options.split = {6, 6};
  auto backend = MakeBackend(options);
  zmq::context_t context;
  bool forged = false;
  std::uint64_t rejected_before = 0;
  const test::RunRecord record = test::Run(*backend, Frames(), Options(), [&](std::size_t frame) {
    if (frame != kFrames / 2) return;
    // Worker 1's key pushes a reply in member 0's name to the main robot's PULL.
    zmq::socket_t push = test::Socket(context, zmq::socket_type::push);
    security::ConfigureCurveClient(push, secure.keys.worker_key(1), secure.main.public_key());
    push.connect(backend->ReplyEndpoint());
    wire::Envelope reply;
    reply.mutable_work_reply()->set_member(0);
    reply.mutable_work_reply()->set_step(1);
    rejected_before = RejectedFrames();
    test::SendBytes(push, test::Encoded(reply, backend->run_id()));
    std::this_thread::sleep_for(300ms);
    forged = true;
  });
  ASSERT_TRUE(forged);
  test::ExpectSameRun(Classical(), record);
  EXPECT_GE(RejectedFrames(), rejected_before + 1);
}

// How many of the processed scans' stamps (8-byte doubles, as every LaserScan on the wire carries
// them) appear in what went over the link.
int StampsSeen(const std::string& captured, const std::vector<geometry::SensorFrame>& frames) {
  int seen = 0;
  for (const geometry::SensorFrame& frame : frames) {
    const std::string bytes(reinterpret_cast<const char*>(&frame.scan.stamp), sizeof(double));
    seen += captured.find(bytes) != std::string::npos ? 1 : 0;
  }
  return seen;
}

TEST(Secure, ACaptureOfASecureRunHoldsNoScanValues) {
  std::vector<geometry::SensorFrame> frames = Frames();
  frames.resize(200);
  for (bool curve : {false, true}) {
    SecureWorkers secure(1);
    std::vector<WorkerProcess> plaintext;
    if (!curve) plaintext.push_back(test::SpawnWorker());
    const std::string target = curve ? secure.workers[0].endpoint() : plaintext[0].endpoint();
    dgmap::testing::TcpRelay relay("127.0.0.1", static_cast<int>(EndpointPort(target)),
                                   {.capture_bytes = std::size_t{64} << 20});
    StatelessOptions options = secure.Secure(StatelessOptions{});
    options.endpoints = {relay.endpoint()};
    if (!curve) options.security = {};
    auto backend = MakeBackend(options);
    test::Run(*backend, frames, Options());
    const std::string captured = relay.Captured();
    ASSERT_GT(captured.size(), 10000U);
    const int seen = StampsSeen(captured, frames);
    if (curve)
      EXPECT_EQ(seen, 0) << "scan stamps in the clear over CURVE";
    else
      EXPECT_GE(seen, 3) << "the check would not see plaintext scans";
  }
}

}  // namespace
}  // namespace dgmap::transport
