#pragma once
// Test support for the transport tests: real `dgmap worker` processes on 127.0.0.1, a filter run
// that records everything the outputs are made of, and bit-for-bit comparisons.

#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

#include <zmq_addon.hpp>

#include "apps/worker_process.h"
#include "filter/slam_session.h"
#include "testing/paths.h"
#include "transport/validate.h"

namespace dgmap::transport {
using apps::SpawnOptions;
using apps::WorkerProcess;
}  // namespace dgmap::transport

namespace dgmap::transport::test {

inline std::filesystem::path DgmapProgram() { return dgmap::testing::BinaryDir() / "dgmap"; }

inline WorkerProcess SpawnWorker(std::vector<std::string> extra = {"--quiet"},
                                 std::string port = "*") {
  SpawnOptions options;
  options.extra = std::move(extra);
  // The back ends these tests make talk plaintext (a secure test passes its own keys).
  if (std::find(options.extra.begin(), options.extra.end(), "--secret-key") == options.extra.end())
    options.extra.push_back("--insecure");
  options.port = std::move(port);
  return WorkerProcess::Spawn(DgmapProgram(), options);
}

inline std::vector<WorkerProcess> SpawnWorkers(int count, int threads = 1) {
  std::vector<WorkerProcess> workers;
  for (int i = 0; i < count; ++i)
    workers.push_back(SpawnWorker({"--threads", std::to_string(threads), "--quiet"}));
  return workers;
}

inline std::vector<std::string> Endpoints(const std::vector<WorkerProcess>& workers) {
  std::vector<std::string> endpoints;
  for (const WorkerProcess& worker : workers) endpoints.push_back(worker.endpoint());
  return endpoints;
}

// A loopback port that was free a moment ago (for a worker that is started later on a known
// endpoint; the small race is acceptable in tests).
inline int FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = 0;
  bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof address);
  socklen_t length = sizeof address;
  getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length);
  close(fd);
  return ntohs(address.sin_port);
}

// --- raw frames, as a peer (or an attacker) sends them
// ---------------------------------------------

inline zmq::socket_t Socket(zmq::context_t& context, zmq::socket_type type) {
  zmq::socket_t socket(context, type);
  socket.set(zmq::sockopt::linger, 0);
  return socket;
}

inline void SendBytes(zmq::socket_t& socket, const std::string& bytes, bool more = false) {
  (void)socket.send(zmq::buffer(bytes), more ? zmq::send_flags::sndmore | zmq::send_flags::dontwait
                                             : zmq::send_flags::dontwait);
}

// An envelope stamped as a peer stamps it.
inline std::string Encoded(wire::Envelope envelope, std::uint64_t run,
                           std::uint32_t version = kProtocolVersion) {
  envelope.set_protocol_version(version);
  envelope.set_run_id(run);
  envelope.set_sequence(1);
  return envelope.SerializeAsString();
}

// The parts of the next message within `timeout` (none: empty).
inline std::vector<zmq::message_t> ReceiveParts(zmq::socket_t& socket,
                                                std::chrono::milliseconds timeout) {
  std::vector<zmq::message_t> parts;
  zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
  if (zmq::poll(&item, 1, timeout) > 0)
    (void)zmq::recv_multipart(socket, std::back_inserter(parts), zmq::recv_flags::dontwait);
  return parts;
}

// A frame as a valid envelope of `run`, or nothing.
inline std::optional<wire::Envelope> Decoded(const zmq::message_t& frame, std::uint64_t run) {
  wire::Envelope envelope;
  if (!envelope.ParseFromArray(frame.data(), static_cast<int>(frame.size()))) return std::nullopt;
  try {
    Validate(envelope, {});
  } catch (const DecodeError&) {
    return std::nullopt;
  }
  if (run != 0 && envelope.run_id() != run) return std::nullopt;
  return envelope;
}

// Everything a run's outputs are made of.
struct RunRecord {
  std::vector<filter::StepOutcome> outcomes;  // processed scans only
  std::vector<std::vector<geometry::Pose2>> poses;
  std::vector<std::vector<double>> weights;
  std::vector<filter::StampedFramePose> trajectory;
  grid::OccupancyGrid map;
  std::vector<grid::OccupancyGrid> slot_maps;
  std::uint64_t processed = 0;
};

inline RunRecord Run(filter::MatchingBackend& backend,
                     const std::vector<geometry::SensorFrame>& frames,
                     const filter::SlamOptions& options,
                     const std::function<void(std::size_t frame)>& before_frame = {}) {
  filter::SlamSession session(options, backend);
  RunRecord record;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (before_frame) before_frame(i);
    const filter::StepOutcome outcome = session.Add(frames[i]);
    if (!outcome.processed) continue;
    record.outcomes.push_back(outcome);
    std::vector<geometry::Pose2> poses;
    std::vector<double> weights;
    for (const filter::Particle& particle : session.filter().particles()) {
      poses.push_back(particle.pose);
      weights.push_back(particle.weight_sum);
    }
    record.poses.push_back(poses);
    record.weights.push_back(weights);
  }
  record.processed = session.filter().processed_scans();
  record.trajectory = session.BestTrajectory();
  record.map = session.BuildMap();
  for (int slot = 0; slot < options.filter.particles; ++slot)
    record.slot_maps.push_back(backend.Map(slot));
  return record;
}

inline bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }
inline bool SameBits(const geometry::Pose2& a, const geometry::Pose2& b) {
  return SameBits(a.x, b.x) && SameBits(a.y, b.y) && SameBits(a.theta, b.theta);
}

// Same allocated patches with the same cells (the patch tables' geometry may differ).
inline ::testing::AssertionResult SameGrid(const grid::OccupancyGrid& a,
                                           const grid::OccupancyGrid& b) {
  auto check = [](const grid::OccupancyGrid& x, const grid::OccupancyGrid& y,
                  const char* which) -> ::testing::AssertionResult {
    for (int py = x.origin_y(); py < x.origin_y() + x.height(); ++py)
      for (int px = x.origin_x(); px < x.origin_x() + x.width(); ++px) {
        const grid::Patch* p = x.FindPatch(px, py);
        if (p == nullptr) continue;
        const grid::Patch* q = y.FindPatch(px, py);
        if (q == nullptr)
          return ::testing::AssertionFailure()
                 << "patch (" << px << ", " << py << ") only in " << which;
        if (std::memcmp(p->cells.data(), q->cells.data(), sizeof p->cells) != 0)
          return ::testing::AssertionFailure() << "patch (" << px << ", " << py << ") differs";
      }
    return ::testing::AssertionSuccess();
  };
  ::testing::AssertionResult first = check(a, b, "the first");
  if (!first) return first;
  return check(b, a, "the second");
}

inline void ExpectSameRun(const RunRecord& expected, const RunRecord& actual) {
  ASSERT_EQ(expected.processed, actual.processed) << "scans lost";
  ASSERT_EQ(expected.outcomes.size(), actual.outcomes.size());
  for (std::size_t s = 0; s < expected.outcomes.size(); ++s) {
    ASSERT_EQ(expected.outcomes[s].resampled, actual.outcomes[s].resampled) << "step " << s;
    ASSERT_EQ(expected.outcomes[s].score_evaluations, actual.outcomes[s].score_evaluations)
        << "step " << s;
    ASSERT_TRUE(SameBits(expected.outcomes[s].neff, actual.outcomes[s].neff)) << "step " << s;
    for (std::size_t i = 0; i < expected.poses[s].size(); ++i) {
      ASSERT_TRUE(SameBits(expected.poses[s][i], actual.poses[s][i]))
          << "step " << s << " particle " << i;
      ASSERT_TRUE(SameBits(expected.weights[s][i], actual.weights[s][i]))
          << "step " << s << " particle " << i;
    }
  }
  ASSERT_EQ(expected.trajectory.size(), actual.trajectory.size());
  for (std::size_t i = 0; i < expected.trajectory.size(); ++i)
    ASSERT_TRUE(SameBits(expected.trajectory[i].pose, actual.trajectory[i].pose)) << "frame " << i;
  EXPECT_TRUE(SameGrid(expected.map, actual.map)) << "the published map";
  ASSERT_EQ(expected.slot_maps.size(), actual.slot_maps.size());
  for (std::size_t i = 0; i < expected.slot_maps.size(); ++i)
    EXPECT_TRUE(SameGrid(expected.slot_maps[i], actual.slot_maps[i])) << "particle map " << i;
}

}  // namespace dgmap::transport::test
