#pragma once
// The link layer. Every message a role sends or receives goes through a Link: it owns one ZeroMQ
// socket and does the envelope (protocol version, run, sequence), the encoding, the limits and
// the checks on receipt (validate.h), the byte accounting and the log of what it rejects. Also
// here: the topics of the Stateful broadcast, polling, and the process facts workers report.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include <spdlog/spdlog.h>
#include <zmq.hpp>

#include "filter/thread_pool.h"
#include "security/curve_keys.h"
#include "security/zap_authenticator.h"
#include "transport/accounting.h"
#include "transport/distributed_backend.h"
#include "transport/validate.h"

namespace dgmap::transport {

struct Frame {
  wire::Envelope envelope;
  std::size_t bytes = 0;
  std::string route;         // ROUTER: the sender's identity; SUB: the topic
  std::string peer_address;  // the sender's address as seen here (tcp), or ""
  std::string peer_key;      // CURVE servers: the sender's authenticated public key (Z85), or ""
};

// How long a link waits for a silent peer (every socket: ZMTP heartbeats and TCP keepalive). A
// peer that has sent nothing, not even a heartbeat, for `heartbeat_timeout` is disconnected (a
// SIGSTOPped process, a cut link); TCP keepalive finds a dead host under idle sockets.
struct LinkLiveness {
  std::chrono::milliseconds heartbeat_interval{1000};  // ZMQ_HEARTBEAT_IVL
  std::chrono::milliseconds heartbeat_timeout{5000};   // ZMQ_HEARTBEAT_TIMEOUT and _TTL
  int keepalive_idle_seconds = 10;                     // TCP_KEEPIDLE (then 3 probes 2 s apart)
};

// The Stateful broadcast's topics: one member's, and everybody's.
std::string MemberTopic(std::uint32_t member);
inline constexpr std::string_view kAllTopic = "all";

class Link {
 public:
  // run (not 0): envelopes sent get it, and a message of another run is rejected.
  Link(zmq::context_t& context, zmq::socket_type type, std::string name, const DecodeLimits& limits,
       std::uint64_t run = 0);

  void Bind(const std::string& endpoint) { socket_.bind(endpoint); }
  // CURVE (docs/SECURITY.md), before Bind: a server whose clients `zap` checks (it must outlive
  // the link); before Connect: a client that talks only to the holder of `server`'s secret key.
  void UseCurveServer(const security::ZapAuthenticator& zap, const security::KeyPair& own);
  void UseCurveClient(const security::KeyPair& own, const security::PublicKey& server);
  static void SetLiveness(const LinkLiveness& liveness);  // for the links opened afterwards
  // immediate: sends fail while no connection is up, instead of waiting in a queue.
  void Connect(const std::string& endpoint, bool immediate = false);
  void Subscribe(std::string_view topic) { socket_.set(zmq::sockopt::subscribe, topic); }
  // A fresh socket, connected again (Lazy Pirate: nothing late gets in). Not for SUB links.
  void Reopen();
  std::string LastEndpoint() const { return socket_.get(zmq::sockopt::last_endpoint); }
  // Bytes sent and received are charged to `member` of `accounting` by message kind.
  void Charge(Accounting* accounting, int member) { accounting_ = accounting, member_ = member; }

  // Stamps the envelope and sends it after `route` (ROUTER: identity, PUB: topic), if any,
  // without blocking; false when it cannot go now. `charged`: the members to charge instead.
  bool Send(wire::Envelope& envelope, std::string_view route = {},
            std::span<const int> charged = {});
  // Hands each message there is now (256 at most) to handle(frame), each in its own error
  // boundary; a malformed, oversized or foreign one is logged, and reported to rejected().
  template <typename Handle, typename Rejected = void (*)()>
  void Drain(
      Handle&& handle, Rejected&& rejected = [] {});

  zmq::pollitem_t PollItem() { return {socket_.handle(), 0, ZMQ_POLLIN, 0}; }
  const std::string& name() const { return name_; }

 private:
  enum class Reception { kNothing, kRejected, kMessage };
  Reception Receive(Frame& frame);
  void Open();

  zmq::context_t* context_;
  const security::ZapAuthenticator* zap_ = nullptr;
  std::optional<security::KeyPair> own_key_;
  std::optional<security::PublicKey> server_key_;
  zmq::socket_type type_;
  std::string name_;
  DecodeLimits limits_;
  std::uint64_t run_;
  zmq::socket_t socket_;
  std::string connected_;
  bool immediate_ = false;
  std::uint64_t sequence_ = 0;
  Accounting* accounting_ = nullptr;
  int member_ = Accounting::kLocal;
};

// Waits at most `timeout` until one of `items` is ready; a signal ends the wait early.
void Poll(std::vector<zmq::pollitem_t>& items, std::chrono::milliseconds timeout);

// The error boundary of one message: a DecodeError or any other exception from `handle` is
// logged against `where` and the message dropped; returns whether it went through.
template <typename Handle>
bool Guarded(std::string_view where, Handle&& handle) {
  try {
    handle();
    return true;
  } catch (const DecodeError& error) {
    LogRejected(where, error.what());
  } catch (const std::exception& error) {
    LogRejected(where, std::string("could not handle a message: ") + error.what());
  }
  return false;
}

template <typename Handle, typename Rejected>
void Link::Drain(Handle&& handle, Rejected&& rejected) {
  Frame frame;
  for (int i = 0; i < 256; ++i) {
    const Reception reception = Receive(frame);
    if (reception == Reception::kNothing) return;
    if (reception == Reception::kRejected) rejected();
    if (reception == Reception::kMessage) Guarded(name_, [&] { handle(frame); });
  }
}

// What tasks on other threads leave to the thread that polls the links (PollItem wakes it).
class Inbox {
 public:
  Inbox();
  ~Inbox();
  Inbox(const Inbox&) = delete;
  Inbox& operator=(const Inbox&) = delete;
  void Post(std::function<void()> then);
  void RunAll();
  zmq::pollitem_t PollItem() const { return {nullptr, fd_, ZMQ_POLLIN, 0}; }

 private:
  int fd_;  // an eventfd
  std::mutex mutex_;
  std::vector<std::function<void()>> posted_;
};

// Runs compute() on `pool`, then done(its result, its busy seconds) on the thread that polls
// `inbox`: how every loop hands matching to the process's threads.
template <typename Compute, typename Done>
void Offload(filter::ThreadPool& pool, Inbox& inbox, Compute compute, Done done) {
  pool.Post([&inbox, compute = std::move(compute), done = std::move(done)] {
    const auto start = std::chrono::steady_clock::now();
    auto result = compute();
    const double busy = Seconds(std::chrono::steady_clock::now() - start);
    inbox.Post([done, result = std::move(result), busy] { done(result, busy); });
  });
}

// The main robot's loop runs only inside the back end's calls; between them (a robot standing
// still processes no scans) this calls `turn` on a thread of its own every `interval` / 4, under
// the lock that each of the back end's calls holds (Hold), so that the sockets are used by one
// thread at a time (ZeroMQ allows that with a full barrier). interval 0: no thread.
class IdleTurns {
 public:
  IdleTurns(std::chrono::milliseconds interval, std::function<void()> turn);
  ~IdleTurns();
  IdleTurns(const IdleTurns&) = delete;
  IdleTurns& operator=(const IdleTurns&) = delete;
  std::unique_lock<std::mutex> Hold() const { return std::unique_lock(mutex_); }

 private:
  mutable std::mutex mutex_;
  std::mutex stop_mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  std::thread thread_;
};

// What both main-robot back ends are besides their protocol: the run and its accounting, a
// control link (DEALER) to each worker, plaintext or a CURVE client of its key, the local threads
// and the idle turns. Each public call of a derived class holds Hold().
class MainBackend : public DistributedBackend {
 public:
  // The main robot's other matching (the scans between updates) on the local threads, if any.
  void ForEach(std::size_t count, const std::function<void(std::size_t)>& body) override;
  nlohmann::json AccountingJson() const override;
  std::uint64_t run_id() const override { return run_id_; }

 protected:
  MainBackend(std::string architecture, const std::vector<std::string>& endpoints,
              const MainSecurity& security, const DecodeLimits& limits, int local_threads);
  virtual void Turn(bool idle) = 0;  // idle: between calls, on the idle thread
  virtual bool Live(std::size_t worker) const = 0;
  virtual void AddJson(nlohmann::json&) const {}  // the architecture's own figures
  // The last of a derived constructor: from now on Turn(true) runs between calls.
  void StartIdle(std::chrono::milliseconds heartbeat);
  // The first of a derived destructor: EndSession to the live workers (best effort), then the
  // idle turns and the local threads end (their tasks use the derived class's members).
  void Close();
  std::unique_lock<std::mutex> Hold() const { return idle_->Hold(); }
  // Connects the control links and turns until every worker is live or `wait` has passed: those
  // up now take part from the first scan, the others join when they answer.
  void JoinWorkers(std::chrono::milliseconds wait);

  const std::vector<std::string> endpoints_;
  const std::uint64_t run_id_;
  Accounting accounting;
  zmq::context_t context;
  std::vector<Link> controls;  // one per worker, in endpoint order
  Inbox inbox;
  std::unique_ptr<filter::ThreadPool> pool;

 private:
  std::optional<IdleTurns> idle_;
};

std::uint32_t EndpointPort(std::string_view endpoint);  // tcp://host:port → port

// What workers report: user + system CPU time of this process, and its age.
wire::WorkerLoad ProcessLoad(double busy_seconds);

// A 64-bit identifier that differs between runs and processes (run ids, worker instances).
std::uint64_t FreshIdentifier();

}  // namespace dgmap::transport
