#pragma once
// The checks of a received message. Every frame a link receives goes through Validate before any
// role sees it: each field against its bounds in wire.proto (field options), then the checks no
// option says, once per message kind (validate.cc).

#include <cstdint>
#include <string_view>

#include "transport/codec.h"

namespace dgmap::transport {

// 2: CURVE-authenticated links; the worker connects back only to the address it saw.
inline constexpr std::uint32_t kProtocolVersion = 2;

// Throws DecodeError unless the envelope is of this protocol version, has a body, and the body
// passes its kind's checks.
void Validate(const wire::Envelope& envelope, const DecodeLimits& limits);

// The message kind's name as in wire.proto ("WorkPackage", …; "none" without a body).
std::string_view KindName(const wire::Envelope& envelope);

// Logs a rejected frame or message at warning level, at most a few lines per second.
void LogRejected(std::string_view where, std::string_view reason);
std::uint64_t RejectedFrames();  // so far in this process

}  // namespace dgmap::transport
