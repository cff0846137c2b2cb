#pragma once
// The checks of a received message, once per message kind. Every frame a link receives goes
// through Validate before any role sees it; a message kind without constraints beyond what
// protobuf's parser checks needs no validator.

#include <cstdint>
#include <functional>
#include <string_view>

#include "transport/codec.h"

namespace dgmap::transport {

// 2: CURVE-authenticated links; the worker connects back only to the address it saw.
inline constexpr std::uint32_t kProtocolVersion = 2;

// Throws DecodeError unless the envelope is of this protocol version, has a body, and the body
// passes its kind's validator.
void Validate(const wire::Envelope& envelope, const DecodeLimits& limits);

// The message kind's name as in wire.proto ("WorkPackage", …; "none" without a body).
std::string_view KindName(const wire::Envelope& envelope);

// Logs a rejected frame or message at warning level, at most a few lines per second.
void LogRejected(std::string_view where, std::string_view reason);
std::uint64_t RejectedFrames();  // so far in this process

// Registers the validator of one message kind (at static initialisation, beside its checks).
template <typename Message>
struct Validator {
  using Check = void (*)(const Message&, const DecodeLimits&);
  explicit Validator(Check check);
};

namespace detail {
void Register(const google::protobuf::Descriptor* (*kind)(),
              std::function<void(const google::protobuf::Message&, const DecodeLimits&)> check);
}  // namespace detail

template <typename Message>
Validator<Message>::Validator(Check check) {
  detail::Register(&Message::descriptor,
                   [check](const google::protobuf::Message& message, const DecodeLimits& limits) {
                     check(static_cast<const Message&>(message), limits);
                   });
}

}  // namespace dgmap::transport
