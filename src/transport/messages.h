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

namespace dgmap::transport {

inline constexpr std::uint32_t kProtocolVersion = 1;

// A patch's wire name: where it is and which (processed scan, slot) wrote it last. Processing is
// deterministic, so one name stands for one content on every computer.
struct PatchKey {
  std::uint64_t sequence = 0;
  std::uint32_t slot = 0;
  std::int32_t px = 0;
  std::int32_t py = 0;
  friend bool operator==(const PatchKey&, const PatchKey&) = default;
};

struct PatchKeyHash {
  std::size_t operator()(const PatchKey& key) const {
    std::uint64_t h = key.sequence * 0x9e3779b97f4a7c15ULL;
    h ^= (static_cast<std::uint64_t>(key.slot) << 1) + 0x632be59bd9b4e019ULL + (h << 6) + (h >> 2);
    h ^= (static_cast<std::uint64_t>(static_cast<std::uint32_t>(key.px)) << 32 |
          static_cast<std::uint32_t>(key.py)) +
         0x85ebca6b + (h << 6) + (h >> 2);
    return static_cast<std::size_t>(h ^ (h >> 29));
  }
};

struct CellChange {
  std::uint16_t index = 0;  // y * 32 + x inside the patch
  grid::Cell cell;
};

// Cells to write into a patch: into the receiver's current patch at the key's position
// (relative) or into an empty one.
struct PatchContent {
  PatchKey key;
  bool relative = false;
  std::vector<CellChange> cells;  // increasing index
};

struct PatchBundle {
  std::vector<std::vector<PatchKey>> maps;  // patch tables
  std::vector<PatchContent> contents;
};

struct MapBounds {
  int origin_x = 0;
  int origin_y = 0;
  int width = 0;
  int height = 0;
  friend bool operator==(const MapBounds&, const MapBounds&) = default;
};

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

// A pose as steps of its coordinates' bits from another pose (see WorkReply.pose_step).
using PoseStep = std::array<std::int64_t, 3>;
PoseStep StepBetween(const geometry::Pose2& from, const geometry::Pose2& to);
geometry::Pose2 ApplyStep(const geometry::Pose2& from, const PoseStep& step);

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
