// The user-space TCP relay of the fault tests: it delays by D ± J each way and keeps the order
// and the bytes, holds everything while paused, keeps its queue within the bound when the far end
// does not read, and resets connections on a cut. And the process helpers: Suspended stops and
// continues a process; ChildProcess waits with a bound and SIGKILL ends it.

#include "testing/tcp_relay.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <string>
#include <thread>

#include "testing/processes.h"
#include "testing/temporary_directory.h"

namespace dgmap::testing {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

// A TCP echo server on 127.0.0.1 (one connection at a time) on its own thread. With
// `read = false` it accepts and never reads (a peer that stopped).
class EchoServer {
 public:
  explicit EchoServer(bool read = true) : read_(read) {
    fd_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t length = sizeof address;
    bind(fd_, reinterpret_cast<sockaddr*>(&address), length);
    listen(fd_, 4);
    getsockname(fd_, reinterpret_cast<sockaddr*>(&address), &length);
    port_ = ntohs(address.sin_port);
    thread_ = std::thread([this] { Serve(); });
  }
  ~EchoServer() {
    stop_ = true;
    thread_.join();
    close(fd_);
  }
  int port() const { return port_; }

 private:
  void Serve() {
    while (!stop_) {
      pollfd item{fd_, POLLIN, 0};
      if (poll(&item, 1, 20) <= 0) continue;
      const int connection = accept(fd_, nullptr, nullptr);
      char buffer[65536];
      while (!stop_) {
        pollfd data{connection, POLLIN, 0};
        if (!read_ || poll(&data, 1, 20) <= 0) {
          std::this_thread::sleep_for(5ms);
          continue;
        }
        const ssize_t count = recv(connection, buffer, sizeof buffer, 0);
        if (count <= 0) break;
        send(connection, buffer, static_cast<std::size_t>(count), MSG_NOSIGNAL);
      }
      close(connection);
    }
  }

  bool read_;
  int fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

int Connect(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  EXPECT_EQ(connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address), 0);
  return fd;
}

// Reads exactly `count` bytes within `timeout`; what came.
std::string ReadBytes(int fd, std::size_t count, std::chrono::milliseconds timeout) {
  std::string bytes;
  const auto end = Clock::now() + timeout;
  while (bytes.size() < count && Clock::now() < end) {
    pollfd item{fd, POLLIN, 0};
    if (poll(&item, 1, 10) <= 0) continue;
    char buffer[4096];
    const ssize_t got = recv(fd, buffer, std::min(sizeof buffer, count - bytes.size()), 0);
    if (got <= 0) break;
    bytes.append(buffer, static_cast<std::size_t>(got));
  }
  return bytes;
}

TEST(TcpRelay, DelaysEachWayByTheDelayPlusOrMinusTheJitterAndKeepsTheOrder) {
  EchoServer echo;
  TcpRelay relay("127.0.0.1", echo.port(), {.delay = 150ms, .jitter = 50ms, .seed = 7});
  const int fd = Connect(relay.port());
  // 10 messages 20 ms apart; each comes back after two relay passes: 200–400 ms.
  std::string sent;
  const auto start = Clock::now();
  for (int i = 0; i < 10; ++i) {
    const std::string message = "message " + std::to_string(i) + ";";
    send(fd, message.data(), message.size(), 0);
    sent += message;
    std::this_thread::sleep_for(20ms);
  }
  const std::string first = ReadBytes(fd, 10, 5s);
  const auto first_back = Clock::now() - start;
  const std::string received = first + ReadBytes(fd, sent.size() - first.size(), 5s);
  EXPECT_EQ(received, sent);
  EXPECT_GE(first_back, 200ms);
  EXPECT_LT(first_back, 500ms);
  // The relay counts a chunk just after its send() returns, so the echo can be read first.
  TcpRelay::Counters counters = relay.counters();
  for (const auto end = Clock::now() + 2s;
       counters.bytes_forwarded < 2 * sent.size() && Clock::now() < end;
       counters = relay.counters())
    std::this_thread::sleep_for(5ms);
  EXPECT_GE(counters.min_delay, 100ms);
  EXPECT_LE(counters.max_delay, 260ms);
  EXPECT_GT(counters.max_delay - counters.min_delay, 10ms) << "no jitter";
  EXPECT_EQ(counters.bytes_forwarded, 2 * sent.size());
  close(fd);
}

TEST(TcpRelay, PauseHoldsEverythingUntilResume) {
  EchoServer echo;
  TcpRelay relay("127.0.0.1", echo.port());
  const int fd = Connect(relay.port());
  send(fd, "ping", 4, 0);
  EXPECT_EQ(ReadBytes(fd, 4, 2s), "ping");
  relay.Pause();
  send(fd, "held", 4, 0);
  EXPECT_EQ(ReadBytes(fd, 4, 300ms), "");
  relay.Resume();
  EXPECT_EQ(ReadBytes(fd, 4, 2s), "held");
  close(fd);
}

TEST(TcpRelay, QueuesNoMoreThanTheBoundWhenTheFarEndDoesNotRead) {
  EchoServer stalled(/*read=*/false);
  constexpr std::size_t kBound = 1 << 20;
  TcpRelay relay("127.0.0.1", stalled.port(), {.delay = 0ms, .max_queued_bytes = kBound});
  const int fd = Connect(relay.port());
  const std::string block(1 << 16, 'x');
  std::size_t sent = 0;
  const auto end = Clock::now() + 1s;
  while (Clock::now() < end) {
    const ssize_t count = send(fd, block.data(), block.size(), MSG_DONTWAIT);
    if (count > 0) sent += static_cast<std::size_t>(count);
    else std::this_thread::sleep_for(10ms);
  }
  EXPECT_GT(sent, kBound);  // the kernel's buffers took some too
  EXPECT_LE(relay.counters().peak_queued_bytes, kBound);
  EXPECT_LT(sent, std::size_t{64} << 20) << "the sender was never slowed down";
  close(fd);
}

TEST(TcpRelay, CutConnectionsResetsThemAndNewOnesAreRelayed) {
  EchoServer echo;
  TcpRelay relay("127.0.0.1", echo.port());
  const int fd = Connect(relay.port());
  send(fd, "ping", 4, 0);
  ASSERT_EQ(ReadBytes(fd, 4, 2s), "ping");  // relayed: the relay holds the connection now
  relay.CutConnections();
  char byte = 0;
  pollfd item{fd, POLLIN, 0};
  ASSERT_EQ(poll(&item, 1, 2000), 1);
  EXPECT_LE(recv(fd, &byte, 1, 0), 0);
  close(fd);
  const int again = Connect(relay.port());
  send(again, "back", 4, 0);
  EXPECT_EQ(ReadBytes(again, 4, 2s), "back");
  EXPECT_EQ(relay.counters().connections, 2U);
  close(again);
}

TEST(ProcessFaults, SuspendedStopsAndContinuesAndSigkillEndsAChild) {
  const TemporaryDirectory directory("dgmap_faults");  // removed pass or fail
  const std::filesystem::path output = directory.path() / "child.txt";
  ChildProcess child = ChildProcess::Start({"/bin/sleep", "30"}, output);
  auto state = [&] {
    std::ifstream stat("/proc/" + std::to_string(child.pid()) + "/stat");
    std::string pid, name, letter;
    stat >> pid >> name >> letter;
    return letter;
  };
  {
    Suspended suspended(child.pid());
    std::this_thread::sleep_for(50ms);
    EXPECT_EQ(state(), "T");
  }
  std::this_thread::sleep_for(50ms);
  EXPECT_EQ(state(), "S");
  EXPECT_GT(ResidentBytes(child.pid()), 0U);
  EXPECT_FALSE(child.WaitFor(50ms).has_value());
  child.Signal(SIGKILL);
  const std::optional<int> status = child.WaitFor(1s);
  ASSERT_TRUE(status.has_value());
  EXPECT_TRUE(WIFSIGNALED(*status) && WTERMSIG(*status) == SIGKILL);
}

}  // namespace
}  // namespace dgmap::testing
