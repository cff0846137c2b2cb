#include "transport/wire_codec.h"

#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>

namespace dgmap::transport {
namespace {

[[noreturn]] void Fail(const std::string& what) { throw DecodeError(what); }

constexpr std::size_t kMaxSlots = 1 << 20;

void CheckFinite(double value, const char* field) {
  if (!std::isfinite(value)) Fail(std::string(field) + " is not finite");
}

template <typename Repeated>
void CheckCount(const Repeated& values, std::size_t expected, const char* field) {
  if (static_cast<std::size_t>(values.size()) != expected)
    Fail(std::string(field) + " has " + std::to_string(values.size()) + " values, expected " +
         std::to_string(expected));
}

template <typename Repeated>
void CheckAtMost(const Repeated& values, std::size_t limit, const char* field) {
  if (static_cast<std::size_t>(values.size()) > limit)
    Fail(std::string(field) + " has " + std::to_string(values.size()) + " values, more than " +
         std::to_string(limit));
}

geometry::Pose2 PoseAt(const google::protobuf::RepeatedField<double>& poses, std::size_t i) {
  return {poses[static_cast<int>(3 * i)], poses[static_cast<int>(3 * i + 1)],
          poses[static_cast<int>(3 * i + 2)]};
}

void SetPoses(google::protobuf::RepeatedField<double>* poses, const geometry::Pose2& pose) {
  poses->Add(pose.x);
  poses->Add(pose.y);
  poses->Add(pose.theta);
}

bool HasNoise(const filter::ParticleWork& work) {
  return work.noise[0] != 0.0 || work.noise[1] != 0.0 || work.noise[2] != 0.0;
}

}  // namespace

wire::WorkerLoad ToProto(const WorkerLoad& load) {
  wire::WorkerLoad proto;
  proto.set_busy_seconds(load.busy_seconds);
  proto.set_cpu_seconds(load.cpu_seconds);
  proto.set_wall_seconds(load.wall_seconds);
  return proto;
}

WorkerLoad FromProto(const wire::WorkerLoad& proto) {
  return {proto.busy_seconds(), proto.cpu_seconds(), proto.wall_seconds()};
}

wire::WorkPackage ToProto(const WorkPackage& message) {
  wire::WorkPackage proto;
  proto.set_step(message.step);
  proto.mutable_slot()->Add(message.slots.begin(), message.slots.end());
  proto.set_match(message.match);
  *proto.mutable_matcher() = ToProto(message.matcher);
  *proto.mutable_grid() = ToProto(message.grid);
  *proto.mutable_scan() = ToProto(message.scan);
  bool noise = false;
  for (const filter::ParticleWork& work : message.work) {
    SetPoses(proto.mutable_predicted(), work.predicted);
    noise = noise || HasNoise(work);
  }
  if (noise)
    for (const filter::ParticleWork& work : message.work)
      proto.mutable_noise()->Add(work.noise.begin(), work.noise.end());
  proto.set_patches(CompressBundle(message.patches));
  proto.mutable_base()->Add(message.bases.begin(), message.bases.end());
  return proto;
}

WorkPackage FromProto(const wire::WorkPackage& proto, const DecodeLimits& limits) {
  WorkPackage message;
  message.step = proto.step();
  const std::size_t n = static_cast<std::size_t>(proto.slot_size());
  if (n == 0) Fail("work_package without particles");
  CheckAtMost(proto.slot(), 1024, "work_package.slot");
  CheckCount(proto.predicted(), 3 * n, "work_package.predicted");
  if (proto.noise_size() != 0) CheckCount(proto.noise(), 3 * n, "work_package.noise");
  message.slots.assign(proto.slot().begin(), proto.slot().end());
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (message.slots[i] == message.slots[j])
        Fail("work_package: slot " + std::to_string(message.slots[i]) + " twice");
  message.match = proto.match();
  message.matcher = FromProto(proto.matcher());
  message.grid = FromProto(proto.grid());
  message.scan = FromProto(proto.scan());
  message.work.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    message.work[i].predicted = PoseAt(proto.predicted(), i);
    if (proto.noise_size() != 0)
      for (std::size_t k = 0; k < 3; ++k) {
        const double z = proto.noise(static_cast<int>(3 * i + k));
        CheckFinite(z, "work_package.noise");
        message.work[i].noise[k] = z;
      }
  }
  message.patches = DecompressBundle(proto.patches(), limits);
  if (message.patches.maps.size() != n)
    Fail("work_package.patches: " + std::to_string(message.patches.maps.size()) +
         " patch tables for " + std::to_string(n) + " particles");
  if (proto.base_size() != 0) {
    CheckCount(proto.base(), n, "work_package.base");
    message.bases.assign(proto.base().begin(), proto.base().end());
    for (std::size_t i = 0; i < n; ++i) {
      if (message.bases[i] == 0) continue;
      if (message.bases[i] > message.step)
        Fail("work_package.base: a map from step " + std::to_string(message.bases[i] - 1) +
             " for step " + std::to_string(message.step));
      if (!message.patches.maps[i].empty())
        Fail("work_package: slot " + std::to_string(message.slots[i]) +
             " has both a base map and a patch table");
    }
  }
  return message;
}

wire::WorkReply ToProto(const WorkReply& message) {
  wire::WorkReply proto;
  proto.set_step(message.step);
  proto.set_request(message.request);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  const bool steps = !message.pose_steps.empty();
  for (std::size_t i = 0; i < message.results.size(); ++i) {
    const ParticleResult& particle = message.results[i];
    proto.add_slot(particle.slot);
    if (steps) {
      proto.mutable_pose_step()->Add(message.pose_steps[i].begin(), message.pose_steps[i].end());
    } else {
      SetPoses(proto.mutable_pose(), particle.result.pose);
    }
    proto.add_log_likelihood(particle.result.log_likelihood);
    proto.add_score(particle.result.score);
    proto.add_matched_beams(particle.result.matched_beams);
    proto.add_evaluations(particle.result.evaluations);
  }
  if (!message.changed.empty()) {
    PatchBundle bundle;
    bundle.contents = message.changed;
    proto.set_changed_patches(CompressBundle(bundle));
  }
  if (message.bounds) *proto.mutable_bounds() = ToProto(*message.bounds);
  *proto.mutable_load() = ToProto(message.load);
  return proto;
}

WorkReply FromProto(const wire::WorkReply& proto, const DecodeLimits& limits) {
  WorkReply message;
  message.step = proto.step();
  message.request = proto.request();
  message.member = proto.member();
  message.epoch = proto.epoch();
  const std::size_t n = static_cast<std::size_t>(proto.slot_size());
  CheckAtMost(proto.slot(), kMaxSlots, "work_reply.slot");
  const bool steps = proto.pose_step_size() != 0;
  if (steps) {
    CheckCount(proto.pose_step(), 3 * n, "work_reply.pose_step");
    if (proto.pose_size() != 0) Fail("work_reply: both pose and pose_step");
  } else {
    CheckCount(proto.pose(), 3 * n, "work_reply.pose");
  }
  CheckCount(proto.log_likelihood(), n, "work_reply.log_likelihood");
  CheckCount(proto.score(), n, "work_reply.score");
  CheckCount(proto.matched_beams(), n, "work_reply.matched_beams");
  CheckCount(proto.evaluations(), n, "work_reply.evaluations");
  message.results.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const int k = static_cast<int>(i);
    ParticleResult& particle = message.results[i];
    particle.slot = proto.slot(k);
    if (steps) {
      message.pose_steps.push_back(
          {proto.pose_step(3 * k), proto.pose_step(3 * k + 1), proto.pose_step(3 * k + 2)});
    } else {
      particle.result.pose = PoseAt(proto.pose(), i);
    }
    // -inf is a possible likelihood in principle; NaN never is.
    if (std::isnan(proto.log_likelihood(k)) || std::isnan(proto.score(k)))
      Fail("work_reply: NaN weight");
    particle.result.log_likelihood = proto.log_likelihood(k);
    particle.result.score = proto.score(k);
    particle.result.matched_beams = proto.matched_beams(k);
    particle.result.evaluations = proto.evaluations(k);
  }
  if (!proto.changed_patches().empty()) {
    PatchBundle bundle = DecompressBundle(proto.changed_patches(), limits);
    if (!bundle.maps.empty()) Fail("work_reply.changed_patches: unexpected patch tables");
    message.changed = std::move(bundle.contents);
  }
  if (proto.has_bounds()) message.bounds = FromProto(proto.bounds());
  message.load = FromProto(proto.load());
  return message;
}

wire::StartPackage ToProto(const StartPackage& message) {
  wire::StartPackage proto;
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  proto.set_particle_count(message.particle_count);
  *proto.mutable_matcher() = ToProto(message.matcher);
  *proto.mutable_grid() = ToProto(message.grid);
  proto.set_main_host(message.main_host);
  proto.set_broadcast_port(message.broadcast_port);
  proto.set_reply_port(message.reply_port);
  proto.set_next_step(message.next_step);
  return proto;
}

StartPackage FromProto(const wire::StartPackage& proto) {
  StartPackage message;
  message.member = proto.member();
  message.epoch = proto.epoch();
  message.particle_count = proto.particle_count();
  if (message.particle_count == 0 || message.particle_count > kMaxSlots)
    Fail("start_package.particle_count = " + std::to_string(message.particle_count));
  message.matcher = FromProto(proto.matcher());
  message.grid = FromProto(proto.grid());
  if (proto.main_host().size() > 255) Fail("start_package.main_host too long");
  for (char c : proto.main_host())
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == ':' ||
          c == '[' || c == ']' || c == '_'))
      Fail("start_package.main_host has invalid characters");
  message.main_host = proto.main_host();
  if (proto.broadcast_port() == 0 || proto.broadcast_port() > 65535 || proto.reply_port() == 0 ||
      proto.reply_port() > 65535)
    Fail("start_package: invalid port");
  message.broadcast_port = proto.broadcast_port();
  message.reply_port = proto.reply_port();
  message.next_step = proto.next_step();
  return message;
}

wire::SensorData ToProto(const SensorData& message) {
  wire::SensorData proto;
  proto.set_step(message.step);
  proto.set_match(message.match);
  *proto.mutable_scan() = ToProto(message.scan);
  proto.mutable_slot()->Add(message.slots.begin(), message.slots.end());
  bool noise = false;
  for (const filter::ParticleWork& work : message.work) {
    SetPoses(proto.mutable_pose(), work.predicted);
    noise = noise || HasNoise(work);
  }
  if (noise)
    for (const filter::ParticleWork& work : message.work)
      proto.mutable_noise()->Add(work.noise.begin(), work.noise.end());
  return proto;
}

SensorData FromProto(const wire::SensorData& proto) {
  SensorData message;
  message.step = proto.step();
  message.match = proto.match();
  message.scan = FromProto(proto.scan());
  const std::size_t n = static_cast<std::size_t>(proto.slot_size());
  CheckAtMost(proto.slot(), kMaxSlots, "sensor_data.slot");
  CheckCount(proto.pose(), 3 * n, "sensor_data.pose");
  if (proto.noise_size() != 0) CheckCount(proto.noise(), 3 * n, "sensor_data.noise");
  message.slots.assign(proto.slot().begin(), proto.slot().end());
  message.work.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    message.work[i].predicted = PoseAt(proto.pose(), i);
    if (proto.noise_size() != 0)
      for (std::size_t k = 0; k < 3; ++k) {
        const double z = proto.noise(static_cast<int>(3 * i + k));
        CheckFinite(z, "sensor_data.noise");
        message.work[i].noise[k] = z;
      }
  }
  return message;
}

wire::GoOn ToProto(const GoOn& message) {
  wire::GoOn proto;
  proto.set_next_step(message.next_step);
  return proto;
}

GoOn FromProto(const wire::GoOn& proto) { return {proto.next_step()}; }

wire::IndexMessage ToProto(const IndexMessage& message) {
  wire::IndexMessage proto;
  proto.set_next_step(message.next_step);
  proto.mutable_parents()->Add(message.parents.begin(), message.parents.end());
  proto.mutable_owners()->Add(message.owners.begin(), message.owners.end());
  return proto;
}

IndexMessage FromProto(const wire::IndexMessage& proto) {
  CheckAtMost(proto.owners(), kMaxSlots, "index_message.owners");
  const std::size_t n = static_cast<std::size_t>(proto.owners_size());
  if (proto.parents_size() != 0) CheckCount(proto.parents(), n, "index_message.parents");
  IndexMessage message;
  message.next_step = proto.next_step();
  message.parents.assign(proto.parents().begin(), proto.parents().end());
  for (std::uint32_t parent : message.parents)
    if (parent >= n) Fail("index_message.parents: " + std::to_string(parent) + " is not a slot");
  message.owners.assign(proto.owners().begin(), proto.owners().end());
  for (std::int32_t owner : message.owners)
    if (owner < -1) Fail("index_message.owners: " + std::to_string(owner));
  return message;
}

wire::ResampleMessage ToProto(const ResampleMessage& message) {
  wire::ResampleMessage proto;
  proto.set_next_step(message.next_step);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  proto.mutable_missing()->Add(message.missing.begin(), message.missing.end());
  return proto;
}

ResampleMessage FromProto(const wire::ResampleMessage& proto) {
  CheckAtMost(proto.missing(), kMaxSlots, "resample_message.missing");
  ResampleMessage message;
  message.next_step = proto.next_step();
  message.member = proto.member();
  message.epoch = proto.epoch();
  message.missing.assign(proto.missing().begin(), proto.missing().end());
  return message;
}

wire::Particles ToProto(const Particles& message) {
  wire::Particles proto;
  proto.set_next_step(message.next_step);
  proto.set_transfer(message.transfer);
  proto.mutable_slot()->Add(message.slots.begin(), message.slots.end());
  proto.set_patches(CompressBundle(message.patches));
  return proto;
}

Particles FromProto(const wire::Particles& proto, const DecodeLimits& limits) {
  CheckAtMost(proto.slot(), kMaxSlots, "particles.slot");
  Particles message;
  message.next_step = proto.next_step();
  message.transfer = proto.transfer();
  message.slots.assign(proto.slot().begin(), proto.slot().end());
  message.patches = DecompressBundle(proto.patches(), limits);
  if (message.patches.maps.size() != message.slots.size())
    Fail("particles: " + std::to_string(message.patches.maps.size()) + " patch tables for " +
         std::to_string(message.slots.size()) + " slots");
  return message;
}

wire::ParticlesAck ToProto(const ParticlesAck& message) {
  wire::ParticlesAck proto;
  proto.set_transfer(message.transfer);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  return proto;
}

ParticlesAck FromProto(const wire::ParticlesAck& proto) {
  return {proto.transfer(), proto.member(), proto.epoch()};
}

wire::MissingPatches ToProto(const MissingPatches& message) {
  wire::MissingPatches proto;
  proto.set_request(message.request);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  *proto.mutable_patches() = ToProto(message.patches);
  proto.mutable_need_table()->Add(message.need_table.begin(), message.need_table.end());
  return proto;
}

MissingPatches FromProto(const wire::MissingPatches& proto, const DecodeLimits& limits) {
  MissingPatches message;
  message.request = proto.request();
  message.member = proto.member();
  message.epoch = proto.epoch();
  CheckTable(proto.patches(), limits);
  message.patches = FromProto(proto.patches());
  CheckAtMost(proto.need_table(), 1024, "missing_patches.need_table");
  message.need_table.assign(proto.need_table().begin(), proto.need_table().end());
  return message;
}

wire::Ping ToProto(const Ping& message) {
  wire::Ping proto;
  proto.set_nonce(message.nonce);
  return proto;
}

Ping FromProto(const wire::Ping& proto) { return {proto.nonce()}; }

wire::Pong ToProto(const Pong& message) {
  wire::Pong proto;
  proto.set_nonce(message.nonce);
  proto.set_instance(message.instance);
  proto.set_threads(message.threads);
  *proto.mutable_load() = ToProto(message.load);
  proto.set_in_session(message.in_session);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  proto.set_next_step(message.next_step);
  return proto;
}

Pong FromProto(const wire::Pong& proto) {
  Pong message;
  message.nonce = proto.nonce();
  message.instance = proto.instance();
  message.threads = proto.threads();
  message.load = FromProto(proto.load());
  message.in_session = proto.in_session();
  message.member = proto.member();
  message.epoch = proto.epoch();
  message.next_step = proto.next_step();
  return message;
}

wire::Recover ToProto(const Recover& message) {
  wire::Recover proto;
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  proto.set_step(message.step);
  return proto;
}

Recover FromProto(const wire::Recover& proto) {
  return {proto.member(), proto.epoch(), proto.step()};
}

wire::Envelope ToProto(const Envelope& envelope) {
  wire::Envelope proto;
  proto.set_protocol_version(envelope.protocol_version);
  proto.set_run_id(envelope.run_id);
  proto.set_sequence(envelope.sequence);
  std::visit(
      [&proto](const auto& body) {
        using T = std::decay_t<decltype(body)>;
        if constexpr (std::is_same_v<T, WorkPackage>)
          *proto.mutable_work_package() = ToProto(body);
        else if constexpr (std::is_same_v<T, WorkReply>)
          *proto.mutable_work_reply() = ToProto(body);
        else if constexpr (std::is_same_v<T, StartPackage>)
          *proto.mutable_start_package() = ToProto(body);
        else if constexpr (std::is_same_v<T, SensorData>)
          *proto.mutable_sensor_data() = ToProto(body);
        else if constexpr (std::is_same_v<T, IndexMessage>)
          *proto.mutable_index_message() = ToProto(body);
        else if constexpr (std::is_same_v<T, ResampleMessage>)
          *proto.mutable_resample_message() = ToProto(body);
        else if constexpr (std::is_same_v<T, Particles>)
          *proto.mutable_particles() = ToProto(body);
        else if constexpr (std::is_same_v<T, GoOn>)
          *proto.mutable_go_on() = ToProto(body);
        else if constexpr (std::is_same_v<T, MissingPatches>)
          *proto.mutable_missing_patches() = ToProto(body);
        else if constexpr (std::is_same_v<T, ParticlesAck>)
          *proto.mutable_particles_ack() = ToProto(body);
        else if constexpr (std::is_same_v<T, Ping>)
          *proto.mutable_ping() = ToProto(body);
        else if constexpr (std::is_same_v<T, Pong>)
          *proto.mutable_pong() = ToProto(body);
        else if constexpr (std::is_same_v<T, Recover>)
          *proto.mutable_recover() = ToProto(body);
        else if constexpr (std::is_same_v<T, EndSession>)
          proto.mutable_end_session();
      },
      envelope.body);
  return proto;
}

Envelope FromProto(const wire::Envelope& proto, const DecodeLimits& limits) {
  if (proto.protocol_version() != kProtocolVersion)
    Fail("protocol version " + std::to_string(proto.protocol_version()) + ", expected " +
         std::to_string(kProtocolVersion));
  Envelope envelope;
  envelope.protocol_version = proto.protocol_version();
  envelope.run_id = proto.run_id();
  envelope.sequence = proto.sequence();
  switch (proto.body_case()) {
    case wire::Envelope::kWorkPackage:
      envelope.body = FromProto(proto.work_package(), limits);
      break;
    case wire::Envelope::kWorkReply:
      envelope.body = FromProto(proto.work_reply(), limits);
      break;
    case wire::Envelope::kStartPackage:
      envelope.body = FromProto(proto.start_package());
      break;
    case wire::Envelope::kSensorData:
      envelope.body = FromProto(proto.sensor_data());
      break;
    case wire::Envelope::kIndexMessage:
      envelope.body = FromProto(proto.index_message());
      break;
    case wire::Envelope::kResampleMessage:
      envelope.body = FromProto(proto.resample_message());
      break;
    case wire::Envelope::kParticles:
      envelope.body = FromProto(proto.particles(), limits);
      break;
    case wire::Envelope::kGoOn:
      envelope.body = FromProto(proto.go_on());
      break;
    case wire::Envelope::kMissingPatches:
      envelope.body = FromProto(proto.missing_patches(), limits);
      break;
    case wire::Envelope::kParticlesAck:
      envelope.body = FromProto(proto.particles_ack());
      break;
    case wire::Envelope::kPing:
      envelope.body = FromProto(proto.ping());
      break;
    case wire::Envelope::kPong:
      envelope.body = FromProto(proto.pong());
      break;
    case wire::Envelope::kRecover:
      envelope.body = FromProto(proto.recover());
      break;
    case wire::Envelope::kEndSession:
      envelope.body = EndSession{};
      break;
    case wire::Envelope::BODY_NOT_SET:
      Fail("envelope without a body");
  }
  return envelope;
}

std::string Encode(const Envelope& envelope) { return ToProto(envelope).SerializeAsString(); }

Envelope DecodeOrThrow(const void* data, std::size_t size, const DecodeLimits& limits) {
  if (size > limits.max_message_bytes)
    Fail("frame of " + std::to_string(size) + " bytes, more than " +
         std::to_string(limits.max_message_bytes));
  if (size == 0) Fail("empty frame");
  wire::Envelope proto;
  // ParseFromArray rejects truncated and malformed input (it never reads past `size`).
  if (!proto.ParseFromArray(data, static_cast<int>(size)))
    Fail("not a wire::Envelope (" + std::to_string(size) + " bytes)");
  Validate(proto, limits);
  return FromProto(proto, limits);
}

std::optional<Envelope> Decode(const void* data, std::size_t size, const DecodeLimits& limits,
                               std::optional<std::uint64_t> expected_run, std::string_view where) {
  try {
    Envelope envelope = DecodeOrThrow(data, size, limits);
    if (expected_run && envelope.run_id != *expected_run) {
      LogRejected(where, "a " + std::string(BodyName(envelope.body)) + " of run " +
                             std::to_string(envelope.run_id) + ", not of this run " +
                             std::to_string(*expected_run));
      return std::nullopt;
    }
    return envelope;
  } catch (const DecodeError& error) {
    LogRejected(where, error.what());
  } catch (const std::exception& error) {  // bad_alloc and the like: still not a crash
    LogRejected(where, std::string("decoder failure: ") + error.what());
  }
  return std::nullopt;
}



const char* BodyName(const Body& body) {
  static constexpr const char* kNames[] = {"WorkPackage",  "WorkReply",    "StartPackage",
                                           "SensorData",   "IndexMessage", "ResampleMessage",
                                           "Particles",    "GoOn",         "MissingPatches",
                                           "ParticlesAck", "Ping",         "Pong",
                                           "Recover",      "EndSession"};
  static_assert(std::size(kNames) == std::variant_size_v<Body>);
  return kNames[body.index()];
}

}  // namespace dgmap::transport
