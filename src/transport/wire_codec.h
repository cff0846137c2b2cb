#pragma once
// Free ToProto/FromProto for every message struct, zstd for map patches, and the Envelope codec
// with the checks that keep a malformed, oversized or foreign frame from doing harm.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

#include "transport/messages.h"
#include "transport/wire.pb.h"

namespace dgmap::transport {

// Bounds on what a peer can make us allocate or compute.
struct DecodeLimits {
  std::size_t max_message_bytes = std::size_t{64} << 20;    // also set as ZMQ_MAXMSGSIZE
  std::size_t max_inflated_bytes = std::size_t{256} << 20;  // a decompressed patch bundle
  std::size_t max_map_patches = std::size_t{1} << 22;       // bounding box of one patch table
};

// A frame that is not a valid message; the text names the field and the value.
class DecodeError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

wire::Pose ToProto(const geometry::Pose2& pose);
geometry::Pose2 FromProto(const wire::Pose& proto);
wire::MatcherOptions ToProto(const matching::MatcherOptions& options);
matching::MatcherOptions FromProto(const wire::MatcherOptions& proto);
wire::GridOptions ToProto(const grid::GridOptions& options);
grid::GridOptions FromProto(const wire::GridOptions& proto);
wire::LaserScan ToProto(const geometry::LaserScan& scan);
geometry::LaserScan FromProto(const wire::LaserScan& proto);
wire::PatchContent ToProto(const PatchContent& content);
PatchContent FromProto(const wire::PatchContent& proto);
wire::PatchTable ToProto(const std::vector<PatchKey>& table);
std::vector<PatchKey> FromProto(const wire::PatchTable& proto, const DecodeLimits& limits);
wire::MapBounds ToProto(const MapBounds& bounds);
MapBounds FromProto(const wire::MapBounds& proto);
wire::WorkerLoad ToProto(const WorkerLoad& load);
WorkerLoad FromProto(const wire::WorkerLoad& proto);

// A bundle as it travels: serialised, then zstd-compressed.
std::string CompressBundle(const PatchBundle& bundle);
PatchBundle DecompressBundle(std::string_view bytes, const DecodeLimits& limits);

wire::WorkPackage ToProto(const WorkPackage& message);
WorkPackage FromProto(const wire::WorkPackage& proto, const DecodeLimits& limits);
wire::WorkReply ToProto(const WorkReply& message);
WorkReply FromProto(const wire::WorkReply& proto, const DecodeLimits& limits);
wire::StartPackage ToProto(const StartPackage& message);
StartPackage FromProto(const wire::StartPackage& proto);
wire::SensorData ToProto(const SensorData& message);
SensorData FromProto(const wire::SensorData& proto);
wire::GoOn ToProto(const GoOn& message);
GoOn FromProto(const wire::GoOn& proto);
wire::IndexMessage ToProto(const IndexMessage& message);
IndexMessage FromProto(const wire::IndexMessage& proto);
wire::ResampleMessage ToProto(const ResampleMessage& message);
ResampleMessage FromProto(const wire::ResampleMessage& proto);
wire::Particles ToProto(const Particles& message);
Particles FromProto(const wire::Particles& proto, const DecodeLimits& limits);
wire::ParticlesAck ToProto(const ParticlesAck& message);
ParticlesAck FromProto(const wire::ParticlesAck& proto);
wire::MissingPatches ToProto(const MissingPatches& message);
MissingPatches FromProto(const wire::MissingPatches& proto, const DecodeLimits& limits);
wire::Ping ToProto(const Ping& message);
Ping FromProto(const wire::Ping& proto);
wire::Pong ToProto(const Pong& message);
Pong FromProto(const wire::Pong& proto);
wire::Recover ToProto(const Recover& message);
Recover FromProto(const wire::Recover& proto);

wire::Envelope ToProto(const Envelope& envelope);
Envelope FromProto(const wire::Envelope& proto, const DecodeLimits& limits);

// The bytes of one frame.
std::string Encode(const Envelope& envelope);

// Throws DecodeError for anything that is not a complete, valid message of this protocol version.
Envelope DecodeOrThrow(const void* data, std::size_t size, const DecodeLimits& limits);

// The receiving side's entry point: a bad frame, or one of a run other than `expected_run` (when
// given), is logged (rate-limited, naming `where` and the reason) and yields nothing.
std::optional<Envelope> Decode(const void* data, std::size_t size, const DecodeLimits& limits,
                               std::optional<std::uint64_t> expected_run, std::string_view where);

// Logs a rejected frame at warning level, at most a few lines per second per process.
void LogRejected(std::string_view where, std::string_view reason);
// Frames rejected by Decode so far in this process (for tests and accounting).
std::uint64_t RejectedFrames();

}  // namespace dgmap::transport
