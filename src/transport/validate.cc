#include "transport/validate.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <unordered_map>

#include <spdlog/spdlog.h>

namespace dgmap::transport {
namespace {

using google::protobuf::Descriptor;
using google::protobuf::FieldDescriptor;
using google::protobuf::Message;
using Check = std::function<void(const Message&, const DecodeLimits&)>;

// The checks no field option says, by message kind: registered at static initialisation beside
// them (below), resolved by descriptor at the first use (descriptors may not be ready before).
std::vector<std::pair<const Descriptor* (*)(), Check>>& Registered() {
  static std::vector<std::pair<const Descriptor* (*)(), Check>> registered;
  return registered;
}

const std::unordered_map<const Descriptor*, Check>& Checks() {
  static const std::unordered_map<const Descriptor*, Check> checks = [] {
    std::unordered_map<const Descriptor*, Check> by_kind;
    for (auto& [kind, check] : Registered()) by_kind.emplace(kind(), check);
    return by_kind;
  }();
  return checks;
}

template <typename Kind>
struct Validator {
  explicit Validator(void (*check)(const Kind&, const DecodeLimits&)) {
    Registered().emplace_back(&Kind::descriptor, [check](const Message& m, const DecodeLimits& l) {
      check(static_cast<const Kind&>(m), l);
    });
  }
};

[[noreturn]] void Fail(const std::string& what) { throw DecodeError(what); }

// A number field's value (index -1) or its value `index` as a double.
double NumberAt(const Message& m, const FieldDescriptor* field, int index) {
  const auto* r = m.GetReflection();
  const bool one = index < 0;
  switch (field->cpp_type()) {
    case FieldDescriptor::CPPTYPE_DOUBLE:
      return one ? r->GetDouble(m, field) : r->GetRepeatedDouble(m, field, index);
    case FieldDescriptor::CPPTYPE_FLOAT:
      return one ? r->GetFloat(m, field) : r->GetRepeatedFloat(m, field, index);
    case FieldDescriptor::CPPTYPE_INT32:
      return one ? r->GetInt32(m, field) : r->GetRepeatedInt32(m, field, index);
    case FieldDescriptor::CPPTYPE_UINT32:
      return one ? r->GetUInt32(m, field) : r->GetRepeatedUInt32(m, field, index);
    case FieldDescriptor::CPPTYPE_INT64:
      return static_cast<double>(one ? r->GetInt64(m, field)
                                     : r->GetRepeatedInt64(m, field, index));
    case FieldDescriptor::CPPTYPE_UINT64:
      return static_cast<double>(one ? r->GetUInt64(m, field)
                                     : r->GetRepeatedUInt64(m, field, index));
    default:
      return 0.0;
  }
}

void CheckMessage(const Message& m, const std::string& where, const DecodeLimits& limits);

// One field against its options (wire.proto): a message field's own fields, a number's range, a
// column's length; and a column of particle slots names none twice (a PatchTable's `slot` column
// is each patch's writer: many patches have the same).
void CheckField(const Message& m, const FieldDescriptor* field, const std::string& where,
                const DecodeLimits& limits) {
  const auto* r = m.GetReflection();
  const google::protobuf::FieldOptions& o = field->options();
  const std::string name = where + field->name();
  if (field->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE) {  // (no repeated ones are sent)
    if (!field->is_repeated() && (!field->containing_oneof() || r->HasField(m, field)))
      CheckMessage(r->GetMessage(m, field), name + ".", limits);
    return;
  }
  const int n = field->is_repeated() ? r->FieldSize(m, field) : 1;
  if (o.HasExtension(wire::most) && static_cast<std::uint32_t>(n) > o.GetExtension(wire::most))
    Fail(name + " has " + std::to_string(n) + " values, more than " +
         std::to_string(o.GetExtension(wire::most)));
  if (o.HasExtension(wire::per_slot)) {
    const auto* slot = m.GetDescriptor()->FindFieldByName("slot");
    if (slot == nullptr) throw std::logic_error(name + ": per_slot in a message without slots");
    const auto expected = static_cast<int>(o.GetExtension(wire::per_slot)) * r->FieldSize(m, slot);
    if (n != expected && !(o.GetExtension(wire::or_none) && n == 0))
      Fail(name + " has " + std::to_string(n) + " values, expected " + std::to_string(expected));
  }
  const bool ranged = o.HasExtension(wire::low) || o.HasExtension(wire::high);
  const double largest = std::numeric_limits<double>::max();
  const double low = o.HasExtension(wire::low) ? o.GetExtension(wire::low) : -largest;
  const double high = o.HasExtension(wire::high) ? o.GetExtension(wire::high) : largest;
  const bool slots = field->name() == "slot" && field->is_repeated() &&
                     field->containing_type() != wire::PatchTable::descriptor();
  std::vector<double> values;
  for (int i = 0; (ranged || slots) && i < n; ++i)
    values.push_back(NumberAt(m, field, field->is_repeated() ? i : -1));
  for (double value : values)
    if (ranged && !(value >= low && value <= high))
      Fail(name + " = " + std::to_string(value) + " is outside [" + std::to_string(low) + ", " +
           std::to_string(high) + "]");
  std::sort(values.begin(), values.end());
  if (slots && std::adjacent_find(values.begin(), values.end()) != values.end())
    Fail(name + ": a slot twice");
}

void CheckMessage(const Message& m, const std::string& where, const DecodeLimits& limits) {
  const Descriptor* kind = m.GetDescriptor();
  for (int i = 0; i < kind->field_count(); ++i) CheckField(m, kind->field(i), where, limits);
  if (auto check = Checks().find(kind); check != Checks().end()) check->second(m, limits);
}

// --- what no field option says, per message kind ----------------------------------------------

const Validator<wire::MatcherOptions> kMatcher([](const wire::MatcherOptions& m,
                                                  const DecodeLimits&) {
  if (m.llsamplestep() > 0 && m.llsamplerange() / m.llsamplestep() > 50)
    Fail("matcher.llsamplerange / llsamplestep > 50");
  if (m.lasamplestep() > 0 && m.lasamplerange() / m.lasamplestep() > 50)
    Fail("matcher.lasamplerange / lasamplestep > 50");
});

const Validator<wire::GridOptions> kGrid([](const wire::GridOptions& g, const DecodeLimits&) {
  // The initial patch table is allocated at once: keep it below 4 M entries.
  const double patch_metres = g.delta() * grid::kPatchSize;
  const double columns = std::abs(g.xmax() - g.xmin()) / patch_metres + 2;
  const double rows = std::abs(g.ymax() - g.ymin()) / patch_metres + 2;
  if (columns * rows > static_cast<double>(1 << 22)) Fail("grid extent / delta is too large");
});

const Validator<wire::LaserScan> kScan([](const wire::LaserScan& s, const DecodeLimits&) {
  if (s.range_divisor() == 0 && s.range_codes_size() != 0)
    Fail("scan.range_codes without range_divisor");
  const auto exceptions = std::count(s.range_codes().begin(), s.range_codes().end(), 0u);
  if (s.range_divisor() != 0 && exceptions != s.ranges_size())
    Fail("scan.ranges: not one per range code 0");
});

const Validator<wire::PatchTable> kTable([](const wire::PatchTable& t, const DecodeLimits& limits) {
  CheckTable(t, limits);
});

const Validator<wire::WorkPackage> kWorkPackage([](const wire::WorkPackage& m,
                                                   const DecodeLimits&) {
  if (m.slot_size() == 0) Fail("work_package without particles");
  for (std::uint64_t base : m.base())
    if (base > m.step())
      Fail("work_package.base: a map from step " + std::to_string(base - 1) + " for step " +
           std::to_string(m.step()));
});

const Validator<wire::WorkReply> kWorkReply([](const wire::WorkReply& m, const DecodeLimits&) {
  if (m.slot_size() != 0 && (m.pose_step_size() == 0) == (m.pose_size() == 0))
    Fail("work_reply: not one of pose and pose_step");
});

const Validator<wire::IndexMessage> kIndexMessage([](const wire::IndexMessage& m,
                                                     const DecodeLimits&) {
  const auto n = static_cast<std::uint32_t>(m.owners_size());
  if (m.parents_size() != 0 && m.parents_size() != m.owners_size())
    Fail("index_message: " + std::to_string(m.parents_size()) + " parents for " +
         std::to_string(n) + " owners");
  for (std::uint32_t parent : m.parents())
    if (parent >= n) Fail("index_message.parents: " + std::to_string(parent) + " is not a slot");
});

}  // namespace

void Validate(const wire::Envelope& envelope, const DecodeLimits& limits) {
  if (envelope.protocol_version() != kProtocolVersion)
    Fail("protocol version " + std::to_string(envelope.protocol_version()) + ", expected " +
         std::to_string(kProtocolVersion));
  if (envelope.body_case() == wire::Envelope::BODY_NOT_SET) Fail("envelope without a body");
  CheckMessage(envelope, "", limits);
}

std::string_view KindName(const wire::Envelope& envelope) {
  if (envelope.body_case() == wire::Envelope::BODY_NOT_SET) return "none";
  return wire::Envelope::descriptor()
      ->FindFieldByNumber(envelope.body_case())
      ->message_type()
      ->name();
}

namespace {
std::atomic<std::uint64_t> rejected_frames{0};
}  // namespace

void LogRejected(std::string_view where, std::string_view reason) {
  ++rejected_frames;
  // At most 10 lines per second, so that a peer flooding garbage cannot flood the log.
  using Clock = std::chrono::steady_clock;
  static std::mutex mutex;
  static Clock::time_point window_start;
  static int lines_in_window = 0;
  static std::uint64_t suppressed = 0;
  std::lock_guard lock(mutex);
  const Clock::time_point now = Clock::now();
  if (now - window_start > std::chrono::seconds(1)) {
    if (suppressed > 0) spdlog::warn("({} more rejected messages not logged)", suppressed);
    window_start = now;
    lines_in_window = 0;
    suppressed = 0;
  }
  if (++lines_in_window > 10) {
    ++suppressed;
    return;
  }
  spdlog::warn("rejected a message on {}: {}", where, reason);
}

std::uint64_t RejectedFrames() { return rejected_frames.load(); }

}  // namespace dgmap::transport
