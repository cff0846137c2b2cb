#pragma once
// The domain data that messages carry (scans, poses, options, map patches) as value types, and
// their wire form. Control fields travel as the generated wire:: types themselves; validate.h
// checks a received message once, so the conversions here from the wire assume it valid, except
// DecompressBundle, which checks what it inflates.

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <unordered_set>
#include <vector>

#include "filter/matching_backend.h"
#include "transport/wire.pb.h"

namespace dgmap::transport {

// The time the protocol machines are given (they read no clock themselves).
using Time = std::chrono::steady_clock::time_point;
inline double Seconds(Time::duration duration) {
  return std::chrono::duration<double>(duration).count();
}

// Bounds on what one message can make us allocate or compute, sized from the biggest legitimate
// messages measured, with headroom (docs/SECURITY.md, "Budgets").
struct DecodeLimits {
  std::size_t max_message_bytes = std::size_t{32} << 20;   // also set as ZMQ_MAXMSGSIZE
  std::size_t max_inflated_bytes = std::size_t{32} << 20;  // a decompressed patch bundle
  std::size_t max_map_patches = std::size_t{1} << 18;      // bounding box of one patch table
  std::size_t max_bundle_patches = std::size_t{1} << 18;   // … of all a bundle's tables
  std::size_t max_bundle_contents = std::size_t{1} << 16;  // patches (8 KiB each) it makes
  int send_queue = 1000;     // ZMQ_SNDHWM: messages queued per connection
  int receive_queue = 1000;  // ZMQ_RCVHWM (the worker's ROUTER: 16)
};

// A frame that is not a valid message; the text names the field and the value.
class DecodeError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
// A valid message that the receiver's budgets have no room for now (a worker answers Busy).
class OverBudget : public DecodeError {
 public:
  using DecodeError::DecodeError;
};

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
  std::size_t operator()(const PatchKey& key) const;
};
using KeySet = std::unordered_set<PatchKey, PatchKeyHash>;

struct CellChange {
  std::uint16_t index = 0;  // y * 32 + x inside the patch
  grid::Cell cell;
};

// Cells to write into the receiver's current patch at the key's position (relative) or into an
// empty one.
struct PatchContent {
  PatchKey key;
  bool relative = false;
  std::vector<CellChange> cells;  // increasing index
};

struct PatchBundle {
  std::vector<std::vector<PatchKey>> maps;  // patch tables
  std::vector<PatchContent> contents;
};

struct MapBounds {  // of a patch table, in patches
  int origin_x = 0;
  int origin_y = 0;
  int width = 0;
  int height = 0;
  friend bool operator==(const MapBounds&, const MapBounds&) = default;
};

// The options a WorkPackage or a StartPackage carries.
void SetOptions(wire::MatcherOptions& to_matcher, wire::GridOptions& to_grid,
                const matching::MatcherOptions& matcher, const grid::GridOptions& grid);
template <typename Message>
void SetOptions(Message& message, const matching::MatcherOptions& matcher,
                const grid::GridOptions& grid) {
  SetOptions(*message.mutable_matcher(), *message.mutable_grid(), matcher, grid);
}
matching::MatcherOptions FromProto(const wire::MatcherOptions& proto);
grid::GridOptions FromProto(const wire::GridOptions& proto);
wire::LaserScan ToProto(const geometry::LaserScan& scan);
geometry::LaserScan FromProto(const wire::LaserScan& proto);
wire::MapBounds ToProto(const MapBounds& bounds);
MapBounds FromProto(const wire::MapBounds& proto);
wire::PatchTable ToProto(const std::vector<PatchKey>& table);
std::vector<PatchKey> FromProto(const wire::PatchTable& proto);

using Column = google::protobuf::RepeatedField<double>;
// Poses (x, y, theta per particle) and proposal noise (3 per particle, or none when all zero).
void AddWork(std::span<const filter::ParticleWork> work, Column* poses, Column* noise);
std::vector<filter::ParticleWork> WorkOf(const Column& poses, const Column& noise);

// One particle's result in a WorkReply: its pose as such, or as a step from `from` when given.
void AddResult(wire::WorkReply& reply, std::uint32_t slot, const matching::MatchResult& result,
               const geometry::Pose2* from = nullptr);
// Result i of a reply (pose steps are applied to `predicted`).
matching::MatchResult ResultAt(const wire::WorkReply& reply, int i,
                               const geometry::Pose2& predicted = {});

// A bundle as it travels: serialised, then zstd-compressed. DecompressBundle throws DecodeError.
std::string CompressBundle(const PatchBundle& bundle);
PatchBundle DecompressBundle(std::string_view bytes, const DecodeLimits& limits);
// The checks of a patch table from a peer (also used by MissingPatches); its bounding box's area.
std::size_t CheckTable(const wire::PatchTable& proto, const DecodeLimits& limits);

}  // namespace dgmap::transport
