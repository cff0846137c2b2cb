// The wire form of the domain data, the one validator per message kind, and the link's checks of
// what it receives.

#include "transport/codec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <thread>

#include "testing/synthetic_room.h"
#include "transport/link.h"
#include "transport/validate.h"

namespace dgmap::transport {
namespace {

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

// A WorkPackage that passes validation, for two particles.
wire::Envelope SamplePackage() {
  wire::Envelope envelope;
  envelope.set_protocol_version(kProtocolVersion);
  wire::WorkPackage& package = *envelope.mutable_work_package();
  package.set_step(17);
  package.add_slot(4);
  package.add_slot(9);
  SetOptions(package, {}, {});
  *package.mutable_scan() =
      ToProto(dgmap::testing::SimulateScan(dgmap::testing::Room(), {0.1, 0.2, 0.3}, 181, 12.5));
  std::vector<filter::ParticleWork> work(2);
  work[1].predicted = {1.0 / 3.0, -2.0 / 7.0, 0.1};
  AddWork(work, package.mutable_predicted(), package.mutable_noise());
  package.set_patches(CompressBundle(SampleBundle()));
  return envelope;
}

bool Valid(const wire::Envelope& envelope) {
  try {
    Validate(envelope, {});
    return true;
  } catch (const DecodeError&) {
    return false;
  }
}

TEST(Codec, DomainDataRoundTripsBitForBit) {
  matching::MatcherOptions matcher;
  matcher.improved_proposal = true;
  matcher.sigma = 0.0123456789;
  wire::StartPackage start;
  SetOptions(start, matcher, {});
  EXPECT_EQ(FromProto(start.matcher()), matcher);
  geometry::LaserScan scan =
      dgmap::testing::SimulateScan(dgmap::testing::Room(), {0.1, 0.2, 0.3}, 181, 12.5);
  scan.ranges[3] = std::numeric_limits<float>::quiet_NaN();
  scan.ranges[4] = std::numeric_limits<float>::infinity();
  scan.mount = {0.1, -0.05, 3.14159};
  const geometry::LaserScan decoded = FromProto(ToProto(scan));
  EXPECT_EQ(decoded.mount, scan.mount);
  ASSERT_EQ(decoded.ranges.size(), scan.ranges.size());
  for (std::size_t i = 0; i < scan.ranges.size(); ++i)
    EXPECT_TRUE(SameFloat(decoded.ranges[i], scan.ranges[i])) << i;
  std::vector<filter::ParticleWork> work(2);
  work[1].predicted = {1.0 / 3.0, -2.0 / 7.0, 0.1};
  work[1].noise = {0.5, -1.25, 1e-300};
  wire::WorkPackage package;
  AddWork(work, package.mutable_predicted(), package.mutable_noise());
  const auto back = WorkOf(package.predicted(), package.noise());
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[1].predicted, work[1].predicted);
  EXPECT_EQ(back[1].noise, work[1].noise);
  EXPECT_EQ(back[0].noise, work[0].noise);
  ExpectSameBundle(SampleBundle(), DecompressBundle(CompressBundle(SampleBundle()), {}));
  const MapBounds bounds{-4, 2, 10, 12};
  EXPECT_EQ(FromProto(ToProto(bounds)), bounds);
}

TEST(Codec, PosesTravelAsStepsOfTheirBitsExactly) {
  wire::WorkReply steps, poses;
  const geometry::Pose2 predicted{1.0, -2.0, 0.5};
  const matching::MatchResult result{{1.0 + 1e-3, -2.0 - 1e-9, -0.5}, 12.75, -34.125, 100, 42};
  AddResult(steps, 7, result, &predicted);
  AddResult(poses, 7, result);
  EXPECT_EQ(ResultAt(steps, 0, predicted), result);
  EXPECT_EQ(ResultAt(poses, 0), result);
  EXPECT_EQ(steps.pose_size(), 0);
  EXPECT_LT(steps.ByteSizeLong(), poses.ByteSizeLong());
}

TEST(Codec, ScanRangesLoggedInCentimetresTravelAsIntegersExactly) {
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

TEST(Validate, EveryKindHasItsNameFromTheDescriptorAndEmptyControlMessagesPass) {
  const auto* body = wire::Envelope::descriptor()->FindOneofByName("body");
  ASSERT_NE(body, nullptr);
  for (int i = 0; i < body->field_count(); ++i) {
    wire::Envelope envelope;
    envelope.set_protocol_version(kProtocolVersion);
    envelope.GetReflection()->MutableMessage(&envelope, body->field(i));
    EXPECT_EQ(KindName(envelope), body->field(i)->message_type()->name());
  }
  for (auto set :
       {+[](wire::Envelope& e) { e.mutable_go_on(); }, +[](wire::Envelope& e) { e.mutable_ping(); },
        +[](wire::Envelope& e) { e.mutable_recover()->set_step(~0ull); },
        +[](wire::Envelope& e) { e.mutable_end_session(); }}) {
    wire::Envelope envelope;
    envelope.set_protocol_version(kProtocolVersion);
    set(envelope);
    EXPECT_TRUE(Valid(envelope)) << envelope.ShortDebugString();
  }
  EXPECT_TRUE(Valid(SamplePackage()));
}

TEST(Validate, RejectsOtherVersionsAndEnvelopesWithoutABody) {
  wire::Envelope envelope = SamplePackage();
  envelope.set_protocol_version(kProtocolVersion + 1);
  EXPECT_FALSE(Valid(envelope));
  wire::Envelope no_body;
  no_body.set_protocol_version(kProtocolVersion);
  EXPECT_FALSE(Valid(no_body));
}

TEST(Validate, RejectsInconsistentFields) {
  const std::vector<std::pair<const char*, void (*)(wire::Envelope&)>> broken = {
      {"delta 0 would divide by zero",
       [](wire::Envelope& e) { e.mutable_work_package()->mutable_grid()->set_delta(0.0); }},
      {"a matcher that never stops",
       [](wire::Envelope& e) {
         e.mutable_work_package()->mutable_matcher()->set_iterations(1 << 30);
       }},
      {"NaN pose",
       [](wire::Envelope& e) {
         e.mutable_work_package()->set_predicted(0, std::numeric_limits<double>::quiet_NaN());
       }},
      {"the same particle twice",
       [](wire::Envelope& e) { e.mutable_work_package()->set_slot(1, 4); }},
      {"one base for two particles",
       [](wire::Envelope& e) { e.mutable_work_package()->add_base(1); }},
      {"a base map from a later step",
       [](wire::Envelope& e) {
         e.mutable_work_package()->add_base(18);
         e.mutable_work_package()->add_base(0);
       }},
      {"columns of different lengths",
       [](wire::Envelope& e) { e.mutable_work_reply()->add_slot(1); }},
      {"parent 7 of two slots",
       [](wire::Envelope& e) {
         wire::IndexMessage& index = *e.mutable_index_message();
         index.add_owners(0), index.add_owners(0), index.add_parents(0), index.add_parents(7);
       }},
      {"duplicate slots in one SensorData",
       [](wire::Envelope& e) {
         wire::SensorData& sensor = *e.mutable_sensor_data();
         sensor.add_slot(3), sensor.add_slot(3);
         for (int i = 0; i < 6; ++i) sensor.add_pose(0.0);
       }},
      {"a huge patch table",
       [](wire::Envelope& e) {
         wire::PatchTable& table = *e.mutable_missing_patches()->mutable_patches();
         for (int p : {-(1 << 20), 1 << 20})
           table.add_px(p), table.add_py(p), table.add_sequence(1), table.add_slot(1);
       }},
  };
  for (const auto& [what, apply] : broken) {
    wire::Envelope envelope = SamplePackage();
    apply(envelope);
    EXPECT_FALSE(Valid(envelope)) << what;
  }
}

// The bounds of wire.proto's field options, checked in nested messages too: 1e999 stands for
// infinity (a scan's range_max may be +inf, never NaN), a range with one side is finite.
TEST(Validate, FieldOptionsBoundNestedFieldsAndAllowInfinityOnlyWhereTheySaySo) {
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  auto with = [](void (*apply)(wire::Envelope&, double), double value) {
    wire::Envelope envelope = SamplePackage();
    apply(envelope, value);
    return Valid(envelope);
  };
  auto range_max = +[](wire::Envelope& e, double v) {
    e.mutable_work_package()->mutable_scan()->set_range_max(v);
  };
  auto mount_x = +[](wire::Envelope& e, double v) {
    e.mutable_work_package()->mutable_scan()->mutable_mount()->set_x(v);
  };
  auto divisor = +[](wire::Envelope& e, double v) {
    e.mutable_work_package()->mutable_scan()->set_range_divisor(static_cast<std::uint32_t>(v));
  };
  EXPECT_TRUE(with(range_max, inf));
  EXPECT_FALSE(with(range_max, nan));
  EXPECT_TRUE(with(mount_x, -1e7));
  EXPECT_FALSE(with(mount_x, -1e7 - 1));
  EXPECT_FALSE(with(mount_x, inf));
  EXPECT_FALSE(with(divisor, 2e6));  // (and its codes no longer fit: refused either way)
  wire::Envelope reply;
  reply.set_protocol_version(kProtocolVersion);
  for (std::uint32_t slot : {2u, 2u})
    AddResult(*reply.mutable_work_reply(), slot, {{0.0, 0.0, 0.0}, 0.0, -inf, 1, 1});
  EXPECT_FALSE(Valid(reply)) << "a slot twice";
  reply.mutable_work_reply()->set_slot(1, 3);
  EXPECT_TRUE(Valid(reply)) << "a log-likelihood of -inf";
  reply.mutable_work_reply()->set_score(0, nan);
  EXPECT_FALSE(Valid(reply)) << "a NaN score";
  wire::Envelope missing;
  missing.set_protocol_version(kProtocolVersion);
  *missing.mutable_missing_patches()->mutable_patches() = ToProto({{4, 1, 0, 0}, {4, 1, 1, 0}});
  EXPECT_TRUE(Valid(missing)) << "two patches written by the same slot";
}

TEST(Codec, BadBundlesAreRefusedBeforeTheyInflate) {
  PatchBundle bundle;
  PatchContent content;
  for (int i = 0; i < 1024; ++i) content.cells.push_back({static_cast<std::uint16_t>(i), {}});
  for (int i = 0; i < 200; ++i) bundle.contents.push_back(content);  // ~1 MB raw, tiny compressed
  const std::string compressed = CompressBundle(bundle);
  DecodeLimits limits;
  limits.max_inflated_bytes = 64 * 1024;
  EXPECT_THROW(DecompressBundle(compressed, limits), DecodeError);
  EXPECT_EQ(DecompressBundle(compressed, {}).contents.size(), 200u);
  EXPECT_THROW(DecompressBundle("not zstd at all", {}), DecodeError);
  PatchBundle twice;
  twice.contents.push_back({{}, false, {{3, {}}, {3, {}}}});  // the same cell twice
  EXPECT_THROW(DecompressBundle(CompressBundle(twice), {}), DecodeError);
}

TEST(Codec, ABundleOfTooManyPatchContentsOrTooLargeTablesIsRefused) {
  PatchBundle bundle;
  for (int i = 0; i < 5; ++i) bundle.contents.push_back({{1, 0, i, 0}, false, {{3, {}}}});
  DecodeLimits limits;
  limits.max_bundle_contents = 4;
  EXPECT_THROW(DecompressBundle(CompressBundle(bundle), limits), DecodeError);
  limits.max_bundle_contents = 5;
  EXPECT_EQ(DecompressBundle(CompressBundle(bundle), limits).contents.size(), 5u);
  // Two tables whose corners span 10 x 10 patches each: 200 patches of tables in all.
  PatchBundle tables;
  tables.maps.assign(2, {{1, 0, 0, 0}, {1, 0, 9, 9}});
  limits.max_bundle_patches = 199;
  EXPECT_THROW(DecompressBundle(CompressBundle(tables), limits), DecodeError);
  limits.max_bundle_patches = 200;
  EXPECT_EQ(DecompressBundle(CompressBundle(tables), limits).maps.size(), 2u);
  limits.max_map_patches = 99;  // one table's box
  EXPECT_THROW(DecompressBundle(CompressBundle(tables), limits), DecodeError);
}

// What a link does with a frame, short of the socket: parse, validate, inflate the patches.
bool Survives(const std::string& bytes) {
  wire::Envelope envelope;
  if (!envelope.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) return false;
  return Guarded("mutation test", [&] {
    Validate(envelope, {});
    DecompressBundle(envelope.work_package().patches(), {});
  });
}

TEST(Codec, TruncatedAndMutatedFramesNeverCrash) {
  const std::string valid = SamplePackage().SerializeAsString();
  int rejected = 0;
  for (std::size_t length = 0; length < valid.size(); ++length)
    rejected += !Survives(valid.substr(0, length));
  EXPECT_GE(rejected, static_cast<int>(valid.size()) - 3);  // a cut at a field boundary may parse
  std::mt19937 random(11);
  for (int trial = 0; trial < 3000; ++trial) {
    std::string mutated = valid;
    for (int flips = 1 + static_cast<int>(random() % 4); flips > 0; --flips)
      mutated[random() % mutated.size()] = static_cast<char>(random());
    Survives(mutated);  // must not crash
  }
}

TEST(Link, StampsWhatItSendsAndRejectsOtherRunsWithALogLine) {
  zmq::context_t context;
  Link receiver(context, zmq::socket_type::pull, "test", {}, 5);
  receiver.Bind("inproc://link-test");
  Link stranger(context, zmq::socket_type::push, "test stranger", {}, 6);
  Link sender(context, zmq::socket_type::push, "test sender", {}, 5);
  stranger.Connect("inproc://link-test");
  sender.Connect("inproc://link-test");
  wire::Envelope ping;
  ping.mutable_ping()->set_nonce(3);
  ASSERT_TRUE(stranger.Send(ping));
  ASSERT_TRUE(sender.Send(ping));
  const std::uint64_t before = RejectedFrames();
  int rejected = 0;
  std::vector<wire::Envelope> received;
  for (int i = 0; i < 1000 && received.size() + rejected < 2; ++i) {
    receiver.Drain([&](const Frame& frame) { received.push_back(frame.envelope); },
                   [&] { ++rejected; });
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ASSERT_EQ(received.size(), 1u);
  EXPECT_EQ(received[0].ping().nonce(), 3u);
  EXPECT_EQ(received[0].protocol_version(), kProtocolVersion);
  EXPECT_EQ(received[0].run_id(), 5u);
  EXPECT_EQ(received[0].sequence(), 1u);
  EXPECT_EQ(rejected, 1);
  EXPECT_EQ(RejectedFrames(), before + 1);
}

}  // namespace
}  // namespace dgmap::transport
