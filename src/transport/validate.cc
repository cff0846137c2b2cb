#include "transport/validate.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <unordered_map>

#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <mutex>

namespace dgmap::transport {
namespace {

using google::protobuf::Descriptor;
using Check = std::function<void(const google::protobuf::Message&, const DecodeLimits&)>;

// Registered at static initialisation; resolved by descriptor at the first use (descriptors may
// not be ready before).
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

constexpr std::size_t kMaxBeams = 1 << 16;
constexpr std::size_t kMaxSlots = 1 << 20;
constexpr std::size_t kMaxPackageSlots = 1024;
constexpr double kMaxCoordinate = 1e7;  // metres: poses beyond are garbage

[[noreturn]] void Fail(const std::string& what) { throw DecodeError(what); }

void CheckRange(double value, double low, double high, const char* field) {
  if (!(value >= low && value <= high))
    Fail(std::string(field) + " = " + std::to_string(value) + " is outside [" +
         std::to_string(low) + ", " + std::to_string(high) + "]");
}

// A column of `expected` values (`optional`: or none).
template <typename Repeated>
void CheckCount(const Repeated& values, std::size_t expected, const char* field,
                bool optional = false) {
  const auto n = static_cast<std::size_t>(values.size());
  if (n != expected && !(optional && n == 0))
    Fail(std::string(field) + " has " + std::to_string(n) + " values, expected " +
         std::to_string(expected));
}

template <typename Repeated>
void CheckAtMost(const Repeated& values, std::size_t limit, const char* field) {
  if (static_cast<std::size_t>(values.size()) > limit)
    Fail(std::string(field) + " has " + std::to_string(values.size()) + " values, more than " +
         std::to_string(limit));
}

template <typename Repeated>
void CheckDistinct(const Repeated& slots, const char* field) {
  std::vector<std::uint32_t> sorted(slots.begin(), slots.end());
  std::sort(sorted.begin(), sorted.end());
  if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end())
    Fail(std::string(field) + ": a slot twice");
}

template <typename Values>
void CheckFinite(const Values& values, const char* field) {
  for (double value : values)
    if (!std::isfinite(value)) Fail(std::string(field) + " is not finite");
}

void CheckPoses(const google::protobuf::RepeatedField<double>& poses, const char* field) {
  for (double value : poses) CheckRange(value, -kMaxCoordinate, kMaxCoordinate, field);
}

// Bounds that keep a worker from looping or allocating without end; real settings are far inside.
void CheckMatcher(const wire::MatcherOptions& m) {
  CheckRange(m.max_range(), 0.0, 1e4, "matcher.max_range");
  CheckRange(m.max_urange(), 0.0, 1e4, "matcher.max_urange");
  CheckRange(m.sigma(), 1e-12, 1e6, "matcher.sigma");
  CheckRange(m.kernel_size(), 0, 16, "matcher.kernel_size");
  CheckRange(m.lstep(), 0.0, 1e3, "matcher.lstep");
  CheckRange(m.astep(), 0.0, 1e3, "matcher.astep");
  CheckRange(m.iterations(), 0, 64, "matcher.iterations");
  CheckRange(m.lsigma(), 1e-12, 1e6, "matcher.lsigma");
  CheckRange(m.lskip(), 0, 1 << 16, "matcher.lskip");
  CheckRange(m.minimum_score(), -1e12, 1e12, "matcher.minimum_score");
  CheckRange(m.llsamplerange(), 0.0, 1e3, "matcher.llsamplerange");
  CheckRange(m.llsamplestep(), 0.0, 1e3, "matcher.llsamplestep");
  CheckRange(m.lasamplerange(), 0.0, 1e3, "matcher.lasamplerange");
  CheckRange(m.lasamplestep(), 0.0, 1e3, "matcher.lasamplestep");
  if (m.llsamplestep() > 0 && m.llsamplerange() / m.llsamplestep() > 50)
    Fail("matcher.llsamplerange / llsamplestep > 50");
  if (m.lasamplestep() > 0 && m.lasamplerange() / m.lasamplestep() > 50)
    Fail("matcher.lasamplerange / lasamplestep > 50");
}

void CheckGrid(const wire::GridOptions& g) {
  CheckRange(g.delta(), 1e-3, 100.0, "grid.delta");
  for (double bound : {g.xmin(), g.ymin(), g.xmax(), g.ymax()})
    CheckRange(bound, -1e5, 1e5, "grid extent");
  // The initial patch table is allocated at once: keep it below 4 M entries.
  const double patch_metres = g.delta() * grid::kPatchSize;
  const double columns = std::abs(g.xmax() - g.xmin()) / patch_metres + 2;
  const double rows = std::abs(g.ymax() - g.ymin()) / patch_metres + 2;
  if (columns * rows > static_cast<double>(1 << 22)) Fail("grid extent / delta is too large");
}

void CheckScan(const wire::LaserScan& s) {
  CheckFinite(std::initializer_list<double>{s.stamp(), s.range_min(), s.mount().x(), s.mount().y(),
                                            s.mount().theta()},
              "scan stamp, range_min or mount");
  CheckRange(s.angle_min(), -100.0, 100.0, "scan.angle_min");
  CheckRange(s.angle_increment(), -10.0, 10.0, "scan.angle_increment");
  if (std::isnan(s.range_max())) Fail("scan.range_max is NaN");  // +inf is what some drivers say
  CheckAtMost(s.ranges(), kMaxBeams, "scan.ranges");
  CheckAtMost(s.range_codes(), kMaxBeams, "scan.range_codes");
  if (s.range_divisor() == 0) {
    if (s.range_codes_size() != 0) Fail("scan.range_codes without range_divisor");
    return;
  }
  if (s.range_divisor() > 1000000) Fail("scan.range_divisor out of range");
  const auto exceptions = std::count(s.range_codes().begin(), s.range_codes().end(), 0u);
  if (exceptions != s.ranges_size()) Fail("scan.ranges: not one per range code 0");
}

void CheckLoad(const wire::WorkerLoad& load) {
  CheckRange(load.busy_seconds(), 0.0, 1e9, "load.busy_seconds");
  CheckRange(load.cpu_seconds(), 0.0, 1e12, "load.cpu_seconds");
  CheckRange(load.wall_seconds(), 0.0, 1e12, "load.wall_seconds");
}

// The particles of a WorkPackage or a SensorData: distinct slots, a pose and, if any, the noise
// of each, and the scan.
template <typename Message>
void CheckParticles(const Message& m, const google::protobuf::RepeatedField<double>& poses,
                    std::size_t most, const char* kind) {
  const auto n = static_cast<std::size_t>(m.slot_size());
  const std::string what(kind);
  CheckAtMost(m.slot(), most, (what + ".slot").c_str());
  CheckDistinct(m.slot(), (what + ".slot").c_str());
  CheckCount(poses, 3 * n, (what + " poses").c_str());
  CheckPoses(poses, (what + " poses").c_str());
  CheckCount(m.noise(), 3 * n, (what + ".noise").c_str(), true);
  CheckFinite(m.noise(), (what + ".noise").c_str());
  CheckScan(m.scan());
}

// --- one validator per message kind -----------------------------------------------------------

const Validator<wire::WorkPackage> kWorkPackage([](const wire::WorkPackage& m,
                                                   const DecodeLimits&) {
  if (m.slot_size() == 0) Fail("work_package without particles");
  CheckParticles(m, m.predicted(), kMaxPackageSlots, "work_package");
  CheckCount(m.base(), static_cast<std::size_t>(m.slot_size()), "work_package.base", true);
  for (std::uint64_t base : m.base())
    if (base > m.step())
      Fail("work_package.base: a map from step " + std::to_string(base - 1) + " for step " +
           std::to_string(m.step()));
  CheckMatcher(m.matcher());
  CheckGrid(m.grid());
});

const Validator<wire::WorkReply> kWorkReply([](const wire::WorkReply& m, const DecodeLimits&) {
  const auto n = static_cast<std::size_t>(m.slot_size());
  CheckAtMost(m.slot(), kMaxSlots, "work_reply.slot");
  if (m.pose_step_size() != 0 && m.pose_size() != 0) Fail("work_reply: both pose and pose_step");
  if (m.pose_step_size() != 0)
    CheckCount(m.pose_step(), 3 * n, "work_reply.pose_step");
  else
    CheckCount(m.pose(), 3 * n, "work_reply.pose");
  CheckPoses(m.pose(), "work_reply.pose");
  CheckCount(m.log_likelihood(), n, "work_reply.log_likelihood");
  CheckCount(m.score(), n, "work_reply.score");
  CheckCount(m.matched_beams(), n, "work_reply.matched_beams");
  CheckCount(m.evaluations(), n, "work_reply.evaluations");
  for (std::size_t i = 0; i < n; ++i)  // -inf is a possible likelihood in principle; NaN never is
    if (std::isnan(m.log_likelihood(static_cast<int>(i))) ||
        std::isnan(m.score(static_cast<int>(i))))
      Fail("work_reply: NaN weight");
  if (m.has_bounds() &&
      (m.bounds().width() > (1u << 16) || m.bounds().height() > (1u << 16) ||
       std::abs(m.bounds().origin_x()) > (1 << 24) || std::abs(m.bounds().origin_y()) > (1 << 24)))
    Fail("work_reply.bounds out of range");
  CheckLoad(m.load());
});

const Validator<wire::StartPackage> kStartPackage([](const wire::StartPackage& m,
                                                     const DecodeLimits&) {
  if (m.particle_count() == 0 || m.particle_count() > kMaxSlots)
    Fail("start_package.particle_count = " + std::to_string(m.particle_count()));
  CheckMatcher(m.matcher());
  CheckGrid(m.grid());
  if (m.broadcast_port() == 0 || m.broadcast_port() > 65535 || m.reply_port() == 0 ||
      m.reply_port() > 65535)
    Fail("start_package: invalid port");
});

const Validator<wire::SensorData> kSensorData([](const wire::SensorData& m, const DecodeLimits&) {
  CheckParticles(m, m.pose(), kMaxSlots, "sensor_data");
});

const Validator<wire::IndexMessage> kIndexMessage([](const wire::IndexMessage& m,
                                                     const DecodeLimits&) {
  CheckAtMost(m.owners(), kMaxSlots, "index_message.owners");
  const auto n = static_cast<std::size_t>(m.owners_size());
  CheckCount(m.parents(), n, "index_message.parents", true);
  for (std::uint32_t parent : m.parents())
    if (parent >= n) Fail("index_message.parents: " + std::to_string(parent) + " is not a slot");
  for (std::int32_t owner : m.owners())
    if (owner < -1) Fail("index_message.owners: " + std::to_string(owner));
});

const Validator<wire::ResampleMessage> kResampleMessage([](const wire::ResampleMessage& m,
                                                           const DecodeLimits&) {
  CheckAtMost(m.missing(), kMaxSlots, "resample_message.missing");
});

const Validator<wire::Particles> kParticles([](const wire::Particles& m, const DecodeLimits&) {
  CheckAtMost(m.slot(), kMaxSlots, "particles.slot");
  CheckDistinct(m.slot(), "particles.slot");
});

const Validator<wire::MissingPatches> kMissingPatches([](const wire::MissingPatches& m,
                                                         const DecodeLimits& limits) {
  CheckTable(m.patches(), limits);
  CheckAtMost(m.need_table(), kMaxPackageSlots, "missing_patches.need_table");
});

const Validator<wire::Pong> kPong([](const wire::Pong& m, const DecodeLimits&) {
  CheckLoad(m.load());
});

}  // namespace

namespace detail {
void Register(const Descriptor* (*kind)(), Check check) { Registered().emplace_back(kind, check); }
}  // namespace detail

void Validate(const wire::Envelope& envelope, const DecodeLimits& limits) {
  if (envelope.protocol_version() != kProtocolVersion)
    Fail("protocol version " + std::to_string(envelope.protocol_version()) + ", expected " +
         std::to_string(kProtocolVersion));
  if (envelope.body_case() == wire::Envelope::BODY_NOT_SET) Fail("envelope without a body");
  const auto* field = wire::Envelope::descriptor()->FindFieldByNumber(envelope.body_case());
  const google::protobuf::Message& body = envelope.GetReflection()->GetMessage(envelope, field);
  if (auto check = Checks().find(body.GetDescriptor()); check != Checks().end())
    check->second(body, limits);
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
