// #16's flood: for 60 s a hostile client that holds a valid key sends maximal bundles, thousands of
// run ids, sessions and garbage, while unauthenticated peers send garbage too. The worker must
// answer every ping, keep its peak RSS (VmHWM) under its map budget + 256 MiB, and a real run made
// with it meanwhile must give the classical bits. The figures are printed.
//
// Under a sanitizer (scripts/test-sanitize) the worker's resident memory also holds the
// sanitizer's own bookkeeping, so there the bound is the same budget scaled by what that
// bookkeeping adds per byte the worker holds (kSanitizer below), and the flood is shorter (the
// budgets it exercises fill within seconds; the checks that count scale with its length).

#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <fstream>
#include <random>
#include <thread>

#include "io/log_reader.h"
#include "security/link_security.h"
#include "testing/paths.h"
#include "testing/synthetic_room.h"
#include "transport/distributed_backend.h"
#include "transport/link.h"
#include "testing/transport_support.h"

namespace dgmap::transport {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

constexpr int kMapsMb = 128;

// What a sanitizer build changes in this test.
struct SanitizerTerms {
  const char* name;
  std::chrono::seconds flood;
  std::size_t real_run_scans;  // of Intel, with 12 particles
  // Resident bytes per byte the worker holds, and a fixed part.
  double scale;
  std::size_t fixed_bytes;
  // More ASAN_OPTIONS for the worker (appended to the inherited ones: later flags win).
  const char* asan_options;
};
#if defined(__SANITIZE_ADDRESS__)
// ASan: a block's redzone and the size class it is rounded up to (an 8 KiB patch takes a 10 KiB
// chunk, +25 %; a 1 MiB message a mapping of its pages plus one), shadow memory of 1/8 of what is
// touched (+12.5 %): x 1.5. Freed blocks wait in a quarantine before reuse (256 MiB by default,
// which the flood fills: 708 MiB VmHWM): the worker gets 16 MiB, the fixed part. A failed budget
// still fails this bound: one maximal bundle unbudgeted is 2^16 patches (512 MiB, 720 MiB here).
constexpr SanitizerTerms kSanitizer{"ASan", 20s, 100, 1.5, std::size_t{16} << 20,
                                    ":quarantine_size_mb=16:thread_local_quarantine_size_kb=256"};
#elif defined(__SANITIZE_THREAD__)
// TSan: its shadow and meta memory cost 5-10x what the program touches (Clang's TSan docs), the
// lower end here; not yet measured on this test. An unbudgeted maximal bundle still exceeds it.
constexpr SanitizerTerms kSanitizer{"TSan", 20s, 100, 5.0, 0, ""};
#else
constexpr SanitizerTerms kSanitizer{nullptr, 60s, 300, 1.0, 0, ""};
#endif
constexpr auto kFlood = kSanitizer.flood;
constexpr std::size_t kPeakBound =
    static_cast<std::size_t>(kSanitizer.scale * static_cast<double>((kMapsMb + 256) << 20)) +
    kSanitizer.fixed_bytes;

std::size_t PeakResidentBytes(pid_t pid) {  // VmHWM of /proc/PID/status
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stoull(line.substr(6)) * 1024;
  return 0;
}

const geometry::LaserScan& Scan() {
  static const geometry::LaserScan scan = dgmap::testing::RoomTour(1).front().scan;
  return scan;
}

wire::Envelope Package(int slots, const PatchBundle& bundle) {
  wire::Envelope envelope;
  wire::WorkPackage& package = *envelope.mutable_work_package();
  package.set_step(1);
  package.set_match(true);
  for (int i = 0; i < slots; ++i) {
    package.add_slot(static_cast<std::uint32_t>(i));
    for (int j = 0; j < 3; ++j) package.add_predicted(0.0);
  }
  *package.mutable_scan() = ToProto(Scan());
  SetOptions(package, {}, {});
  package.set_patches(CompressBundle(bundle));
  return envelope;
}

// The hostile client's messages, each as large as the worker's limits let it be.
std::vector<wire::Envelope> Maximal(const DecodeLimits& limits) {
  std::vector<wire::Envelope> kinds;
  PatchBundle contents;  // the most patches one bundle may make, all named by its one table
  contents.maps.resize(1);
  for (std::size_t i = 0; i < limits.max_bundle_contents; ++i) {
    const PatchKey key{1, 0, static_cast<std::int32_t>(i % 256),
                       static_cast<std::int32_t>(i / 256)};
    contents.maps[0].push_back(key);
    contents.contents.push_back({key, false, {{1, grid::Cell{1, 1, 1, 1}}}});
  }
  kinds.push_back(Package(1, contents));
  PatchBundle tables;  // 1,024 slots whose tables cover the most patches a bundle may name
  const std::size_t per_table = limits.max_bundle_patches / 1024;  // 16 x 16
  tables.maps.resize(1024);
  for (auto& table : tables.maps)
    for (std::size_t i = 0; i < per_table; ++i)
      table.push_back({1, 0, static_cast<std::int32_t>(i % 16), static_cast<std::int32_t>(i / 16)});
  for (const PatchKey& key : tables.maps[0]) tables.contents.push_back({key, false, {{2, {}}}});
  kinds.push_back(Package(1024, tables));
  wire::Envelope start;
  start.mutable_start_package()->set_particle_count(1 << 20);
  SetOptions(*start.mutable_start_package(), {}, {});
  start.mutable_start_package()->set_broadcast_port(9);
  start.mutable_start_package()->set_reply_port(9);
  kinds.push_back(start);
  return kinds;
}

struct Sent {
  std::atomic<long> messages{0}, refused{0}, bytes{0};
};

// Sends until `stop`: the maximal messages and garbage, each with a new run id, never reading.
void Hostile(zmq::context_t& context, const std::string& endpoint, const security::KeyPair* own,
             const security::PublicKey& worker, const std::atomic<bool>& stop, Sent& sent,
             std::uint64_t seed) {
  zmq::socket_t socket = test::Socket(context, zmq::socket_type::dealer);
  if (own != nullptr) security::ConfigureCurveClient(socket, *own, worker);
  socket.connect(endpoint);
  const std::vector<wire::Envelope> kinds = Maximal(DecodeLimits{});
  std::mt19937_64 random(seed);
  std::string garbage(1 << 20, '\0');
  std::uint64_t run = seed << 32;
  for (long i = 0; !stop; ++i) {
    std::string bytes;
    if (i % 4 == 3) {
      for (char& c : garbage) c = static_cast<char>(random());
      bytes = garbage.substr(0, random() % garbage.size());
    } else {
      bytes = test::Encoded(kinds[static_cast<std::size_t>(i % 4)], ++run);
    }
    if (socket.send(zmq::buffer(bytes), zmq::send_flags::dontwait)) {
      ++sent.messages;
      sent.bytes += static_cast<long>(bytes.size());
    } else {
      ++sent.refused;  // its queue is full (TCP flow control): the worker is not reading faster
      std::this_thread::sleep_for(1ms);
    }
  }
}

// Raw bytes on TCP connections, not even ZMTP.
void RawGarbage(int port, const std::atomic<bool>& stop) {
  std::mt19937 random(5);
  std::string bytes(64 * 1024, '\0');
  while (!stop) {
    for (char& c : bytes) c = static_cast<char>(random());
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    address.sin_port = htons(static_cast<std::uint16_t>(port));
    if (connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) == 0) [[maybe_unused]]
      const ssize_t written = write(fd, bytes.data(), bytes.size());
    close(fd);
    std::this_thread::sleep_for(50ms);
  }
}

TEST(Flood, AWorkerUnderAMinuteOfHostileTrafficAnswersPingsWithinItsBudgetAndServesARealRun) {
  const security::KeyPair main = security::KeyPair::Generate();
  const security::KeyPair hostile = security::KeyPair::Generate();
  const security::KeyPair stranger = security::KeyPair::Generate();
  security::ThrowawayKeys keys(main, 1);
  security::WriteKeyPair(keys.directory() / "allow" / "hostile", hostile);  // allowed, malicious
  std::vector<std::string> extra = {"--quiet", "--threads", "1", "--maps-mb",
                                    std::to_string(kMapsMb)};
  for (const std::string& argument : keys.WorkerArguments(0)) extra.push_back(argument);
  std::vector<WorkerProcess> workers;
  SpawnOptions spawn;
  spawn.extra = extra;
  if (*kSanitizer.asan_options != '\0') {
    const char* inherited = std::getenv("ASAN_OPTIONS");
    spawn.prefix = {"env", std::string("ASAN_OPTIONS=") + (inherited ? inherited : "") +
                               kSanitizer.asan_options};
  }
  workers.push_back(WorkerProcess::Spawn(test::DgmapProgram(), spawn));
  const std::string endpoint = workers[0].endpoint();
  const security::PublicKey worker_key = keys.worker_key(0).public_key();
  const std::size_t baseline = PeakResidentBytes(workers[0].pid());

  zmq::context_t context;
  std::atomic<bool> stop{false};
  Sent by_hostile, by_stranger, by_plaintext;
  std::thread threads[] = {
      std::thread([&] { Hostile(context, endpoint, &hostile, worker_key, stop, by_hostile, 1); }),
      std::thread([&] { Hostile(context, endpoint, &hostile, worker_key, stop, by_hostile, 2); }),
      std::thread([&] { Hostile(context, endpoint, &stranger, worker_key, stop, by_stranger, 3); }),
      std::thread([&] { Hostile(context, endpoint, nullptr, worker_key, stop, by_plaintext, 4); }),
      std::thread([&] { RawGarbage(static_cast<int>(EndpointPort(endpoint)), stop); })};

  // Pings from the real main robot's key, every 500 ms, each within 3 s.
  int pings = 0, pongs = 0;
  Clock::duration slowest{};
  std::thread pinger([&] {
    zmq::socket_t socket = test::Socket(context, zmq::socket_type::dealer);
    security::ConfigureCurveClient(socket, main, worker_key);
    socket.connect(endpoint);
    for (std::uint64_t nonce = 1; !stop; ++nonce) {
      wire::Envelope ping;
      ping.mutable_ping()->set_nonce(nonce);
      const auto sent = Clock::now();
      test::SendBytes(socket, test::Encoded(ping, 42));
      ++pings;
      for (auto left = 3000ms; left > 0ms;
           left = 3000ms -
                  std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - sent)) {
        const auto parts = test::ReceiveParts(socket, left);
        if (parts.empty()) break;
        const auto pong = test::Decoded(parts.back(), 42);
        if (pong && pong->has_pong() && pong->pong().nonce() == nonce) {
          ++pongs;
          slowest = std::max(slowest, Clock::now() - sent);
          break;
        }
      }
      std::this_thread::sleep_until(sent + 500ms);
    }
  });

  // The real run, meanwhile: the first 300 Intel scans (100 under a sanitizer) with 12 particles,
  // Stateless over CURVE.
  const auto start = Clock::now();
  std::this_thread::sleep_for(5s);  // into the flood
  io::Log log = io::ReadLog(dgmap::testing::DatasetsDir() / "intel" / "intel.orig.bag");
  log.frames.resize(std::min<std::size_t>(log.frames.size(), kSanitizer.real_run_scans));
  filter::SlamOptions slam;
  slam.filter.particles = 12;
  filter::InProcessBackend reference;
  const test::RunRecord classical = test::Run(reference, log.frames, slam);
  StatelessOptions options;
  options.endpoints = {endpoint};
  options.security.links.own = main;
  options.security.links.allowed = security::AllowList({{worker_key, "worker", {}}});
  options.security.worker_keys = {worker_key};
  nlohmann::json accounting;
  {
    auto backend = MakeBackend(options);
    test::ExpectSameRun(classical, test::Run(*backend, log.frames, slam));
    accounting = backend->AccountingJson();
  }
  const auto real_run = Clock::now() - start - 5s;
  std::this_thread::sleep_until(start + kFlood);
  const std::size_t peak = PeakResidentBytes(workers[0].pid());
  stop = true;
  const double flood_seconds = std::chrono::duration<double>(Clock::now() - start).count();
  pinger.join();
  for (std::thread& thread : threads) thread.join();

  const double matched = accounting["workers"][0].value("particles_matched", 0.0);
  std::printf(
      "flood: %.0f s; hostile (allowed key) sent %ld messages (%.0f MB), %ld sends held back; "
      "unknown key %ld, plaintext %ld attempts (their handshakes fail)\n"
      "flood: worker VmHWM %.1f MiB (at start %.1f MiB; bound %.1f MiB: budget %d + 256 MiB%s); "
      "pings %d, answered %d, slowest %.0f ms\n"
      "flood: the real run (%zu scans, N = 12) took %.1f s: the worker matched %.0f particles, "
      "worker_busy %.0f, worker_failures %.0f\n",
      flood_seconds, by_hostile.messages.load(), by_hostile.bytes.load() / 1e6,
      by_hostile.refused.load(), by_stranger.messages.load() + by_stranger.refused.load(),
      by_plaintext.messages.load() + by_plaintext.refused.load(), peak / 1048576.0,
      baseline / 1048576.0, kPeakBound / 1048576.0, kMapsMb,
      kSanitizer.name ? (std::string(", scaled for ") + kSanitizer.name).c_str() : "", pings, pongs,
      std::chrono::duration<double, std::milli>(slowest).count(),
      log.frames.size(), std::chrono::duration<double>(real_run).count(), matched,
      accounting.value("worker_busy", 0.0), accounting.value("worker_failures", 0.0));
  EXPECT_TRUE(workers[0].Alive());
  // A ping every 500 ms: more than 100 a minute answered, and 1,000 hostile messages a minute.
  EXPECT_GT(pings, static_cast<int>(flood_seconds * 100 / 60));
  EXPECT_EQ(pongs, pings);
  EXPECT_LT(peak, kPeakBound);
  EXPECT_GT(matched, 0.0) << "the worker served the real run during the flood";
  EXPECT_GT(by_hostile.messages.load(), static_cast<long>(flood_seconds * 1000 / 60));
}

}  // namespace
}  // namespace dgmap::transport
