#pragma once
// The ZeroMQ authentication handler (ZAP, RFC 27) of a process, and the CURVE options of its
// sockets.
//
// libzmq asks the handler bound at inproc://zeromq.zap.01 on a socket's context whether to accept
// each peer that connects to a CURVE server socket; when no handler is bound it accepts every
// client. So a process with CURVE servers must start a ZapAuthenticator on their context first, and
// the servers are made only by OpenCurveServer, which refuses to run without a
// running handler (fail closed). The handler accepts only the CURVE mechanism with a client key on
// its allow-list, and logs each refusal with the peer's address and key. Every message received
// from an accepted peer carries the peer's public key (Z85) as its "User-Id" property and the key's
// name as "X-Key-Name": see AuthenticatedKey.
//
// Lifetime: sockets configured as CURVE servers must be closed before the authenticator is
// destroyed (a handshake while none is bound would be accepted by libzmq).

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include <zmq.hpp>

#include "security/curve_keys.h"

namespace dgmap::security {

inline constexpr const char* kZapEndpoint = "inproc://zeromq.zap.01";
inline constexpr const char* kZapDomain = "dgmap";

// What the handler decided about one connecting peer.
struct ZapDecision {
  bool accepted = false;
  std::string address;    // the peer's IP address as libzmq reports it ("127.0.0.1")
  std::string mechanism;  // "CURVE", "NULL", "PLAIN"
  std::string key;        // the client's public key in Z85 ("" for other mechanisms)
  std::string key_name;   // the allow-list's name for it ("" when refused)
  std::string reason;     // why it was refused
};

struct ZapCounters {
  std::uint64_t accepted = 0;
  std::uint64_t refused = 0;
  std::uint64_t malformed = 0;  // requests that break RFC 27 (answered 500 when possible)
};

class ZapAuthenticator {
 public:
  using Observer = std::function<void(const ZapDecision&)>;

  // Binds kZapEndpoint on `context` and starts the handler thread. Throws KeyError for an empty
  // allow-list and zmq::error_t when the endpoint is taken (a second handler on one context).
  // `observer`, when given, is called on the handler thread for every decision (tests, counters).
  ZapAuthenticator(zmq::context_t& context, AllowList allowed, Observer observer = {});
  ~ZapAuthenticator();
  ZapAuthenticator(const ZapAuthenticator&) = delete;
  ZapAuthenticator& operator=(const ZapAuthenticator&) = delete;

  // True while the handler thread answers requests.
  bool running() const { return running_.load(); }
  zmq::context_t& context() const { return context_; }
  const AllowList& allowed() const { return allowed_; }
  ZapCounters counters() const;

 private:
  void Serve();
  ZapDecision Decide(const std::vector<zmq::message_t>& request) const;
  void Log(const ZapDecision& decision);

  zmq::context_t& context_;
  const AllowList allowed_;
  const Observer observer_;
  zmq::socket_t socket_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> running_{false};
  mutable std::mutex counters_mutex_;
  ZapCounters counters_;
  // Refusal log lines are rate-limited (a flood of handshakes must not flood the log): at most
  // kRefusalLinesPerSecond a second; the next line written says how many were left out.
  std::chrono::steady_clock::time_point log_window_start_{};
  int log_lines_in_window_ = 0;
  std::uint64_t refusals_not_logged_ = 0;
  std::thread thread_;
};

// A new socket of `type` on the authenticator's context, made a CURVE server with `own` key and
// ZAP domain kZapDomain (set the link's other options, then bind or connect). Throws
// std::logic_error when the authenticator is not running: then nothing would check the clients.
zmq::socket_t OpenCurveServer(const ZapAuthenticator& authenticator, zmq::socket_type type,
                              const KeyPair& own);

// Makes `socket` a CURVE client with `own` key pair that talks only to the server holding
// `server`'s secret key. Call it before connect.
void ConfigureCurveClient(zmq::socket_t& socket, const KeyPair& own, const PublicKey& server);

// The Z85 public key of the peer a message came from, when it came over a CURVE server socket
// whose handler accepted it (the ZAP reply's user id); nothing for a plaintext socket.
std::optional<std::string> AuthenticatedKey(const zmq::message_t& message);

}  // namespace dgmap::security
