// The worker's Stateful session driven directly: messages and time in, messages and tasks out.
// Lost, duplicated, reordered and late messages, steps that do not exist and steps near 2^64.

#include "transport/worker_session.h"

#include <gtest/gtest.h>

#include "testing/synthetic_room.h"

namespace dgmap::transport {
namespace {

using std::chrono::milliseconds;

constexpr std::uint32_t kMember = 1;
constexpr int kParticles = 4;

Time At(int ms) { return Time{} + milliseconds(ms); }

wire::Envelope GoOn(std::uint64_t next_step) {
  wire::Envelope envelope;
  envelope.mutable_go_on()->set_next_step(next_step);
  return envelope;
}

// Slots 1 and 2 are this member's; parents as given (identity when empty).
wire::Envelope Index(std::uint64_t next_step, std::vector<std::uint32_t> parents = {}) {
  wire::Envelope envelope;
  wire::IndexMessage& index = *envelope.mutable_index_message();
  index.set_next_step(next_step);
  for (int owner : {0, 1, 1, -1}) index.add_owners(owner);
  index.mutable_parents()->Add(parents.begin(), parents.end());
  return envelope;
}

wire::Envelope Sensor(std::uint64_t step, std::vector<std::uint32_t> slots = {1, 2}) {
  wire::Envelope envelope;
  wire::SensorData& sensor = *envelope.mutable_sensor_data();
  sensor.set_step(step);
  sensor.set_match(true);
  *sensor.mutable_scan() =
      ToProto(dgmap::testing::SimulateScan(dgmap::testing::Room(), {0, 0, 0}, 91));
  std::vector<filter::ParticleWork> work(slots.size());
  AddWork(work, sensor.mutable_pose(), sensor.mutable_noise());
  sensor.mutable_slot()->Add(slots.begin(), slots.end());
  return envelope;
}

// Empty maps for `slots`, with the contents of `contents`' patches.
wire::Envelope Transfer(std::uint64_t next_step, std::uint64_t transfer,
                        std::vector<std::uint32_t> slots, PatchBundle bundle = {}) {
  wire::Envelope envelope;
  wire::Particles& particles = *envelope.mutable_particles();
  particles.set_next_step(next_step);
  particles.set_transfer(transfer);
  particles.mutable_slot()->Add(slots.begin(), slots.end());
  bundle.maps.resize(slots.size());
  particles.set_patches(CompressBundle(bundle));
  return envelope;
}

class Session : public ::testing::Test {
 protected:
  Session() : cache_(std::size_t{8} << 20), session_(Make(7)) {}

  WorkerSession Make(std::uint64_t next_step) { return Make(next_step, cache_); }
  static WorkerSession Make(std::uint64_t next_step, PatchCache& cache,
                            const DecodeLimits& limits = {}) {
    wire::StartPackage start;
    start.set_member(kMember);
    start.set_epoch(3);
    start.set_particle_count(kParticles);
    SetOptions(start, {}, {});
    start.set_next_step(next_step);
    return WorkerSession(
        99, start, cache,
        [](double busy) {
          wire::WorkerLoad load;
          load.set_busy_seconds(busy);
          return load;
        },
        limits);
  }

  // Index → ResampleMessage → Particles → ParticlesAck: the session holds slots 1 and 2.
  void Join(std::uint64_t step) {
    SessionOutput out = session_.OnMessage(Index(step), At(1));
    ASSERT_EQ(out.push.size(), 1u);
    ASSERT_TRUE(out.push[0].has_resample_message());
    EXPECT_EQ(out.push[0].resample_message().missing_size(), 2);
    out = session_.OnMessage(Transfer(step, 5, {1, 2}), At(2));
    ASSERT_EQ(out.push.size(), 1u);
    ASSERT_TRUE(out.push[0].has_particles_ack());
    EXPECT_EQ(session_.held(), 2u);
  }

  // Runs the tasks, returns everything pushed.
  std::vector<wire::Envelope> Process(SessionOutput out, int ms = 10) {
    std::vector<wire::Envelope> pushed = std::move(out.push);
    for (const SessionTask& task : out.tasks) {
      const matching::MatchResult result = session_.Compute(task);
      SessionOutput more = session_.OnResult(task, result, 0.001, At(ms));
      for (auto& envelope : more.push) pushed.push_back(std::move(envelope));
    }
    return pushed;
  }

  static int Replies(const std::vector<wire::Envelope>& pushed, std::uint64_t step) {
    int results = 0;
    for (const wire::Envelope& envelope : pushed)
      if (envelope.has_work_reply() && envelope.work_reply().step() == step)
        results += envelope.work_reply().slot_size();
    return results;
  }

  PatchCache cache_;
  WorkerSession session_;
};

TEST_F(Session, FollowsSyncParticlesSensorAndReplies) {
  Join(7);
  SessionOutput out = session_.OnMessage(Sensor(7), At(3));
  ASSERT_EQ(out.tasks.size(), 2u);
  EXPECT_TRUE(session_.processing());
  const std::vector<wire::Envelope> pushed = Process(std::move(out));
  EXPECT_EQ(Replies(pushed, 7), 2);
  EXPECT_EQ(session_.next_step(), 8u);
  EXPECT_GT(pushed.back().work_reply().pose_step_size(), 0) << "poses travel as steps";
  // GoOn then the next step.
  EXPECT_TRUE(session_.OnMessage(GoOn(8), At(20)).push.empty());
  EXPECT_EQ(Replies(Process(session_.OnMessage(Sensor(8), At(21))), 8), 2);
}

TEST_F(Session, SensorDataBeforeItsSyncWaitsAndAsksForRecovery) {
  Join(7);
  Process(session_.OnMessage(Sensor(7), At(3)));
  // The broadcast of GoOn(8) is lost, SensorData(8) arrives: it waits and we ask once.
  SessionOutput out = session_.OnMessage(Sensor(8), At(100));
  ASSERT_EQ(out.push.size(), 1u);
  ASSERT_TRUE(out.push[0].has_recover());
  EXPECT_EQ(out.push[0].recover().step(), 8u);
  EXPECT_TRUE(out.tasks.empty());
  EXPECT_TRUE(session_.OnMessage(Sensor(8), At(120)).push.empty()) << "asked 20 ms ago";
  // The resend of the sync (over the control link) releases the waiting SensorData.
  out = session_.OnMessage(GoOn(8), At(130));
  EXPECT_EQ(out.tasks.size(), 2u);
  EXPECT_EQ(session_.waiting(), 0u);
}

TEST_F(Session, DuplicatesAreIgnoredOrAnsweredWithWhatWasLost) {
  SessionOutput first = session_.OnMessage(Index(7), At(1));
  // Our ResampleMessage was lost: the main robot resends the IndexMessage.
  SessionOutput again = session_.OnMessage(Index(7), At(2));
  ASSERT_EQ(again.push.size(), 1u);
  EXPECT_EQ(again.push[0].SerializeAsString(), first.push[0].SerializeAsString());
  // Our ParticlesAck was lost: the same transfer again is acknowledged again, nothing rebuilt.
  ASSERT_EQ(session_.OnMessage(Transfer(7, 5, {1, 2}), At(3)).push.size(), 1u);
  SessionOutput ack = session_.OnMessage(Transfer(7, 5, {1, 2}), At(4));
  ASSERT_EQ(ack.push.size(), 1u);
  EXPECT_TRUE(ack.push[0].has_particles_ack());
  // A SensorData twice while processing: one set of tasks; after the step, the results again.
  SessionOutput out = session_.OnMessage(Sensor(7), At(5));
  EXPECT_TRUE(session_.OnMessage(Sensor(7), At(6)).tasks.empty());
  Process(std::move(out));
  SessionOutput resend = session_.OnMessage(Sensor(7), At(30));
  EXPECT_TRUE(resend.tasks.empty());
  EXPECT_EQ(Replies(resend.push, 7), 2) << "the main robot missed our replies";
}

TEST_F(Session, LateAndForeignMessagesChangeNothing) {
  Join(7);
  Process(session_.OnMessage(Sensor(7), At(3)));
  ASSERT_TRUE(session_.OnMessage(GoOn(8), At(4)).push.empty());
  // Late: a sync and a transfer of step 7, a SensorData of step 6.
  EXPECT_TRUE(session_.OnMessage(GoOn(7), At(5)).push.empty());
  EXPECT_TRUE(session_.OnMessage(Transfer(7, 9, {1}), At(6)).push.empty());
  EXPECT_TRUE(session_.OnMessage(Sensor(6), At(7)).push.empty());
  EXPECT_EQ(session_.waiting(), 0u);
  // A SensorData for a slot we do not hold, a Ping, an IndexMessage of the wrong size: refused.
  EXPECT_THROW(session_.OnMessage(Sensor(8, {0, 1}), At(8)), DecodeError);
  wire::Envelope ping;
  ping.mutable_ping();
  EXPECT_THROW(session_.OnMessage(ping, At(9)), DecodeError);
  EXPECT_FALSE(session_.processing());
  EXPECT_EQ(session_.OnMessage(Sensor(8), At(10)).tasks.size(), 2u) << "still in step";
}

// Found by fuzz/worker_session_fuzz.cc (corpus file regression-buffered-sensor-data-refused-in-
// on-result): a SensorData of the next step naming a slot this worker does not hold waits while
// this step is processed; when the last result comes, the buffered message is taken and refused.
// The refusal escaped OnResult, which the worker calls outside any error boundary (the worker
// process ended), and took the step's last WorkReply with it. Now the buffered message alone is
// dropped.
TEST_F(Session, ABufferedMessageRefusedWhenItsTurnComesDropsOnlyItself) {
  Join(7);
  SessionOutput out = session_.OnMessage(Sensor(7), At(3));
  ASSERT_EQ(out.tasks.size(), 2u);
  session_.OnMessage(Sensor(8, {1, 3}), At(4));
  session_.OnMessage(GoOn(8), At(5));
  EXPECT_EQ(session_.waiting(), 2u);
  std::vector<wire::Envelope> pushed;
  ASSERT_NO_THROW(pushed = Process(std::move(out)));
  EXPECT_EQ(Replies(pushed, 7), 2) << "the step's replies went out";
  EXPECT_FALSE(session_.processing());
  EXPECT_EQ(session_.next_step(), 8u);
  EXPECT_EQ(session_.waiting(), 0u);
  EXPECT_EQ(Replies(Process(session_.OnMessage(Sensor(8), At(20))), 8), 2) << "still in step";
}

TEST_F(Session, MessagesFarAheadAreNotKeptAndTheBufferIsBounded) {
  Join(7);
  for (std::uint64_t step : {7 + WorkerSession::kWindow + 1, std::uint64_t{1} << 63,
                             ~std::uint64_t{0}, std::uint64_t{3}}) {
    session_.OnMessage(Sensor(step), At(10));
    session_.OnMessage(GoOn(step), At(11));
  }
  EXPECT_EQ(session_.waiting(), 0u);
  for (std::uint64_t step = 7; step < 40; ++step) {
    session_.OnMessage(Sensor(step + 1), At(12));
    session_.OnMessage(GoOn(step + 1), At(13));
  }
  EXPECT_LE(session_.waiting(), 2 * WorkerSession::kWindow);
  EXPECT_EQ(session_.next_step(), 7u);
}

TEST_F(Session, StepsNearTwoToTheSixtyFourWrapAround) {
  const std::uint64_t last = ~std::uint64_t{0};
  session_ = Make(last - 1);
  Join(last - 1);
  for (std::uint64_t step : {last - 1, last, std::uint64_t{0}}) {
    if (step != last - 1) {
      ASSERT_TRUE(session_.OnMessage(GoOn(step), At(5)).push.empty());
    }
    EXPECT_EQ(Replies(Process(session_.OnMessage(Sensor(step), At(6))), step), 2) << step;
  }
  EXPECT_EQ(session_.next_step(), 1u);
}

TEST_F(Session, ResultsGoInBatchesAndAfterAWhile) {
  Join(7);
  SessionOutput out = session_.OnMessage(Sensor(7), At(3));
  ASSERT_EQ(out.tasks.size(), 2u);
  const SessionTask first = out.tasks[0];
  EXPECT_TRUE(session_.OnResult(first, session_.Compute(first), 0.001, At(4)).push.empty());
  EXPECT_TRUE(session_.Tick(At(40)).push.empty());
  const SessionOutput aged = session_.Tick(At(60));
  EXPECT_EQ(Replies(aged.push, 7), 1) << "a result that waited 50 ms goes alone";
  const SessionOutput last =
      session_.OnResult(out.tasks[1], session_.Compute(out.tasks[1]), 0.001, At(61));
  EXPECT_EQ(Replies(last.push, 7), 1);
}

// A transfer larger than the worker's cache (here: none at all). The first Particles carries the
// contents of half the patches and only names the rest, which the main robot believes held; the
// worker asks for those, and the second carries only them. It completes because the maps built
// from the first stay while the worker waits (the cache alone would have dropped those patches
// and the worker would ask for them again, for ever).
TEST_F(Session, ATransferLargerThanTheCacheCompletes) {
  PatchCache none(0);
  WorkerSession session = Make(7, none);
  ASSERT_EQ(session.OnMessage(Index(7), At(1)).push.size(), 1u);
  std::vector<PatchKey> table;
  PatchBundle first, second;
  for (int i = 0; i < 20; ++i) {
    table.push_back({6, 1, i, 0});
    PatchBundle& carrier = i % 2 == 0 ? first : second;
    carrier.contents.push_back({table.back(), false, {{3, grid::Cell{1, 1, 1, 1}}}});
  }
  first.maps = second.maps = {table, table};
  SessionOutput out = session.OnMessage(Transfer(7, 5, {1, 2}, first), At(2));
  ASSERT_EQ(out.push.size(), 1u);
  ASSERT_TRUE(out.push[0].has_missing_patches());
  for (std::int32_t px : out.push[0].missing_patches().patches().px()) EXPECT_EQ(px % 2, 1);
  out = session.OnMessage(Transfer(7, 6, {1, 2}, second), At(3));
  ASSERT_EQ(out.push.size(), 1u);
  EXPECT_TRUE(out.push[0].has_particles_ack());
  EXPECT_EQ(session.held(), 2u);
}

// An IndexMessage makes a copy of a parent's map for every slot it gives us: the copies share the
// patches but not the tables, so their tables in all are bounded like a bundle's.
TEST_F(Session, AnIndexMessageWhoseCopiesPassTheTableLimitIsRefusedAndChangesNothing) {
  DecodeLimits limits;
  limits.max_bundle_patches = 128;  // two copies of a one-patch map (an 8 x 8 table), not three
  WorkerSession session = Make(7, cache_, limits);
  ASSERT_EQ(session.OnMessage(Index(7), At(1)).push.size(), 1u);
  PatchBundle bundle;
  bundle.contents.push_back({{6, 1, 0, 0}, false, {{3, grid::Cell{1, 1, 1, 1}}}});
  bundle.maps = {{bundle.contents[0].key}, {bundle.contents[0].key}};
  ASSERT_TRUE(session.OnMessage(Transfer(7, 5, {1, 2}, bundle), At(2)).push[0].has_particles_ack());
  ASSERT_EQ(session.OnMessage(Sensor(7, {}), At(3)).push.size(), 0u);  // nothing to match
  ASSERT_EQ(session.next_step(), 8u);
  wire::Envelope three = Index(8, {1, 1, 2, 3});
  three.mutable_index_message()->set_owners(0, static_cast<std::int32_t>(kMember));
  EXPECT_THROW(session.OnMessage(three, At(4)), DecodeError);
  EXPECT_EQ(session.held(), 2u);
  const SessionOutput out = session.OnMessage(Index(8), At(5));  // two copies fit
  ASSERT_EQ(out.push.size(), 1u);
  EXPECT_EQ(out.push[0].resample_message().missing_size(), 0);
  EXPECT_EQ(session.held(), 2u);
}

// The application heartbeat, the worker's side (docs/SECURITY.md, "Liveness and timeouts").
TEST(WorkerRuns, AMainRobotThatPingsKeepsItsRunsAndOneThatStopsLosesThemAtTheIdleLimit) {
  WorkerRuns runs(4, 16, milliseconds(10000));
  ASSERT_TRUE(runs.Admit(1, "k", true, "StartPackage", At(0)));
  ASSERT_TRUE(runs.Admit(2, "k", true, "WorkPackage", At(0)));
  runs.Hold(1);
  runs.Hold(2);
  // Run 1's main robot processes no scans but pings every second; run 2's has died.
  for (int s = 1; s <= 60; ++s) {
    EXPECT_TRUE(runs.Admit(1, "k", false, "Ping", At(1000 * s)));
    const std::vector<std::uint64_t> expired = runs.Expire(At(1000 * s));
    EXPECT_EQ(expired, s == 11 ? std::vector<std::uint64_t>{2} : std::vector<std::uint64_t>{})
        << "at " << s << " s";
  }
  EXPECT_TRUE(runs.contains(1));
  EXPECT_TRUE(runs.Expire(At(70000)).empty()) << "silent for the idle limit, not longer";
  EXPECT_EQ(runs.Expire(At(70001)), std::vector<std::uint64_t>{1});
  EXPECT_EQ(runs.size(), 0u);
}

TEST(WorkerRuns, APingOfARunThatIsNotHereOrFromAnotherKeyChangesNothing) {
  WorkerRuns runs(4, 16, milliseconds(10000));
  ASSERT_TRUE(runs.Admit(1, "k", true, "StartPackage", At(0)));
  runs.Hold(1);
  EXPECT_TRUE(runs.Admit(2, "k", false, "Ping", At(5000))) << "answered, nothing kept";
  EXPECT_FALSE(runs.contains(2));
  EXPECT_THROW(runs.Admit(1, "other", false, "Ping", At(9000)), DecodeError);
  runs.Heard(3, At(9000));  // a broadcast of a run that is not here
  EXPECT_EQ(runs.size(), 1u);
  EXPECT_TRUE(runs.Expire(At(10000)).empty());
  EXPECT_EQ(runs.Expire(At(10001)), std::vector<std::uint64_t>{1}) << "the foreign Ping kept it";
}

TEST(WorkerRuns, ANewRunPastItsBudgetIsRefusedAndARefusedClaimThatHoldsNothingIsNobodys) {
  WorkerRuns runs(1, 16, milliseconds(10000));
  ASSERT_TRUE(runs.Admit(1, "k", true, "WorkPackage", At(0)));
  EXPECT_FALSE(runs.Admit(2, "k", true, "WorkPackage", At(0))) << "one run per peer";
  EXPECT_TRUE(runs.Admit(1, "k", true, "WorkPackage", At(1))) << "its own run again";
  runs.Refused(1);  // e.g. Busy for the queue: it holds nothing yet
  EXPECT_FALSE(runs.contains(1));
  ASSERT_TRUE(runs.Admit(2, "k", true, "StartPackage", At(2))) << "the lease was given back";
  runs.Hold(2);
  runs.Refused(2);
  EXPECT_TRUE(runs.contains(2));
}

}  // namespace
}  // namespace dgmap::transport
