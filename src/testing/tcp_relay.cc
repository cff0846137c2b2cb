#include "testing/tcp_relay.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <deque>
#include <list>
#include <mutex>
#include <random>
#include <stdexcept>
#include <thread>
#include <vector>

namespace dgmap::testing {
namespace {

using Clock = std::chrono::steady_clock;

constexpr std::size_t kChunkBytes = 64 * 1024;

std::runtime_error SystemError(const std::string& what) {
  return std::runtime_error("TcpRelay: " + what + ": " + std::strerror(errno));
}

void NonBlocking(int fd) { fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK); }

void NoDelay(int fd) {
  const int one = 1;
  setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
}

struct Chunk {
  Clock::time_point received;
  Clock::time_point due;
  std::string bytes;
  std::size_t sent = 0;
};

// One direction of a relayed connection: bytes read from `from` wait in `queue` until due.
struct Direction {
  int from = -1;
  int to = -1;
  std::deque<Chunk> queue;
  std::size_t queued = 0;
  bool source_closed = false;  // `from` said end of stream: pass the half-close on once drained
  bool shut = false;
  Clock::time_point last_due{};
};

struct Connection {
  int client = -1;
  int server = -1;
  Direction up;    // client → server
  Direction down;  // server → client
  bool failed = false;
  bool Finished() const { return failed || (up.shut && down.shut); }
};

}  // namespace

struct TcpRelay::State {
  std::string target_host;
  int target_port = 0;
  int listen_fd = -1;
  int wake_fd = -1;
  int port = 0;
  std::thread thread;

  mutable std::mutex mutex;  // guards what the control calls change and the counters
  bool stop = false;
  bool paused = false;
  bool cut_requested = false;
  RelayImpairment impairment;
  Counters counters;
  std::string captured;

  std::mt19937_64 random;
  std::list<Connection> connections;  // relay thread only

  void Wake() const {
    const std::uint64_t one = 1;
    [[maybe_unused]] const ssize_t written = write(wake_fd, &one, sizeof one);
  }
  void Run();
  void Accept();
  void Read(Direction& direction, Connection& connection, const RelayImpairment& impairment);
  void Write(Direction& direction, Connection& connection);
};

TcpRelay::TcpRelay(std::string target_host, int target_port, RelayImpairment impairment)
    : state_(std::make_unique<State>()) {
  if (impairment.jitter > impairment.delay || impairment.delay.count() < 0)
    throw std::runtime_error("TcpRelay: the jitter must be between 0 and the delay");
  State& state = *state_;
  state.target_host = std::move(target_host);
  state.target_port = target_port;
  state.impairment = impairment;
  state.random.seed(impairment.seed);
  state.listen_fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (state.listen_fd < 0) throw SystemError("socket");
  const int one = 1;
  setsockopt(state.listen_fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t length = sizeof address;
  if (bind(state.listen_fd, reinterpret_cast<sockaddr*>(&address), length) != 0 ||
      listen(state.listen_fd, 64) != 0 ||
      getsockname(state.listen_fd, reinterpret_cast<sockaddr*>(&address), &length) != 0) {
    const std::runtime_error error = SystemError("listen on 127.0.0.1");
    close(state.listen_fd);
    throw error;
  }
  NonBlocking(state.listen_fd);
  state.port = ntohs(address.sin_port);
  state.wake_fd = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (state.wake_fd < 0) {
    close(state.listen_fd);
    throw SystemError("eventfd");
  }
  state.thread = std::thread([&state] { state.Run(); });
}

TcpRelay::~TcpRelay() {
  {
    std::lock_guard lock(state_->mutex);
    state_->stop = true;
  }
  state_->Wake();
  state_->thread.join();
  for (Connection& connection : state_->connections) {
    close(connection.client);
    close(connection.server);
  }
  close(state_->listen_fd);
  close(state_->wake_fd);
}

int TcpRelay::port() const { return state_->port; }
std::string TcpRelay::endpoint() const { return "tcp://127.0.0.1:" + std::to_string(port()); }

void TcpRelay::Pause() {
  std::lock_guard lock(state_->mutex);
  state_->paused = true;
}

void TcpRelay::Resume() {
  {
    std::lock_guard lock(state_->mutex);
    state_->paused = false;
  }
  state_->Wake();
}

void TcpRelay::CutConnections() {
  {
    std::lock_guard lock(state_->mutex);
    state_->cut_requested = true;
  }
  state_->Wake();
}

void TcpRelay::SetImpairment(std::chrono::milliseconds delay, std::chrono::milliseconds jitter) {
  if (jitter > delay || delay.count() < 0)
    throw std::runtime_error("TcpRelay: the jitter must be between 0 and the delay");
  std::lock_guard lock(state_->mutex);
  state_->impairment.delay = delay;
  state_->impairment.jitter = jitter;
}

TcpRelay::Counters TcpRelay::counters() const {
  std::lock_guard lock(state_->mutex);
  return state_->counters;
}

std::string TcpRelay::Captured() const {
  std::lock_guard lock(state_->mutex);
  return state_->captured;
}

void TcpRelay::State::Accept() {
  for (;;) {
    const int client = accept4(listen_fd, nullptr, nullptr, SOCK_CLOEXEC);
    if (client < 0) return;
    const int server = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(static_cast<std::uint16_t>(target_port));
    inet_pton(AF_INET, target_host.c_str(), &address.sin_addr);
    // The target is local: a blocking connect returns at once (refused or accepted).
    if (server < 0 || connect(server, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0) {
      if (server >= 0) close(server);
      close(client);
      continue;
    }
    for (int fd : {client, server}) NonBlocking(fd), NoDelay(fd);
    Connection& connection = connections.emplace_back();
    connection.client = client;
    connection.server = server;
    connection.up.from = client, connection.up.to = server;
    connection.down.from = server, connection.down.to = client;
    std::lock_guard lock(mutex);
    ++counters.connections;
  }
}

void TcpRelay::State::Read(Direction& direction, Connection& connection,
                           const RelayImpairment& impairment) {
  Chunk chunk;
  chunk.bytes.resize(std::min(kChunkBytes, impairment.max_queued_bytes - direction.queued));
  const ssize_t count = recv(direction.from, chunk.bytes.data(), chunk.bytes.size(), 0);
  if (count < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) return;
  if (count < 0) {
    connection.failed = true;
    return;
  }
  if (count == 0) {
    direction.source_closed = true;
    return;
  }
  chunk.bytes.resize(static_cast<std::size_t>(count));
  chunk.received = Clock::now();
  const auto jitter = impairment.jitter.count();
  const auto offset = jitter > 0 ? std::uniform_int_distribution<long>(-jitter, jitter)(random) : 0;
  chunk.due = std::max(chunk.received + impairment.delay + std::chrono::milliseconds(offset),
                       direction.last_due);
  direction.last_due = chunk.due;
  direction.queued += chunk.bytes.size();
  direction.queue.push_back(std::move(chunk));
  std::lock_guard lock(mutex);
  counters.peak_queued_bytes = std::max(counters.peak_queued_bytes, direction.queued);
  const Chunk& last = direction.queue.back();
  if (captured.size() < impairment.capture_bytes)
    captured.append(last.bytes, 0,
                    std::min(last.bytes.size(), impairment.capture_bytes - captured.size()));
}

void TcpRelay::State::Write(Direction& direction, Connection& connection) {
  Chunk& chunk = direction.queue.front();
  const ssize_t count = send(direction.to, chunk.bytes.data() + chunk.sent,
                             chunk.bytes.size() - chunk.sent, MSG_NOSIGNAL);
  if (count < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) return;
  if (count < 0) {
    connection.failed = true;
    return;
  }
  if (chunk.sent == 0) {
    const auto waited =
        std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - chunk.received);
    std::lock_guard lock(mutex);
    if (counters.bytes_forwarded == 0 || waited < counters.min_delay) counters.min_delay = waited;
    counters.max_delay = std::max(counters.max_delay, waited);
  }
  chunk.sent += static_cast<std::size_t>(count);
  {
    std::lock_guard lock(mutex);
    counters.bytes_forwarded += static_cast<std::uint64_t>(count);
  }
  if (chunk.sent == chunk.bytes.size()) {
    direction.queued -= chunk.bytes.size();
    direction.queue.pop_front();
  }
}

void TcpRelay::State::Run() {
  std::vector<pollfd> items;
  // For each poll item after the first two: the connection and direction, and whether it writes.
  struct Slot {
    Connection* connection;
    Direction* direction;
    bool write;
  };
  std::vector<Slot> slots;
  for (;;) {
    bool is_paused = false;
    RelayImpairment now_impairment;
    {
      std::lock_guard lock(mutex);
      if (stop) return;
      if (cut_requested) {
        for (Connection& connection : connections) connection.failed = true;
        cut_requested = false;
      }
      is_paused = paused;
      now_impairment = impairment;
    }
    for (auto it = connections.begin(); it != connections.end();) {
      for (Direction* direction : {&it->up, &it->down}) {
        if (direction->source_closed && direction->queue.empty() && !direction->shut) {
          shutdown(direction->to, SHUT_WR);
          direction->shut = true;
        }
      }
      if (it->Finished()) {
        if (it->failed) {
          // A reset, not an orderly end: what a cut link's peers eventually see.
          const linger reset{1, 0};
          setsockopt(it->client, SOL_SOCKET, SO_LINGER, &reset, sizeof reset);
          setsockopt(it->server, SOL_SOCKET, SO_LINGER, &reset, sizeof reset);
        }
        close(it->client);
        close(it->server);
        it = connections.erase(it);
      } else {
        ++it;
      }
    }
    const Clock::time_point now = Clock::now();
    items.assign({{wake_fd, POLLIN, 0}, {listen_fd, POLLIN, 0}});
    slots.clear();
    Clock::time_point next_due = Clock::time_point::max();
    for (Connection& connection : connections) {
      for (Direction* direction : {&connection.up, &connection.down}) {
        if (!direction->source_closed && direction->queued < now_impairment.max_queued_bytes) {
          items.push_back({direction->from, POLLIN, 0});
          slots.push_back({&connection, direction, false});
        }
        if (is_paused || direction->queue.empty()) continue;
        const Clock::time_point due = direction->queue.front().due;
        if (due <= now) {
          items.push_back({direction->to, POLLOUT, 0});
          slots.push_back({&connection, direction, true});
        } else {
          next_due = std::min(next_due, due);
        }
      }
    }
    int timeout = 100;
    if (next_due != Clock::time_point::max()) {
      const auto wait = std::chrono::ceil<std::chrono::milliseconds>(next_due - now).count();
      timeout = static_cast<int>(std::clamp<long>(wait, 0, 100));
    }
    if (poll(items.data(), items.size(), timeout) < 0) continue;  // EINTR
    if (items[0].revents & POLLIN) {
      std::uint64_t count = 0;
      [[maybe_unused]] const ssize_t read_bytes = read(wake_fd, &count, sizeof count);
    }
    if (items[1].revents & POLLIN) Accept();
    for (std::size_t i = 0; i < slots.size(); ++i) {
      const short events = items[i + 2].revents;
      if (events == 0 || slots[i].connection->failed) continue;
      if (slots[i].write) {
        if (events & (POLLERR | POLLHUP))
          slots[i].connection->failed = true;
        else
          Write(*slots[i].direction, *slots[i].connection);
      } else {
        Read(*slots[i].direction, *slots[i].connection, now_impairment);
      }
    }
  }
}

}  // namespace dgmap::testing
