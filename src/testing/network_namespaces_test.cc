// The fault-injection helper: a namespace pair passes TCP and UDP between its ends; a cut stops
// every packet and a restore lets the same connection go on; a 50 % loss drops about half of the
// datagrams; a delay shows in the round trip (or, on a kernel without netem, is refused with a
// message); the destructor ends the processes inside and removes the namespaces; leftovers of a
// dead creator are removed by the next pair. Root only (skipped with the reason otherwise).

#include "testing/network_namespaces.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/wait.h>

#include <cstring>

namespace dgmap::testing {
namespace {

using std::chrono::milliseconds;
using Clock = std::chrono::steady_clock;

#define SKIP_WITHOUT_NAMESPACES()                                          \
  if (const std::string why = NamespacePair::Unavailable(); !why.empty()) \
  GTEST_SKIP() << why

sockaddr_in Address(const std::string& ip, int port) {
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  inet_pton(AF_INET, ip.c_str(), &address.sin_addr);
  return address;
}

bool Readable(int fd, milliseconds timeout) {
  pollfd item{fd, POLLIN, 0};
  return poll(&item, 1, static_cast<int>(timeout.count())) == 1;
}

// A TCP connection from A to B (the accepted end in B).
struct Connection {
  int client = -1;
  int server = -1;
  ~Connection() {
    close(client);
    close(server);
  }
};

void Connect(const NamespacePair& pair, Connection& connection) {
  const int listener = pair.SocketIn(NamespacePair::kB, SOCK_STREAM);
  sockaddr_in address = Address(pair.address(NamespacePair::kB), 7301);
  ASSERT_EQ(bind(listener, reinterpret_cast<sockaddr*>(&address), sizeof address), 0)
      << std::strerror(errno);
  ASSERT_EQ(listen(listener, 1), 0);
  connection.client = pair.SocketIn(NamespacePair::kA, SOCK_STREAM);
  ASSERT_EQ(connect(connection.client, reinterpret_cast<sockaddr*>(&address), sizeof address), 0)
      << std::strerror(errno);
  connection.server = accept(listener, nullptr, nullptr);
  close(listener);
  ASSERT_GE(connection.server, 0);
}

// Sends a byte from A, B echoes it; the round trip, or nothing after `timeout`.
std::optional<milliseconds> RoundTrip(Connection& connection, milliseconds timeout) {
  const auto start = Clock::now();
  char byte = 'x';
  if (send(connection.client, &byte, 1, 0) != 1) return std::nullopt;
  if (!Readable(connection.server, timeout)) return std::nullopt;
  if (recv(connection.server, &byte, 1, 0) != 1 || send(connection.server, &byte, 1, 0) != 1)
    return std::nullopt;
  if (!Readable(connection.client, timeout)) return std::nullopt;
  if (recv(connection.client, &byte, 1, 0) != 1) return std::nullopt;
  return std::chrono::duration_cast<milliseconds>(Clock::now() - start);
}

bool NamespaceExists(const std::string& name) {
  return std::filesystem::exists("/var/run/netns/" + name);
}

TEST(NamespacePair, CutStopsEveryPacketAndRestoreResumesTheConnection) {
  SKIP_WITHOUT_NAMESPACES();
  NamespacePair pair;
  Connection connection;
  ASSERT_NO_FATAL_FAILURE(Connect(pair, connection));
  const auto before = RoundTrip(connection, milliseconds(2000));
  ASSERT_TRUE(before.has_value());
  EXPECT_LT(*before, milliseconds(100));

  pair.Cut();
  char byte = 'c';
  ASSERT_EQ(send(connection.client, &byte, 1, 0), 1);
  EXPECT_FALSE(Readable(connection.server, milliseconds(1500))) << "a byte crossed a cut link";
  pair.Restore();
  // TCP's retransmission brings the byte over once the link is back.
  EXPECT_TRUE(Readable(connection.server, milliseconds(15000)));
  ASSERT_EQ(recv(connection.server, &byte, 1, 0), 1);
  EXPECT_EQ(byte, 'c');
  EXPECT_TRUE(RoundTrip(connection, milliseconds(5000)).has_value());
}

TEST(NamespacePair, HalfLossDropsAboutHalfOfTheDatagrams) {
  SKIP_WITHOUT_NAMESPACES();
  NamespacePair pair;
  const int receiver = pair.SocketIn(NamespacePair::kB, SOCK_DGRAM);
  const int sender = pair.SocketIn(NamespacePair::kA, SOCK_DGRAM);
  sockaddr_in address = Address(pair.address(NamespacePair::kB), 7302);
  ASSERT_EQ(bind(receiver, reinterpret_cast<sockaddr*>(&address), sizeof address), 0);
  pair.Impair({.loss_percent = 50.0}, /*both_ways=*/false);  // A → B only
  constexpr int kSent = 400;
  for (int i = 0; i < kSent; ++i) {
    sendto(sender, &i, sizeof i, 0, reinterpret_cast<sockaddr*>(&address), sizeof address);
  }
  int received = 0;
  for (int value; Readable(receiver, milliseconds(300));) {
    if (recv(receiver, &value, sizeof value, 0) == sizeof value) ++received;
  }
  // Binomial(400, 0.5): the standard deviation is 10 datagrams; this allows six of them.
  EXPECT_GT(received, 140);
  EXPECT_LT(received, 260);
  pair.Restore();
  for (int i = 0; i < 20; ++i) {
    sendto(sender, &i, sizeof i, 0, reinterpret_cast<sockaddr*>(&address), sizeof address);
  }
  int after = 0;
  for (int value; Readable(receiver, milliseconds(300));) {
    if (recv(receiver, &value, sizeof value, 0) == sizeof value) ++after;
  }
  EXPECT_EQ(after, 20);
  close(sender);
  close(receiver);
}

TEST(NamespacePair, DelayShowsInTheRoundTripOrIsRefusedWithoutNetem) {
  SKIP_WITHOUT_NAMESPACES();
  NamespacePair pair;
  Connection connection;
  ASSERT_NO_FATAL_FAILURE(Connect(pair, connection));
  const Impairment delay{.delay = milliseconds(150), .jitter = milliseconds(20)};
  if (!NamespacePair::HasNetem()) {
    try {
      pair.Impair(delay);
      ADD_FAILURE() << "a delay was accepted without netem";
    } catch (const ImpairmentUnsupported& error) {
      EXPECT_NE(std::string(error.what()).find("sch_netem"), std::string::npos);
    }
    GTEST_SKIP() << "this kernel has no netem: the delay itself was not tested";
  }
  pair.Impair(delay);
  const auto trip = RoundTrip(connection, milliseconds(5000));
  ASSERT_TRUE(trip.has_value());
  // Two crossings each way (the byte and its echo), each 150 ± 20 ms.
  EXPECT_GE(*trip, milliseconds(4 * 130 - 10));
  EXPECT_LT(*trip, milliseconds(2000));
}

TEST(NamespacePair, RemovesItselfItsProcessesAndTheLeftoversOfDeadCreators) {
  SKIP_WITHOUT_NAMESPACES();
  // A leftover of a creator that is gone (no process has pid 999999999).
  const std::string leftover = "dgsec999999999x0a";
  ASSERT_EQ(RunCommand("ip netns add " + leftover).status, 0);
  std::string a, b;
  pid_t sleeper = -1;
  {
    NamespacePair pair;
    EXPECT_FALSE(NamespaceExists(leftover));
    a = pair.name(NamespacePair::kA);
    b = pair.name(NamespacePair::kB);
    EXPECT_TRUE(NamespaceExists(a));
    EXPECT_TRUE(NamespaceExists(b));
    sleeper = fork();
    if (sleeper == 0) {
      const std::vector<std::string> prefix = pair.Exec(NamespacePair::kA);
      execlp(prefix[0].c_str(), prefix[0].c_str(), prefix[1].c_str(), prefix[2].c_str(),
             prefix[3].c_str(), "sleep", "60", static_cast<char*>(nullptr));
      _exit(127);
    }
    // Wait until the sleeper is inside the namespace.
    for (int i = 0; i < 100 && RunCommand("ip netns pids " + a).output.empty(); ++i)
      std::this_thread::sleep_for(milliseconds(20));
    EXPECT_FALSE(RunCommand("ip netns pids " + a).output.empty());
  }
  int status = 0;
  ASSERT_EQ(waitpid(sleeper, &status, 0), sleeper);
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  EXPECT_FALSE(NamespaceExists(a));
  EXPECT_FALSE(NamespaceExists(b));
}

}  // namespace
}  // namespace dgmap::testing
