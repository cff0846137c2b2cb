// The transport's receive path on arbitrary bytes, as Link::Receive runs it: protobuf's parser,
// then Validate (every message kind's checks), then for a valid envelope the map bundle it may
// carry (DecompressBundle with its inflation limits). A rejection is a DecodeError; anything else
// thrown, a crash, a hang or a sanitizer report is a bug. Small limits keep each input cheap.

#include <string>

#include "fuzz/fuzz_target.h"
#include "transport/codec.h"
#include "transport/validate.h"

DGMAP_FUZZ_TARGET(wire_envelope) {
  dgmap::transport::DecodeLimits limits;
  limits.max_message_bytes = std::size_t{1} << 20;
  limits.max_inflated_bytes = std::size_t{4} << 20;
  limits.max_map_patches = std::size_t{1} << 16;
  dgmap::wire::Envelope envelope;
  if (!envelope.ParseFromArray(data, static_cast<int>(size))) return 0;
  try {
    dgmap::transport::Validate(envelope, limits);
    FUZZ_CHECK(dgmap::transport::KindName(envelope) != "none");
    std::string bundle;
    if (envelope.has_work_package()) bundle = envelope.work_package().patches();
    if (envelope.has_work_reply()) bundle = envelope.work_reply().changed_patches();
    if (!bundle.empty()) {
      const dgmap::transport::PatchBundle patches =
          dgmap::transport::DecompressBundle(bundle, limits);
      for (const auto& table : patches.maps) FUZZ_CHECK(table.size() <= limits.max_map_patches);
    }
  } catch (const dgmap::transport::DecodeError&) {
    // The documented rejection.
  }
  return 0;
}
