#pragma once
// The messages of both architectures as plain value structs (names as in the paper), with free
// ToProto/FromProto beside them in wire_codec.h. Nothing here knows about sockets.

#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <variant>
#include <vector>

#include "filter/matching_backend.h"
#include "geometry/laser_scan.h"
#include "grid/occupancy_grid.h"
#include "matching/scan_matcher.h"
#include "transport/codec.h"
#include "transport/validate.h"

namespace dgmap::transport {

struct WorkerLoad {
  double busy_seconds = 0.0;
  double cpu_seconds = 0.0;
  double wall_seconds = 0.0;
};

struct ParticleResult {
  std::uint32_t slot = 0;
  matching::MatchResult result;
};

struct WorkPackage {
  std::uint64_t step = 0;
  std::vector<std::uint32_t> slots;
  bool match = true;
  matching::MatcherOptions matcher;
  grid::GridOptions grid;
  geometry::LaserScan scan;
  std::vector<filter::ParticleWork> work;  // one per slot
  PatchBundle patches;  // maps[i]: the table of slots[i]; contents: what the worker lacks
  // Empty, or one per slot: 0, maps[i] is the map; s + 1, the map is the one the worker made for
  // slots[i] at step s (maps[i] is then empty), so that it need not be named again.
  std::vector<std::uint64_t> bases;
};

struct WorkReply {
  std::uint64_t step = 0;
  std::uint64_t request = 0;
  std::uint32_t member = 0;
  std::uint32_t epoch = 0;
  std::vector<ParticleResult> results;
  // When not empty (one per result): the poses are these steps from the predicted poses, and
  // results[i].result.pose is to be filled in by the receiver.
  std::vector<PoseStep> pose_steps;
  std::vector<PatchContent> changed;  // Stateless: relative to the map that was sent
  std::optional<MapBounds> bounds;    // when the patch table grew
  WorkerLoad load;
};

struct StartPackage {
  std::uint32_t member = 0;
  std::uint32_t epoch = 0;
  std::uint32_t particle_count = 0;
  matching::MatcherOptions matcher;
  grid::GridOptions grid;
  std::string main_host;
  std::uint32_t broadcast_port = 0;
  std::uint32_t reply_port = 0;
  std::uint64_t next_step = 0;
};

struct SensorData {
  std::uint64_t step = 0;
  bool match = true;
  geometry::LaserScan scan;
  std::vector<std::uint32_t> slots;
  std::vector<filter::ParticleWork> work;  // one per slot
};

struct GoOn {
  std::uint64_t next_step = 0;
};

struct IndexMessage {
  std::uint64_t next_step = 0;
  std::vector<std::uint32_t> parents;  // empty: identity
  std::vector<std::int32_t> owners;    // member per slot, -1: the main robot
};

struct ResampleMessage {
  std::uint64_t next_step = 0;
  std::uint32_t member = 0;
  std::uint32_t epoch = 0;
  std::vector<std::uint32_t> missing;
};

struct Particles {
  std::uint64_t next_step = 0;
  std::uint64_t transfer = 0;
  std::vector<std::uint32_t> slots;
  PatchBundle patches;  // maps[i]: the table of slots[i]
};

struct ParticlesAck {
  std::uint64_t transfer = 0;
  std::uint32_t member = 0;
  std::uint32_t epoch = 0;
};

struct MissingPatches {
  std::uint64_t request = 0;
  std::uint32_t member = 0;
  std::uint32_t epoch = 0;
  std::vector<PatchKey> patches;
  std::vector<std::uint32_t> need_table;  // Stateless: slots whose base map the worker lacks
};

struct Ping {
  std::uint64_t nonce = 0;
};

struct Pong {
  std::uint64_t nonce = 0;
  std::uint64_t instance = 0;
  std::uint32_t threads = 0;
  WorkerLoad load;
  bool in_session = false;
  std::uint32_t member = 0;
  std::uint32_t epoch = 0;
  std::uint64_t next_step = 0;
};

struct Recover {
  std::uint32_t member = 0;
  std::uint32_t epoch = 0;
  std::uint64_t step = 0;
};

struct EndSession {};

using Body =
    std::variant<WorkPackage, WorkReply, StartPackage, SensorData, IndexMessage, ResampleMessage,
                 Particles, GoOn, MissingPatches, ParticlesAck, Ping, Pong, Recover, EndSession>;

struct Envelope {
  std::uint32_t protocol_version = kProtocolVersion;
  std::uint64_t run_id = 0;
  std::uint64_t sequence = 0;
  Body body;
};

// The message type's name as in the paper (for logs and accounting).
const char* BodyName(const Body& body);

}  // namespace dgmap::transport
