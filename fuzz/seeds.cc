// The seed inputs of the map_bundle and worker_session targets, made with the transport's own
// encoders (so they follow the wire format as it is): `fuzz_seeds fuzz/corpus` writes them into
// fuzz/corpus/NAME/ (the files named here only: crash inputs kept there stay), and
// fuzz_replay_test's Seeds.AreCurrent fails when a committed seed differs from what this writes.

#include "fuzz/seeds.h"

#include <zstd.h>

#include <cmath>
#include <utility>

#include "fuzz/session_script.h"
#include "transport/codec.h"
#include "transport/validate.h"

namespace dgmap::fuzz {
namespace {

using transport::PatchBundle;
using transport::PatchContent;
using transport::PatchKey;

// --- map_bundle ------------------------------------------------------------------------------

PatchContent Content(PatchKey key, bool relative, int cells) {
  PatchContent content{key, relative, {}};
  for (int i = 0; i < cells; ++i)
    content.cells.push_back({static_cast<std::uint16_t>(37 * i + 5),
                             {static_cast<std::uint16_t>(1000 * i), 32768, 2, 3}});
  return content;
}

std::string Prefixed(char first, const std::string& rest) {
  std::string bytes;  // (not first + rest: GCC 12 warns of an overlap that cannot be)
  bytes.reserve(rest.size() + 1);
  bytes.push_back(first);
  bytes.append(rest);
  return bytes;
}

// The target's two frames: 0 + the serialised PatchBundle, 1 + the zstd frame as sent.
std::string Serialised(const PatchBundle& bundle) {
  const std::string frame = transport::CompressBundle(bundle);
  std::string raw(ZSTD_getFrameContentSize(frame.data(), frame.size()), '\0');
  raw.resize(ZSTD_decompress(raw.data(), raw.size(), frame.data(), frame.size()));
  return Prefixed('\0', raw);
}
std::string Frame(const PatchBundle& bundle) {
  return Prefixed('\1', transport::CompressBundle(bundle));
}

void BundleSeeds(std::vector<Seed>& seeds) {
  const PatchKey a{3, 1, 0, 0}, b{3, 1, 1, 0}, c{5, 2, -1, 2}, d{4, 0, 1, 0};
  const PatchBundle empty_tables{{{}, {}, {}}, {}};
  const PatchBundle shared{{{a, b}, {a, b, c}},
                           {Content(a, false, 3), Content(b, false, 1), Content(c, false, 12)}};
  const PatchBundle missing{{{a, d}}, {Content(a, false, 2)}};
  const PatchBundle relative{{}, {Content(a, true, 4), Content(c, true, 1)}};
  const PatchBundle same_place{{{b, d}}, {Content(b, false, 2), Content(d, false, 2)}};
  seeds.push_back({"map_bundle", "empty_tables", Serialised(empty_tables)});
  seeds.push_back({"map_bundle", "shared_patches", Serialised(shared)});
  seeds.push_back({"map_bundle", "shared_patches.zst", Frame(shared)});
  seeds.push_back({"map_bundle", "missing_patch", Serialised(missing)});
  seeds.push_back({"map_bundle", "relative_contents.zst", Frame(relative)});
  seeds.push_back({"map_bundle", "one_position_twice", Serialised(same_place)});
}

// --- worker_session --------------------------------------------------------------------------

constexpr std::uint8_t kMember = 1;
constexpr std::uint8_t kNext = 7;

std::string Bytes(wire::Envelope envelope) {
  envelope.set_protocol_version(transport::kProtocolVersion);
  return envelope.SerializeAsString();
}

// Slots 1 and 2 are member 1's (of 4), parents as given.
std::string Index(std::uint64_t next_step, std::vector<std::uint32_t> parents = {}) {
  wire::Envelope envelope;
  wire::IndexMessage& index = *envelope.mutable_index_message();
  index.set_next_step(next_step);
  for (int owner : {0, 1, 1, -1}) index.add_owners(owner);
  index.mutable_parents()->Add(parents.begin(), parents.end());
  return Bytes(envelope);
}

std::string GoOn(std::uint64_t next_step) {
  wire::Envelope envelope;
  envelope.mutable_go_on()->set_next_step(next_step);
  return Bytes(envelope);
}

// A room's walls seen from near its middle: 181 beams over half a turn.
geometry::LaserScan Scan() {
  geometry::LaserScan scan;
  scan.angle_min = -M_PI / 2;
  scan.angle_increment = M_PI / 180;
  scan.range_max = 30.0;
  for (int i = 0; i <= 180; ++i) {
    const double angle = scan.beam_angle(static_cast<std::size_t>(i));
    const double wall = std::min(3.0 / std::max(std::abs(std::cos(angle)), 1e-3),
                                 2.0 / std::max(std::abs(std::sin(angle)), 1e-3));
    scan.ranges.push_back(static_cast<float>(std::round(wall * 1000.0) / 1000.0));
  }
  return scan;
}

std::string Sensor(std::uint64_t step, std::vector<std::uint32_t> slots = {1, 2}) {
  wire::Envelope envelope;
  wire::SensorData& sensor = *envelope.mutable_sensor_data();
  sensor.set_step(step);
  sensor.set_match(true);
  *sensor.mutable_scan() = transport::ToProto(Scan());
  std::vector<filter::ParticleWork> work(slots.size());
  for (std::size_t i = 0; i < work.size(); ++i) work[i].predicted = {0.01 * i, 0.0, 0.02};
  transport::AddWork(work, sensor.mutable_pose(), sensor.mutable_noise());
  sensor.mutable_slot()->Add(slots.begin(), slots.end());
  return Bytes(envelope);
}

std::string Transfer(std::uint64_t next_step, std::uint64_t transfer,
                     std::vector<std::uint32_t> slots, PatchBundle bundle = {}) {
  wire::Envelope envelope;
  wire::Particles& particles = *envelope.mutable_particles();
  particles.set_next_step(next_step);
  particles.set_transfer(transfer);
  particles.mutable_slot()->Add(slots.begin(), slots.end());
  bundle.maps.resize(slots.size());
  particles.set_patches(transport::CompressBundle(bundle));
  return Bytes(envelope);
}

void SessionSeeds(std::vector<Seed>& seeds) {
  const ScriptHeader four{kMember, 3, 3, kNext};
  auto add = [&seeds](const char* name, const ScriptWriter& script) {
    seeds.push_back({"worker_session", name, script.bytes()});
  };
  // Handshake, a step, GoOn, a step whose results come in two batches (the second by age).
  add("two_steps", ScriptWriter(four)
                       .Message(Index(kNext))
                       .Message(Transfer(kNext, 1, {1, 2}))
                       .Message(Sensor(kNext))
                       .AllResults()
                       .Message(GoOn(kNext + 1))
                       .Message(Sensor(kNext + 1))
                       .Results(1)
                       .Wait(60)
                       .AllResults());
  // The next step's messages while this one is processed: buffered, then taken in order.
  add("early_messages", ScriptWriter(four)
                            .Message(Index(kNext))
                            .Message(Transfer(kNext, 1, {1, 2}))
                            .Message(Sensor(kNext))
                            .Message(Sensor(kNext + 1))
                            .Message(GoOn(kNext + 1))
                            .Results(1, true)
                            .AllResults()
                            .AllResults());
  // A transfer naming a patch it does not carry (MissingPatches), then one that carries it.
  const PatchKey absent{5, 0, 0, 0};
  PatchBundle named{{{absent}, {}}, {}};
  PatchBundle carried = named;
  carried.contents.push_back({absent, false, {{3, {0, 0, 1, 1}}}});
  add("missing_patches", ScriptWriter(four)
                             .Message(Index(kNext))
                             .Message(Transfer(kNext, 1, {1, 2}, named))
                             .Message(Transfer(kNext, 2, {1, 2}, carried))
                             .Message(Sensor(kNext))
                             .AllResults());
  // Resampling: parents not held here (ResampleMessage names them), the IndexMessage again (the
  // ResampleMessage again), the transfer, and its Particles again after the Ack (the Ack again).
  add("resample", ScriptWriter(four)
                      .Message(Index(kNext))
                      .Message(Transfer(kNext, 1, {1, 2}))
                      .Message(Sensor(kNext))
                      .AllResults()
                      .Message(Index(kNext + 1, {0, 0, 3, 1}))
                      .Message(Index(kNext + 1, {0, 0, 3, 1}))
                      .Message(Transfer(kNext + 1, 2, {1, 2}))
                      .Message(Transfer(kNext + 1, 2, {1, 2}))
                      .Message(Sensor(kNext + 1))
                      .Results(1)
                      .AllResults());
  // Lost and repeated messages: a sync two steps ahead (Recover, at most one per gap), a
  // SensorData again after its step (the replies again), a step near 2^63 (ignored), a slot
  // this worker does not hold (refused).
  add("lost_and_repeated", ScriptWriter(four)
                               .Message(Index(kNext))
                               .Message(Transfer(kNext, 1, {1, 2}))
                               .Message(Sensor(kNext))
                               .AllResults()
                               .Message(Sensor(kNext))
                               .Message(GoOn(kNext + 2))
                               .Message(GoOn(kNext + 2))
                               .Wait(60)
                               .Message(Sensor(std::uint64_t{1} << 63))
                               .Message(GoOn(kNext + 1))
                               .Message(Sensor(kNext + 1, {1, 3}))
                               .Message(Sensor(kNext + 1))
                               .AllResults());
  // Regression (see worker_session_test's ABufferedMessageRefusedWhenItsTurnComesDropsOnlyItself):
  // the next step's SensorData names a slot not held here, waits, and is refused in OnResult.
  add("regression-buffered-sensor-data-refused-in-on-result",
      ScriptWriter(four)
          .Message(Index(kNext))
          .Message(Transfer(kNext, 1, {1, 2}))
          .Message(Sensor(kNext))
          .Message(Sensor(kNext + 1, {1, 3}))
          .Message(GoOn(kNext + 1))
          .AllResults());
  // Eight particles, all this member's (owner 0 is member 0): results one by one, ticks between.
  const ScriptHeader eight{0, 1, 7, 0};
  wire::Envelope all;
  all.mutable_index_message()->set_next_step(0);
  for (int i = 0; i < 8; ++i) all.mutable_index_message()->add_owners(0);
  ScriptWriter one_by_one(eight);
  one_by_one.Message(Bytes(all))
      .Message(Transfer(0, 1, {0, 1, 2, 3, 4, 5, 6, 7}))
      .Message(Sensor(0, {7, 6, 5, 4, 3, 2, 1, 0}));
  for (int i = 0; i < 8; ++i) one_by_one.Results(1, (i & 1) != 0).Wait(30);
  add("eight_slots_one_by_one", one_by_one);
}

}  // namespace

std::vector<Seed> Seeds() {
  std::vector<Seed> seeds;
  BundleSeeds(seeds);
  SessionSeeds(seeds);
  return seeds;
}

}  // namespace dgmap::fuzz
