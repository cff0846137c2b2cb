#include "security/zap_authenticator.h"

#include <spdlog/spdlog.h>

#include <cerrno>
#include <iterator>
#include <stdexcept>
#include <string_view>
#include <vector>

#include <zmq_addon.hpp>

namespace dgmap::security {
namespace {

constexpr std::string_view kZapVersion = "1.0";
constexpr std::chrono::milliseconds kStopCheck{50};
constexpr int kRefusalLinesPerSecond = 10;

// ZAP request frames (RFC 27), after REP has taken off the envelope.
enum RequestFrame : std::size_t {
  kVersion = 0,
  kRequestId,
  kDomain,
  kAddress,
  kIdentity,
  kMechanism,
  kCredentials,
};

std::string Text(const zmq::message_t& frame) { return frame.to_string(); }

// ZMTP metadata: per property a 1-byte name length, the name, a 4-byte big-endian value length
// and the value.
void AppendProperty(std::string& metadata, std::string_view name, std::string_view value) {
  metadata.push_back(static_cast<char>(name.size()));
  metadata.append(name);
  const auto length = static_cast<std::uint32_t>(value.size());
  for (int shift = 24; shift >= 0; shift -= 8) {
    metadata.push_back(static_cast<char>((length >> shift) & 0xff));
  }
  metadata.append(value);
}

}  // namespace

ZapAuthenticator::ZapAuthenticator(zmq::context_t& context, AllowList allowed, Observer observer)
    : context_(context),
      allowed_(std::move(allowed)),
      observer_(std::move(observer)),
      socket_(context, zmq::socket_type::rep) {
  if (allowed_.empty()) {
    throw KeyError("the ZAP handler needs at least one allowed public key");
  }
  socket_.set(zmq::sockopt::linger, 0);
  // Throws EADDRINUSE when another handler is bound on this context.
  socket_.bind(kZapEndpoint);
  running_ = true;
  // The socket moves to the handler thread here; the thread's start is the memory barrier ZeroMQ
  // asks for when a socket changes threads.
  thread_ = std::thread([this] { Serve(); });
}

ZapAuthenticator::~ZapAuthenticator() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  running_ = false;
  socket_.close();
}

ZapCounters ZapAuthenticator::counters() const {
  const std::lock_guard lock(counters_mutex_);
  return counters_;
}

void ZapAuthenticator::Serve() {
  while (!stop_.load()) {
    std::vector<zmq::message_t> request;
    try {
      zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
      if (zmq::poll(&item, 1, kStopCheck) <= 0) continue;
      if (!zmq::recv_multipart(socket_, std::back_inserter(request), zmq::recv_flags::dontwait))
        continue;
    } catch (const zmq::error_t& error) {
      if (error.num() == EINTR) continue;
      if (error.num() == ETERM) break;
      spdlog::error("security: ZAP handler: {}", error.what());
      continue;
    }
    // Every request gets a reply (REP's alternation, and libzmq waits for one): a request this
    // code cannot make sense of is refused.
    ZapDecision decision;
    bool malformed = false;
    try {
      decision = Decide(request);
      malformed = request.size() <= kMechanism || Text(request[kVersion]) != kZapVersion;
    } catch (const std::exception& error) {
      decision = {};
      decision.reason = std::string("handler error: ") + error.what();
      malformed = true;
    }
    const std::string status = decision.accepted ? "200" : malformed ? "500" : "400";
    std::string metadata;
    if (decision.accepted) AppendProperty(metadata, "X-Key-Name", decision.key_name);
    const std::string request_id = request.size() > kRequestId ? Text(request[kRequestId]) : "";
    const std::vector<std::string> reply = {std::string(kZapVersion),
                                            request_id,
                                            status,
                                            decision.accepted ? "OK" : decision.reason,
                                            decision.accepted ? decision.key : "",
                                            metadata};
    // Counted and logged before the reply, so that whoever is let in (or not) can see it.
    {
      const std::lock_guard lock(counters_mutex_);
      ++(decision.accepted ? counters_.accepted : counters_.refused);
      if (malformed) ++counters_.malformed;
    }
    Log(decision);
    if (observer_) observer_(decision);
    try {
      for (std::size_t i = 0; i < reply.size(); ++i) {
        socket_.send(zmq::buffer(reply[i]),
                     i + 1 < reply.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
      }
    } catch (const zmq::error_t& error) {
      if (error.num() == ETERM) break;
      spdlog::error("security: ZAP handler could not reply: {}", error.what());
    }
  }
  running_ = false;
}

ZapDecision ZapAuthenticator::Decide(const std::vector<zmq::message_t>& request) const {
  ZapDecision decision;
  if (request.size() <= kMechanism) {
    decision.reason = "malformed ZAP request (" + std::to_string(request.size()) + " frames)";
    return decision;
  }
  decision.address = Text(request[kAddress]);
  decision.mechanism = Text(request[kMechanism]);
  if (Text(request[kVersion]) != kZapVersion) {
    decision.reason = "unknown ZAP version";
    return decision;
  }
  if (decision.mechanism != "CURVE") {
    decision.reason = "mechanism " + decision.mechanism + " (only CURVE is accepted)";
    return decision;
  }
  if (request.size() != kCredentials + 1 || request[kCredentials].size() != 32) {
    decision.reason = "malformed CURVE credentials";
    return decision;
  }
  const std::string raw = Text(request[kCredentials]);
  decision.key = Z85Encode32(raw);
  const AllowedKey* allowed = allowed_.FindRaw(raw);
  if (allowed == nullptr) {
    decision.reason = "key not in the allow-list";
    return decision;
  }
  decision.accepted = true;
  decision.key_name = allowed->name;
  return decision;
}

void ZapAuthenticator::Log(const ZapDecision& decision) {
  if (decision.accepted) {
    spdlog::info("security: accepted {} ({}) from {}", decision.key_name, decision.key,
                 decision.address);
    return;
  }
  const auto now = std::chrono::steady_clock::now();
  if (now - log_window_start_ >= std::chrono::seconds(1)) {
    log_window_start_ = now;
    log_lines_in_window_ = 0;
  }
  if (log_lines_in_window_ >= kRefusalLinesPerSecond) {
    ++refusals_not_logged_;
    return;
  }
  ++log_lines_in_window_;
  const std::string left_out =
      refusals_not_logged_ == 0
          ? ""
          : fmt::format(" ({} earlier refusals not logged)", refusals_not_logged_);
  refusals_not_logged_ = 0;
  spdlog::warn("security: refused a {} peer from {} with key {}: {}{}",
               decision.mechanism.empty() ? "?" : decision.mechanism,
               decision.address.empty() ? "?" : decision.address,
               decision.key.empty() ? "(none)" : decision.key, decision.reason, left_out);
}

zmq::socket_t OpenCurveServer(const ZapAuthenticator& authenticator, zmq::socket_type type,
                              const KeyPair& own) {
  if (!authenticator.running()) {
    throw std::logic_error(
        "a CURVE server socket needs a running ZAP handler (without one libzmq accepts every "
        "client)");
  }
  zmq::socket_t socket(authenticator.context(), type);
  socket.set(zmq::sockopt::curve_server, true);
  socket.set(zmq::sockopt::curve_secretkey, own.secret_z85());
  socket.set(zmq::sockopt::zap_domain, kZapDomain);
  return socket;
}

void ConfigureCurveClient(zmq::socket_t& socket, const KeyPair& own, const PublicKey& server) {
  socket.set(zmq::sockopt::curve_serverkey, server.z85());
  socket.set(zmq::sockopt::curve_publickey, own.public_key().z85());
  socket.set(zmq::sockopt::curve_secretkey, own.secret_z85());
}

std::optional<std::string> AuthenticatedKey(const zmq::message_t& message) {
  // zmq_msg_gets only reads the message; its C signature lacks the const.
  const char* value = zmq_msg_gets(const_cast<zmq_msg_t*>(message.handle()), "User-Id");
  if (value == nullptr || *value == '\0') return std::nullopt;
  return std::string(value);
}

}  // namespace dgmap::security
