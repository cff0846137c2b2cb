#pragma once
// Free ToProto/FromProto for every message struct, zstd for map patches, and the Envelope codec
// with the checks that keep a malformed, oversized or foreign frame from doing harm.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

#include "transport/link.h"
#include "transport/messages.h"
#include "transport/wire.pb.h"

namespace dgmap::transport {

wire::WorkerLoad ToProto(const WorkerLoad& load);
WorkerLoad FromProto(const wire::WorkerLoad& proto);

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


}  // namespace dgmap::transport
