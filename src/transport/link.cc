#include "transport/link.h"

#include "transport/distributed_backend.h"

#include <sys/eventfd.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cerrno>
#include <random>

#include <zmq_addon.hpp>

namespace dgmap::transport {

void MainSecurity::Check(std::size_t endpoints) const {
  if (links.curve() && worker_keys.size() != endpoints)
    throw std::invalid_argument(std::to_string(worker_keys.size()) + " worker keys for " +
                                std::to_string(endpoints) + " workers");
  if (!links.curve() && !worker_keys.empty())
    throw std::invalid_argument("worker keys without a key pair of our own");
}

MainBackend::MainBackend(std::string architecture, const std::vector<std::string>& endpoints,
                         const MainSecurity& security, const DecodeLimits& limits,
                         int local_threads)
    : endpoints_(endpoints),
      run_id_((security.Check(endpoints.size()), FreshIdentifier())),
      accounting(architecture, endpoints),
      pool(std::make_unique<filter::ThreadPool>(std::max(0, local_threads))) {
  for (std::size_t m = 0; m < endpoints.size(); ++m) {
    controls.emplace_back(context, zmq::socket_type::dealer,
                          architecture + " control " + endpoints[m], limits, run_id_);
    controls.back().Charge(&accounting, static_cast<int>(m));
    if (security.links.curve())
      controls.back().UseCurveClient(*security.links.own, security.worker_keys[m]);
  }
}

void MainBackend::StartIdle(std::chrono::milliseconds heartbeat) {
  idle_.emplace(heartbeat, [this] { Turn(/*idle=*/true); });
}

void MainBackend::Close() {
  {
    const auto hold = Hold();
    wire::Envelope goodbye;
    goodbye.mutable_end_session();
    for (std::size_t m = 0; m < controls.size(); ++m)
      if (Live(m)) controls[m].Send(goodbye);
  }
  idle_.reset();
  pool.reset();
}

void MainBackend::JoinWorkers(std::chrono::milliseconds wait) {
  for (std::size_t m = 0; m < controls.size(); ++m)
    controls[m].Connect(endpoints_[m], /*immediate=*/true);
  const auto deadline = std::chrono::steady_clock::now() + wait;
  auto all_live = [this] {
    for (std::size_t m = 0; m < controls.size(); ++m)
      if (!Live(m)) return false;
    return true;
  };
  while (std::chrono::steady_clock::now() < deadline && !all_live()) Turn(/*idle=*/false);
}

void MainBackend::ForEach(std::size_t count, const std::function<void(std::size_t)>& body) {
  if (pool->threads() == 0) return filter::MatchingBackend::ForEach(count, body);
  pool->ForEach(count, body);
}

nlohmann::json MainBackend::AccountingJson() const {
  const auto hold = Hold();
  nlohmann::json json = accounting.ToJson();
  json["run_id"] = run_id_;
  AddJson(json);
  return json;
}

std::string MemberTopic(std::uint32_t member) {
  std::string topic = "m";  // (not "m" + …: GCC 12 warns falsely about that, -Wrestrict)
  topic += std::to_string(member);
  topic += '.';
  return topic;
}

Link::Link(zmq::context_t& context, zmq::socket_type type, std::string name,
           const DecodeLimits& limits, std::uint64_t run)
    : context_(&context), type_(type), name_(std::move(name)), limits_(limits), run_(run) {
  Open();
}

namespace {
std::mutex liveness_mutex;
LinkLiveness liveness;
}  // namespace

void Link::SetLiveness(const LinkLiveness& new_liveness) {
  std::lock_guard lock(liveness_mutex);
  liveness = new_liveness;
}

void Link::UseCurveServer(const security::ZapAuthenticator& zap, const security::KeyPair& own) {
  if (&zap.context() != context_)
    throw std::logic_error("Link " + name_ + ": the ZAP handler is on another context");
  zap_ = &zap;
  own_key_ = own;
  server_key_.reset();
  Open();
}

void Link::UseCurveClient(const security::KeyPair& own, const security::PublicKey& server) {
  zap_ = nullptr;
  own_key_ = own;
  server_key_ = server;
  Open();
}

void Link::Open() {
  // A CURVE server only through OpenCurveServer: it refuses to make one without a running ZAP
  // handler (libzmq would accept every client key then).
  socket_ = zap_ != nullptr ? security::OpenCurveServer(*zap_, type_, *own_key_)
                            : zmq::socket_t(*context_, type_);
  if (server_key_) security::ConfigureCurveClient(socket_, *own_key_, *server_key_);
  LinkLiveness alive;
  {
    std::lock_guard lock(liveness_mutex);
    alive = liveness;
  }
  socket_.set(zmq::sockopt::heartbeat_ivl, static_cast<int>(alive.heartbeat_interval.count()));
  socket_.set(zmq::sockopt::heartbeat_timeout, static_cast<int>(alive.heartbeat_timeout.count()));
  socket_.set(zmq::sockopt::heartbeat_ttl, static_cast<int>(alive.heartbeat_timeout.count()));
  socket_.set(zmq::sockopt::tcp_keepalive, 1);
  socket_.set(zmq::sockopt::tcp_keepalive_idle, alive.keepalive_idle_seconds);
  socket_.set(zmq::sockopt::tcp_keepalive_intvl, 2);
  socket_.set(zmq::sockopt::tcp_keepalive_cnt, 3);
  socket_.set(zmq::sockopt::linger, 0);  // a closed socket never blocks the process
  socket_.set(zmq::sockopt::maxmsgsize, static_cast<std::int64_t>(limits_.max_message_bytes));
  socket_.set(zmq::sockopt::sndhwm, limits_.send_queue);
  socket_.set(zmq::sockopt::rcvhwm, limits_.receive_queue);
  // Reconnect quickly to a worker that restarts, but do not hammer a dead address.
  socket_.set(zmq::sockopt::reconnect_ivl, 100);
  socket_.set(zmq::sockopt::reconnect_ivl_max, 500);
}

void Link::Connect(const std::string& endpoint, bool immediate) {
  connected_ = endpoint;
  immediate_ = immediate;
  socket_.set(zmq::sockopt::immediate, immediate ? 1 : 0);
  socket_.connect(endpoint);
}

void Link::Reopen() {
  Open();
  if (!connected_.empty()) Connect(connected_, immediate_);
}

bool Link::Send(wire::Envelope& envelope, std::string_view route, std::span<const int> charged) {
  envelope.set_protocol_version(kProtocolVersion);
  if (run_ != 0) envelope.set_run_id(run_);
  envelope.set_sequence(++sequence_);
  const std::string bytes = envelope.SerializeAsString();
  try {
    if (!route.empty() &&
        !socket_.send(zmq::buffer(route), zmq::send_flags::dontwait | zmq::send_flags::sndmore))
      return false;
    if (!socket_.send(zmq::buffer(bytes), zmq::send_flags::dontwait)) return false;
  } catch (const zmq::error_t&) {
    return false;  // EHOSTUNREACH and the like: the peer is gone
  }
  if (accounting_ != nullptr) {
    if (charged.empty()) accounting_->Sent(member_, KindName(envelope), bytes.size());
    for (int member : charged) accounting_->Sent(member, KindName(envelope), bytes.size());
  }
  return true;
}

Link::Reception Link::Receive(Frame& frame) {
  std::vector<zmq::message_t> parts;
  try {
    if (!zmq::recv_multipart(socket_, std::back_inserter(parts), zmq::recv_flags::dontwait))
      return Reception::kNothing;
  } catch (const zmq::error_t& error) {
    if (error.num() == EINTR) return Reception::kNothing;
    throw;
  }
  const std::size_t expected =
      type_ == zmq::socket_type::router || type_ == zmq::socket_type::sub ? 2 : 1;
  zmq::message_t& body = parts.back();
  frame.bytes = body.size();
  frame.route = expected == 2 ? parts.front().to_string() : std::string();
  try {
    frame.peer_address = body.gets("Peer-Address");
  } catch (const zmq::error_t&) {
    frame.peer_address.clear();  // not over tcp
  }
  frame.peer_key = security::AuthenticatedKey(body).value_or(std::string());
  const bool valid = Guarded(name_, [&] {
    if (parts.size() != expected)
      throw DecodeError("a message of " + std::to_string(parts.size()) + " parts");
    if (body.size() > limits_.max_message_bytes || body.size() == 0)
      throw DecodeError("a frame of " + std::to_string(body.size()) + " bytes");
    // ParseFromArray rejects truncated and malformed input (it never reads past the size).
    if (!frame.envelope.ParseFromArray(body.data(), static_cast<int>(body.size())))
      throw DecodeError("not a wire::Envelope (" + std::to_string(body.size()) + " bytes)");
    Validate(frame.envelope, limits_);
    if (run_ != 0 && frame.envelope.run_id() != run_)
      throw DecodeError("a " + std::string(KindName(frame.envelope)) + " of run " +
                        std::to_string(frame.envelope.run_id()) + ", not of this run");
  });
  if (!valid) return Reception::kRejected;
  if (accounting_ != nullptr && member_ != Accounting::kLocal)
    accounting_->Received(member_, KindName(frame.envelope), frame.bytes);
  return Reception::kMessage;
}

void Poll(std::vector<zmq::pollitem_t>& items, std::chrono::milliseconds timeout) {
  try {
    zmq::poll(items.data(), items.size(), timeout);
  } catch (const zmq::error_t& error) {
    if (error.num() != EINTR) throw;  // a signal (SIGINT, SIGCHLD…): the caller looks again
    for (zmq::pollitem_t& item : items) item.revents = 0;
  }
}

Inbox::Inbox() : fd_(eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC)) {
  if (fd_ < 0) throw std::runtime_error("eventfd failed");
}

Inbox::~Inbox() { close(fd_); }

void Inbox::Post(std::function<void()> then) {
  {
    std::lock_guard lock(mutex_);
    posted_.push_back(std::move(then));
  }
  const std::uint64_t one = 1;
  [[maybe_unused]] const ssize_t written = write(fd_, &one, sizeof one);
}

void Inbox::RunAll() {
  std::uint64_t count = 0;
  [[maybe_unused]] const ssize_t read_bytes = read(fd_, &count, sizeof count);
  std::vector<std::function<void()>> posted;
  {
    std::lock_guard lock(mutex_);
    posted.swap(posted_);
  }
  for (auto& then : posted) then();
}

IdleTurns::IdleTurns(std::chrono::milliseconds interval, std::function<void()> turn) {
  if (interval.count() <= 0) return;
  const auto wake = std::max(interval / 4, std::chrono::milliseconds(10));
  thread_ = std::thread([this, wake, turn = std::move(turn)] {
    std::unique_lock stop_lock(stop_mutex_);
    while (!wake_.wait_for(stop_lock, wake, [this] { return stop_; })) {
      const std::unique_lock lock(mutex_, std::try_to_lock);  // not while a call runs
      if (lock) Guarded("idle turn", turn);
    }
  });
}

IdleTurns::~IdleTurns() {
  {
    std::lock_guard lock(stop_mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

std::uint32_t EndpointPort(std::string_view endpoint) {
  return static_cast<std::uint32_t>(
      std::stoul(std::string(endpoint.substr(endpoint.rfind(':') + 1))));
}

wire::WorkerLoad ProcessLoad(double busy_seconds) {
  static const auto start = std::chrono::steady_clock::now();
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  wire::WorkerLoad load;
  load.set_busy_seconds(busy_seconds);
  load.set_cpu_seconds(static_cast<double>(usage.ru_utime.tv_sec + usage.ru_stime.tv_sec) +
                       1e-6 * static_cast<double>(usage.ru_utime.tv_usec + usage.ru_stime.tv_usec));
  load.set_wall_seconds(
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  return load;
}

std::uint64_t FreshIdentifier() {
  std::random_device device;
  std::uint64_t id = (static_cast<std::uint64_t>(device()) << 32) ^ device();
  id ^= static_cast<std::uint64_t>(getpid()) << 17;
  id ^= static_cast<std::uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count());
  return id == 0 ? 1 : id;
}

}  // namespace dgmap::transport
