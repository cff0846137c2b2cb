// The ZAP handler over tcp://127.0.0.1 with raw cppzmq sockets: an allowed key is served and its
// messages carry the key; an unknown key and a plaintext client get no reply within 3 s and the
// refusal is logged; a client talks only to the server whose key it was given; without a handler
// libzmq accepts anyone (why OpenCurveServer insists on one); malformed ZAP requests are refused;
// a packet capture of a CURVE exchange holds no plaintext.

#include "security/zap_authenticator.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <iterator>
#include <mutex>
#include <sstream>
#include <thread>
#include <vector>

#include <zmq_addon.hpp>

#include "testing/temporary_directory.h"

namespace dgmap::security {
namespace {

using std::chrono::milliseconds;
constexpr milliseconds kNoReplyWait{3000};

AllowList Allow(const KeyPair& pair, const std::string& name) {
  return AllowList({{pair.public_key(), name, name + ".pub"}});
}

std::string LastEndpoint(const zmq::socket_t& socket) {
  return socket.get(zmq::sockopt::last_endpoint);
}

// Waits up to `timeout` for a message on `socket`; its parts, or nothing.
std::optional<std::vector<zmq::message_t>> Receive(zmq::socket_t& socket, milliseconds timeout) {
  zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
  if (zmq::poll(&item, 1, timeout) <= 0) return std::nullopt;
  std::vector<zmq::message_t> parts;
  if (!zmq::recv_multipart(socket, std::back_inserter(parts), zmq::recv_flags::dontwait))
    return std::nullopt;
  return parts;
}

zmq::socket_t Client(zmq::context_t& context, const std::string& endpoint,
                     const KeyPair* own = nullptr, const PublicKey* server = nullptr) {
  zmq::socket_t socket(context, zmq::socket_type::dealer);
  socket.set(zmq::sockopt::linger, 0);
  if (own != nullptr) ConfigureCurveClient(socket, *own, *server);
  socket.connect(endpoint);
  return socket;
}

// Collects spdlog's output and the handler's decisions for one test.
class ZapTest : public ::testing::Test {
 protected:
  void SetUp() override {
    previous_ = spdlog::default_logger();
    auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(log_);
    spdlog::set_default_logger(std::make_shared<spdlog::logger>("test", sink));
  }
  void TearDown() override { spdlog::set_default_logger(previous_); }

  ZapAuthenticator::Observer Recorder() {
    return [this](const ZapDecision& decision) {
      const std::lock_guard lock(mutex_);
      decisions_.push_back(decision);
    };
  }
  std::vector<ZapDecision> Decisions() {
    const std::lock_guard lock(mutex_);
    return decisions_;
  }
  std::string Log() {
    spdlog::default_logger()->flush();
    return log_.str();
  }

  const KeyPair server_key_ = KeyPair::Generate();
  const KeyPair allowed_key_ = KeyPair::Generate();
  const KeyPair unknown_key_ = KeyPair::Generate();

 private:
  std::shared_ptr<spdlog::logger> previous_;
  std::ostringstream log_;
  std::mutex mutex_;
  std::vector<ZapDecision> decisions_;
};

TEST_F(ZapTest, AllowedKeyIsServedAndItsMessagesCarryTheKey) {
  zmq::context_t context;
  ZapAuthenticator authenticator(context, Allow(allowed_key_, "robot_a"), Recorder());
  zmq::socket_t server =
      OpenCurveServer(authenticator, zmq::socket_type::router, server_key_);
  server.bind("tcp://127.0.0.1:*");
  zmq::socket_t client =
      Client(context, LastEndpoint(server), &allowed_key_, &server_key_.public_key());
  client.send(zmq::str_buffer("ping"));

  auto request = Receive(server, kNoReplyWait);
  ASSERT_TRUE(request.has_value());
  ASSERT_EQ(request->size(), 2u);
  EXPECT_EQ((*request)[1].to_string(), "ping");
  EXPECT_EQ(AuthenticatedKey((*request)[1]), allowed_key_.public_key().z85());
  EXPECT_EQ(std::string((*request)[1].gets("X-Key-Name")), "robot_a");
  server.send((*request)[0], zmq::send_flags::sndmore);
  server.send(zmq::str_buffer("pong"));
  auto reply = Receive(client, kNoReplyWait);
  ASSERT_TRUE(reply.has_value());
  EXPECT_EQ((*reply)[0].to_string(), "pong");
  // A plaintext socket's messages carry no key.
  EXPECT_EQ(AuthenticatedKey((*reply)[0]), std::nullopt);

  const std::vector<ZapDecision> decisions = Decisions();
  ASSERT_EQ(decisions.size(), 1u);
  EXPECT_TRUE(decisions[0].accepted);
  EXPECT_EQ(decisions[0].address, "127.0.0.1");
  EXPECT_EQ(decisions[0].key_name, "robot_a");
  EXPECT_EQ(authenticator.counters().accepted, 1u);
  EXPECT_NE(Log().find("security: accepted robot_a (" + allowed_key_.public_key().z85() +
                       ") from 127.0.0.1"),
            std::string::npos)
      << Log();
}

TEST_F(ZapTest, UnknownKeyAndPlaintextClientGetNoReplyAndTheRefusalIsLogged) {
  zmq::context_t context;
  ZapAuthenticator authenticator(context, Allow(allowed_key_, "robot_a"), Recorder());
  zmq::socket_t server =
      OpenCurveServer(authenticator, zmq::socket_type::router, server_key_);
  server.bind("tcp://127.0.0.1:*");
  zmq::socket_t unknown =
      Client(context, LastEndpoint(server), &unknown_key_, &server_key_.public_key());
  zmq::socket_t plaintext = Client(context, LastEndpoint(server));
  unknown.send(zmq::str_buffer("ping from an unknown key"));
  plaintext.send(zmq::str_buffer("ping in plaintext"));

  // Both wait at once: one 3 s window for the two clients and the server.
  const auto start = std::chrono::steady_clock::now();
  std::vector<zmq::pollitem_t> items = {{unknown.handle(), 0, ZMQ_POLLIN, 0},
                                        {plaintext.handle(), 0, ZMQ_POLLIN, 0},
                                        {server.handle(), 0, ZMQ_POLLIN, 0}};
  EXPECT_EQ(zmq::poll(items, kNoReplyWait), 0) << "someone got a message";
  EXPECT_GE(std::chrono::steady_clock::now() - start, kNoReplyWait - milliseconds(50));

  const std::vector<ZapDecision> decisions = Decisions();
  ASSERT_GE(decisions.size(), 1u);  // libzmq retries the handshake after a reconnect interval
  for (const ZapDecision& decision : decisions) {
    EXPECT_FALSE(decision.accepted);
    EXPECT_EQ(decision.mechanism, "CURVE");
    EXPECT_EQ(decision.address, "127.0.0.1");
    EXPECT_EQ(decision.key, unknown_key_.public_key().z85());
    EXPECT_EQ(decision.reason, "key not in the allow-list");
  }
  EXPECT_EQ(authenticator.counters().accepted, 0u);
  // The plaintext client never reaches the handler: ZMTP refuses a NULL peer of a CURVE server
  // in the handshake (the mechanisms differ), before any message.
  EXPECT_NE(Log().find("security: refused a CURVE peer from 127.0.0.1 with key " +
                       unknown_key_.public_key().z85() + ": key not in the allow-list"),
            std::string::npos)
      << Log();
}

TEST_F(ZapTest, ClientTalksOnlyToTheServerWhoseKeyItWasGiven) {
  zmq::context_t context;
  ZapAuthenticator authenticator(context, Allow(allowed_key_, "robot_a"), Recorder());
  const KeyPair impostor = KeyPair::Generate();
  zmq::socket_t server = OpenCurveServer(authenticator, zmq::socket_type::router, impostor);
  server.bind("tcp://127.0.0.1:*");
  zmq::socket_t client =
      Client(context, LastEndpoint(server), &allowed_key_, &server_key_.public_key());
  client.send(zmq::str_buffer("ping"));
  EXPECT_FALSE(Receive(server, milliseconds(1000)).has_value());
  // The impostor cannot open the client's first handshake box, so no ZAP request is even made.
  EXPECT_TRUE(Decisions().empty());
}

// Why OpenCurveServer requires a running handler: with none bound, libzmq lets every client of a
// CURVE server in.
TEST_F(ZapTest, WithoutAHandlerLibzmqAcceptsAnyKey) {
  zmq::context_t context;
  zmq::socket_t server(context, zmq::socket_type::router);
  server.set(zmq::sockopt::curve_server, true);
  server.set(zmq::sockopt::curve_secretkey, server_key_.secret_z85());
  server.bind("tcp://127.0.0.1:*");
  zmq::socket_t client =
      Client(context, LastEndpoint(server), &unknown_key_, &server_key_.public_key());
  client.send(zmq::str_buffer("ping"));
  EXPECT_TRUE(Receive(server, kNoReplyWait).has_value());
}

TEST_F(ZapTest, OneHandlerPerContextAndNoneWithAnEmptyAllowList) {
  zmq::context_t context;
  EXPECT_THROW(ZapAuthenticator(context, AllowList()), KeyError);
  ZapAuthenticator first(context, Allow(allowed_key_, "robot_a"));
  EXPECT_TRUE(first.running());
  EXPECT_THROW(ZapAuthenticator(context, Allow(allowed_key_, "robot_a")), zmq::error_t);
  EXPECT_TRUE(first.running());
}

// ZAP requests written by hand: the handler answers every one and accepts only a well-formed
// CURVE request with an allowed key.
TEST_F(ZapTest, MalformedOrNonCurveRequestsAreRefused) {
  zmq::context_t context;
  ZapAuthenticator authenticator(context, Allow(allowed_key_, "robot_a"), Recorder());
  zmq::socket_t request(context, zmq::socket_type::req);
  request.set(zmq::sockopt::linger, 0);
  request.connect(kZapEndpoint);
  std::string raw(32, '\0');
  ASSERT_NE(zmq_z85_decode(reinterpret_cast<std::uint8_t*>(raw.data()),
                           allowed_key_.public_key().z85().c_str()),
            nullptr);
  const auto ask = [&](const std::vector<std::string>& frames) {
    for (std::size_t i = 0; i < frames.size(); ++i) {
      request.send(zmq::buffer(frames[i]),
                   i + 1 < frames.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
    }
    auto reply = Receive(request, kNoReplyWait);
    EXPECT_TRUE(reply.has_value());
    if (!reply || reply->size() != 6) return std::string("no reply");
    EXPECT_EQ((*reply)[1].to_string(), frames.size() > 1 ? frames[1] : "");
    return (*reply)[2].to_string() + " " + (*reply)[4].to_string();
  };
  const std::string key = allowed_key_.public_key().z85();
  EXPECT_EQ(ask({"1.0", "7", "dgmap", "10.0.0.9", "", "CURVE", raw}), "200 " + key);
  EXPECT_EQ(ask({"garbage"}), "500 ");
  EXPECT_EQ(ask({"2.0", "8", "dgmap", "10.0.0.9", "", "CURVE", raw}), "500 ");
  EXPECT_EQ(ask({"1.0", "9", "dgmap", "10.0.0.9", "", "NULL"}), "400 ");
  EXPECT_EQ(ask({"1.0", "10", "dgmap", "10.0.0.9", "", "PLAIN", "user", "password"}), "400 ");
  EXPECT_EQ(ask({"1.0", "11", "dgmap", "10.0.0.9", "", "CURVE", raw.substr(0, 31)}), "400 ");
  EXPECT_EQ(ask({"1.0", "12", "dgmap", "10.0.0.9", "", "CURVE", raw, "extra"}), "400 ");
  EXPECT_EQ(ask({"1.0", "13", "dgmap", "10.0.0.9", "", "CURVE"}), "400 ");
  // Still answering after all that.
  EXPECT_EQ(ask({"1.0", "14", "dgmap", "10.0.0.9", "", "CURVE", raw}), "200 " + key);
  const ZapCounters counters = authenticator.counters();
  EXPECT_EQ(counters.accepted, 2u);
  EXPECT_EQ(counters.refused, 7u);
  EXPECT_EQ(counters.malformed, 2u);
}

// tcpdump on lo, filtered to one port, while `exchange` runs; the captured bytes.
class PortCapture {
 public:
  explicit PortCapture(int port)
      : file_((directory_ / "capture").string()), said_(file_ + ".log") {
    pid_ = fork();
    if (pid_ == 0) {
      // tcpdump's messages go to a file: a pipe closed early would end it with SIGPIPE.
      const int log = open(said_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
      dup2(log, STDERR_FILENO);
      signal(SIGTERM, SIG_DFL);  // a parent may have ignored it
      const std::string filter = "tcp port " + std::to_string(port);
      execlp("tcpdump", "tcpdump", "-i", "lo", "-U", "--immediate-mode", "-n", "-s", "0", "-w",
             (file_ + ".pcap").c_str(), filter.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    // tcpdump says "listening on lo" once the capture runs.
    for (int i = 0; i < 500 && Said().find("listening on") == std::string::npos; ++i)
      std::this_thread::sleep_for(milliseconds(10));
    if (Said().find("listening on") == std::string::npos)
      throw std::runtime_error("tcpdump did not start: " + Said());
  }
  // Stops the capture and returns the file's bytes.
  std::string Finish() {
    std::this_thread::sleep_for(milliseconds(300));  // the last packets reach the file (-U)
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return ReadAll(file_ + ".pcap");
  }
  ~PortCapture() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    std::remove((file_ + ".pcap").c_str());
    std::remove(said_.c_str());
  }

 private:
  static std::string ReadAll(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  }
  std::string Said() const { return ReadAll(said_); }

  ::dgmap::testing::TemporaryDirectory directory_{"dgmap_capture"};  // first: file_ is made from it
  std::string file_;
  std::string said_;
  pid_t pid_ = -1;
};

bool CanCapture() { return geteuid() == 0 && system("command -v tcpdump >/dev/null") == 0; }

int PortOf(const std::string& endpoint) { return std::stoi(endpoint.substr(endpoint.rfind(':') + 1)); }

// Sends a payload full of a marker from client to server and back, CURVE or plaintext, while
// capturing the port; returns the capture.
std::string CapturedExchange(bool curve, const KeyPair& server_key, const KeyPair& client_key) {
  zmq::context_t context;
  std::optional<ZapAuthenticator> authenticator;
  zmq::socket_t server;
  if (curve) {
    authenticator.emplace(context, Allow(client_key, "robot_a"));
    server = OpenCurveServer(*authenticator, zmq::socket_type::router, server_key);
  } else {
    server = zmq::socket_t(context, zmq::socket_type::router);
  }
  server.set(zmq::sockopt::linger, 0);
  server.bind("tcp://127.0.0.1:*");
  const std::string endpoint = LastEndpoint(server);
  PortCapture capture(PortOf(endpoint));
  zmq::socket_t client = curve ? Client(context, endpoint, &client_key, &server_key.public_key())
                               : Client(context, endpoint);
  std::string payload;
  for (int i = 0; i < 200; ++i) payload += "DGMAP-SCAN-VALUES-1.2345-";
  client.send(zmq::buffer(payload));
  auto request = Receive(server, kNoReplyWait);
  EXPECT_TRUE(request.has_value());
  if (request) {
    EXPECT_EQ((*request)[1].to_string(), payload);
    server.send((*request)[0], zmq::send_flags::sndmore);
    server.send(zmq::buffer(payload));
    EXPECT_TRUE(Receive(client, kNoReplyWait).has_value());
  }
  client.close();
  server.close();
  return capture.Finish();
}

TEST_F(ZapTest, CaptureOfACurveExchangeHoldsNoPlaintext) {
  if (!CanCapture()) GTEST_SKIP() << "needs root and tcpdump (scripts/install-deps installs it)";
  constexpr std::string_view kMarker = "DGMAP-SCAN-VALUES";
  // The control: in plaintext the capture holds the marker, so the capture does see payloads.
  const std::string plain = CapturedExchange(false, server_key_, allowed_key_);
  EXPECT_NE(plain.find(kMarker), std::string::npos) << "the capture missed the plaintext run";
  const std::string secure = CapturedExchange(true, server_key_, allowed_key_);
  // Both directions' 5 kB payloads were captured (encrypted), and no trace of the text.
  EXPECT_GT(secure.size(), 2 * 5000u);
  EXPECT_EQ(secure.find(kMarker), std::string::npos);
  EXPECT_EQ(secure.find("SCAN"), std::string::npos);
}

}  // namespace
}  // namespace dgmap::security
