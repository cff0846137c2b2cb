#include "transport/wire_codec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>

#include "testing/synthetic_room.h"

namespace dgmap::transport {
namespace {

template <typename T>
T RoundTrip(const T& body, std::uint64_t run = 5) {
  const std::string bytes = Encode({kProtocolVersion, run, 9, body});
  const Envelope envelope = DecodeOrThrow(bytes.data(), bytes.size(), {});
  EXPECT_EQ(envelope.run_id, run);
  EXPECT_EQ(envelope.sequence, 9u);
  return std::get<T>(envelope.body);
}

bool SameFloat(float a, float b) { return std::memcmp(&a, &b, sizeof a) == 0; }

PatchBundle SampleBundle() {
  PatchBundle bundle;
  bundle.maps.push_back({{3, 1, -4, 7}, {3, 2, -3, 7}});
  bundle.maps.push_back({});
  PatchContent content;
  content.key = {3, 1, -4, 7};
  content.relative = true;
  content.cells = {{0, {1, 2, 3, 4}}, {5, {65535, 0, 1, 1}}, {1023, {7, 8, 9, 10}}};
  bundle.contents.push_back(content);
  return bundle;
}

void ExpectSameBundle(const PatchBundle& a, const PatchBundle& b) {
  ASSERT_EQ(a.maps, b.maps);
  ASSERT_EQ(a.contents.size(), b.contents.size());
  for (std::size_t i = 0; i < a.contents.size(); ++i) {
    EXPECT_EQ(a.contents[i].key, b.contents[i].key);
    EXPECT_EQ(a.contents[i].relative, b.contents[i].relative);
    ASSERT_EQ(a.contents[i].cells.size(), b.contents[i].cells.size());
    for (std::size_t c = 0; c < a.contents[i].cells.size(); ++c) {
      EXPECT_EQ(a.contents[i].cells[c].index, b.contents[i].cells[c].index);
      EXPECT_EQ(std::memcmp(&a.contents[i].cells[c].cell, &b.contents[i].cells[c].cell,
                            sizeof(grid::Cell)),
                0);
    }
  }
}

TEST(WireCodec, WorkPackageRoundTripsBitForBit) {
  WorkPackage package;
  package.step = 17;
  package.slots = {4, 9};
  package.match = true;
  package.matcher.improved_proposal = true;
  package.matcher.sigma = 0.0123456789;
  package.grid.delta = 0.025;
  package.scan = dgmap::testing::SimulateScan(dgmap::testing::Room(), {0.1, 0.2, 0.3}, 181, 12.5);
  package.scan.ranges[3] = std::numeric_limits<float>::quiet_NaN();
  package.scan.ranges[4] = std::numeric_limits<float>::infinity();
  package.scan.mount = {0.1, -0.05, 3.14159};
  package.work.resize(2);
  package.work[1].predicted = {1.0 / 3.0, -2.0 / 7.0, 0.1};
  package.work[1].noise = {0.5, -1.25, 1e-300};
  package.patches = SampleBundle();  // two maps, one per particle
  const WorkPackage decoded = RoundTrip(package);
  EXPECT_EQ(decoded.step, 17u);
  EXPECT_EQ(decoded.slots, package.slots);
  EXPECT_EQ(decoded.matcher, package.matcher);
  EXPECT_EQ(decoded.grid.delta, 0.025);
  ASSERT_EQ(decoded.work.size(), 2u);
  EXPECT_EQ(decoded.work[1].predicted, package.work[1].predicted);
  EXPECT_EQ(decoded.work[1].noise, package.work[1].noise);
  EXPECT_EQ(decoded.work[0].noise, package.work[0].noise);
  EXPECT_EQ(decoded.scan.mount, package.scan.mount);
  ASSERT_EQ(decoded.scan.ranges.size(), package.scan.ranges.size());
  for (std::size_t i = 0; i < package.scan.ranges.size(); ++i)
    EXPECT_TRUE(SameFloat(decoded.scan.ranges[i], package.scan.ranges[i])) << i;
  ExpectSameBundle(package.patches, decoded.patches);
}

TEST(WireCodec, ScanRangesLoggedInCentimetresTravelAsIntegersExactly) {
  geometry::LaserScan scan;
  std::mt19937 random(3);
  for (int i = 0; i < 360; ++i)
    scan.ranges.push_back(static_cast<float>((random() % 8000) / 100.0));
  scan.ranges[7] = 1.2345678f;  // not in centimetres: sent as a float
  scan.ranges[8] = -0.0f;
  const wire::LaserScan proto = ToProto(scan);
  EXPECT_EQ(proto.range_divisor(), 100u);
  EXPECT_EQ(proto.ranges_size(), 2);
  const geometry::LaserScan decoded = FromProto(proto);
  for (std::size_t i = 0; i < scan.ranges.size(); ++i)
    EXPECT_TRUE(SameFloat(decoded.ranges[i], scan.ranges[i])) << i;
  EXPECT_LT(proto.ByteSizeLong(), 4 * scan.ranges.size() * 6 / 10);
}

TEST(WireCodec, EveryMessageRoundTrips) {
  WorkReply reply;
  reply.step = 3;
  reply.request = 99;
  reply.member = 2;
  reply.epoch = 5;
  reply.results.push_back({7, {{1.5, -2.5, 0.25}, 12.75, -34.125, 100, 42}});
  reply.changed = SampleBundle().contents;
  reply.bounds = MapBounds{-4, 2, 10, 12};
  reply.load = {0.5, 10.25, 20.5};
  const WorkReply r = RoundTrip(reply);
  EXPECT_EQ(r.results.front().result, reply.results.front().result);
  EXPECT_EQ(r.results.front().slot, 7u);
  EXPECT_EQ(r.bounds, reply.bounds);
  EXPECT_EQ(r.load.cpu_seconds, 10.25);

  StartPackage start;
  start.member = 1;
  start.epoch = 2;
  start.particle_count = 90;
  start.broadcast_port = 4000;
  start.reply_port = 4001;
  start.main_host = "169.254.1.1";
  start.next_step = 12;
  const StartPackage s = RoundTrip(start);
  EXPECT_EQ(s.main_host, "169.254.1.1");
  EXPECT_EQ(s.particle_count, 90u);
  EXPECT_EQ(s.next_step, 12u);

  SensorData sensor;
  sensor.step = 4;
  sensor.scan = dgmap::testing::SimulateScan(dgmap::testing::Room(), {0, 0, 0}, 91);
  sensor.slots = {0, 5, 9};
  sensor.work.resize(3);
  sensor.work[1].predicted = {0.1, 0.2, 0.3};
  const SensorData d = RoundTrip(sensor);
  EXPECT_EQ(d.slots, sensor.slots);
  EXPECT_EQ(d.work[1].predicted, sensor.work[1].predicted);

  const IndexMessage index = RoundTrip(IndexMessage{8, {0, 0, 2}, {-1, 1, 0}});
  EXPECT_EQ(index.parents, (std::vector<std::uint32_t>{0, 0, 2}));
  EXPECT_EQ(index.owners, (std::vector<std::int32_t>{-1, 1, 0}));
  EXPECT_EQ(RoundTrip(ResampleMessage{8, 1, 2, {4, 5}}).missing,
            (std::vector<std::uint32_t>{4, 5}));
  Particles particles;
  particles.next_step = 8;
  particles.transfer = 3;
  particles.slots = {4, 5};
  particles.patches = SampleBundle();
  ExpectSameBundle(RoundTrip(particles).patches, particles.patches);
  EXPECT_EQ(RoundTrip(GoOn{11}).next_step, 11u);
  EXPECT_EQ(RoundTrip(ParticlesAck{3, 1, 2}).transfer, 3u);
  EXPECT_EQ(RoundTrip(MissingPatches{3, 1, 2, {{1, 2, 3, 4}}, {}}).patches,
            (std::vector<PatchKey>{{1, 2, 3, 4}}));
  EXPECT_EQ(RoundTrip(Ping{5}).nonce, 5u);
  Pong pong;
  pong.instance = 0xfeedULL;
  pong.in_session = true;
  EXPECT_EQ(RoundTrip(pong).instance, 0xfeedULL);
  EXPECT_EQ(RoundTrip(Recover{1, 2, 3}).step, 3u);
  RoundTrip(EndSession{});
}

TEST(WireCodec, RejectsAnotherRunWithALogLine) {
  const std::string bytes = Encode({kProtocolVersion, 5, 1, Ping{}});
  const std::uint64_t before = RejectedFrames();
  EXPECT_FALSE(Decode(bytes.data(), bytes.size(), {}, 6, "test"));
  EXPECT_TRUE(Decode(bytes.data(), bytes.size(), {}, 5, "test"));
  EXPECT_EQ(RejectedFrames(), before + 1);
}

TEST(WireCodec, RejectsOtherVersionsOversizedAndEmptyFrames) {
  const std::string other_version = Encode({kProtocolVersion + 1, 5, 1, Ping{}});
  EXPECT_THROW(DecodeOrThrow(other_version.data(), other_version.size(), {}), DecodeError);
  EXPECT_THROW(DecodeOrThrow("", 0, {}), DecodeError);
  const std::string valid = Encode({kProtocolVersion, 5, 1, Ping{}});
  DecodeLimits tiny;
  tiny.max_message_bytes = valid.size() - 1;
  EXPECT_THROW(DecodeOrThrow(valid.data(), valid.size(), tiny), DecodeError);
  wire::Envelope no_body;
  no_body.set_protocol_version(kProtocolVersion);
  const std::string empty_body = no_body.SerializeAsString();
  EXPECT_THROW(DecodeOrThrow(empty_body.data(), empty_body.size(), {}), DecodeError);
}

TEST(WireCodec, RejectsInconsistentFields) {
  auto expect_rejected = [](const wire::Envelope& proto, const char* what) {
    const std::string bytes = proto.SerializeAsString();
    EXPECT_THROW(DecodeOrThrow(bytes.data(), bytes.size(), {}), DecodeError) << what;
  };
  wire::Envelope base = ToProto(Envelope{kProtocolVersion, 5, 1, WorkReply{}});
  {
    wire::Envelope e = base;
    e.mutable_work_reply()->add_slot(1);  // a slot without a pose
    expect_rejected(e, "columns of different lengths");
  }
  {
    WorkPackage package;
    package.slots = {0};
    package.work.resize(1);
    package.patches.maps.push_back({});
    wire::Envelope e = ToProto(Envelope{kProtocolVersion, 5, 1, package});
    e.mutable_work_package()->mutable_grid()->set_delta(0.0);
    expect_rejected(e, "delta 0 would divide by zero");
    e = ToProto(Envelope{kProtocolVersion, 5, 1, package});
    e.mutable_work_package()->mutable_matcher()->set_iterations(1 << 30);
    expect_rejected(e, "a matcher that never stops");
    e = ToProto(Envelope{kProtocolVersion, 5, 1, package});
    e.mutable_work_package()->set_predicted(0, std::numeric_limits<double>::quiet_NaN());
    expect_rejected(e, "NaN pose");
    e = ToProto(Envelope{kProtocolVersion, 5, 1, package});
    e.mutable_work_package()->set_patches("not zstd at all");
    expect_rejected(e, "patches that are not zstd");
    e = ToProto(Envelope{kProtocolVersion, 5, 1, package});
    e.mutable_work_package()->add_slot(0);
    e.mutable_work_package()->add_predicted(0);
    e.mutable_work_package()->add_predicted(0);
    e.mutable_work_package()->add_predicted(0);
    expect_rejected(e, "the same particle twice");
    e = ToProto(Envelope{kProtocolVersion, 5, 1, package});
    e.mutable_work_package()->add_base(1);
    e.mutable_work_package()->add_base(1);
    expect_rejected(e, "two bases for one particle");
    e = ToProto(Envelope{kProtocolVersion, 5, 1, package});
    e.mutable_work_package()->set_step(3);
    e.mutable_work_package()->add_base(5);
    expect_rejected(e, "a base map from a later step");
  }
  {
    // A base map and a table for the same particle.
    WorkPackage package;
    package.step = 3;
    package.slots = {0};
    package.work.resize(1);
    package.patches.maps.push_back({{2, 0, 0, 0}});
    package.bases = {3};
    const std::string bytes = Encode(Envelope{kProtocolVersion, 5, 1, package});
    EXPECT_THROW(DecodeOrThrow(bytes.data(), bytes.size(), {}), DecodeError);
    // Without the table it is a base map from step 2.
    package.patches.maps = {{}};
    const std::string good = Encode(Envelope{kProtocolVersion, 5, 1, package});
    const WorkPackage decoded =
        std::get<WorkPackage>(DecodeOrThrow(good.data(), good.size(), {}).body);
    EXPECT_EQ(decoded.bases, std::vector<std::uint64_t>{3});
  }
  {
    PatchBundle bundle;
    bundle.maps.push_back(
        {{1, 1, -(1 << 20), 0}, {1, 1, 1 << 20, 1 << 20}});  // a huge bounding box
    WorkPackage package;
    package.slots = {0};
    package.work.resize(1);
    package.patches = bundle;
    const std::string bytes = Encode({kProtocolVersion, 5, 1, package});
    EXPECT_THROW(DecodeOrThrow(bytes.data(), bytes.size(), {}), DecodeError);
  }
  {
    PatchContent content;
    content.cells = {{3, {}}, {3, {}}};  // the same cell twice
    WorkReply reply;
    reply.changed.push_back(content);
    const std::string bytes = Encode({kProtocolVersion, 5, 1, reply});
    EXPECT_THROW(DecodeOrThrow(bytes.data(), bytes.size(), {}), DecodeError);
  }
  {
    IndexMessage index{1, {0, 7}, {0, 0}};  // parent 7 of two slots
    const std::string bytes = Encode({kProtocolVersion, 5, 1, index});
    EXPECT_THROW(DecodeOrThrow(bytes.data(), bytes.size(), {}), DecodeError);
  }
}

TEST(WireCodec, ZstdBombIsRefusedBeforeInflating) {
  PatchBundle bundle;
  PatchContent content;
  for (int i = 0; i < 1024; ++i) content.cells.push_back({static_cast<std::uint16_t>(i), {}});
  for (int i = 0; i < 200; ++i) bundle.contents.push_back(content);  // ~1 MB raw, tiny compressed
  const std::string compressed = CompressBundle(bundle);
  DecodeLimits limits;
  limits.max_inflated_bytes = 64 * 1024;
  EXPECT_THROW(DecompressBundle(compressed, limits), DecodeError);
  EXPECT_EQ(DecompressBundle(compressed, {}).contents.size(), 200u);
}

TEST(WireCodec, TruncatedAndMutatedFramesNeverCrash) {
  WorkPackage package;
  package.scan = dgmap::testing::SimulateScan(dgmap::testing::Room(), {0, 0, 0}, 181);
  package.slots = {3, 4};
  package.work.resize(2);
  package.patches = SampleBundle();
  const std::string valid = Encode({kProtocolVersion, 5, 1, package});
  int rejected = 0;
  for (std::size_t length = 0; length < valid.size(); ++length)
    rejected += !Decode(valid.data(), length, {}, std::nullopt, "truncation test");
  EXPECT_GE(rejected,
            static_cast<int>(valid.size()) - 3);  // a cut at a field boundary may still parse
  std::mt19937 random(11);
  for (int trial = 0; trial < 3000; ++trial) {
    std::string mutated = valid;
    for (int flips = 1 + static_cast<int>(random() % 4); flips > 0; --flips)
      mutated[random() % mutated.size()] = static_cast<char>(random());
    Decode(mutated.data(), mutated.size(), {}, std::nullopt, "mutation test");  // must not crash
  }
}

}  // namespace
}  // namespace dgmap::transport
