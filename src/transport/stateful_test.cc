// The Stateful coordinator driven directly, with two fake workers that answer (or not) what it
// sends: joins, the handshake, steps, silence, restarts, the split, the handshake livelock, late
// and foreign messages, and steps near 2^64.

#include "transport/stateful.h"

#include <gtest/gtest.h>

namespace dgmap::transport {
namespace {

using std::chrono::milliseconds;

Time At(int ms) { return Time{} + milliseconds(1000000 + ms); }

struct Store : ParticleStore {
  std::vector<std::uint32_t> accepted;
  int joined = 0;
  std::vector<Resend> bundles;
  void Accepted(int, std::uint64_t, std::uint32_t slot, const geometry::Pose2&) override {
    accepted.push_back(slot);
  }
  void Joined(int) override { ++joined; }
  void Resample(std::span<const int>, std::span<const int>, bool, std::uint64_t) override {}
  std::string Bundle(int, const std::vector<std::uint32_t>&, const Resend& resend,
                     std::size_t& contents) override {
    bundles.push_back(resend);
    contents = resend.again.size();
    return {};
  }
};

// What a fake worker does with what it is sent.
struct Worker {
  bool silent = false;          // answers nothing at all
  bool replies = true;          // answers SensorData
  bool always_missing = false;  // answers every Particles with MissingPatches
  std::uint64_t instance = 1;
  std::uint32_t epoch = 0;
};

template <typename Body>
wire::Envelope From(std::uint32_t member, std::uint32_t epoch, Body* (wire::Envelope::*body)(),
                    const std::function<void(Body&)>& fill = {}) {
  wire::Envelope envelope;
  Body& message = *(envelope.*body)();
  message.set_member(member);
  message.set_epoch(epoch);
  if (fill) fill(message);
  return envelope;
}

class Coordination : public ::testing::Test {
 protected:
  void Make(StatefulPolicy policy = {}, std::uint64_t first_step = 0) {
    wire::StartPackage start;
    start.set_broadcast_port(1);
    start.set_reply_port(2);
    coordinator_.emplace(2, policy, accounting_, store_, start);
    coordinator_->Start(6, first_step, now_);
  }

  // Lets the workers answer until nothing more is sent.
  void Deliver() {
    for (Coordinator::Output out = coordinator_->TakeOutput();
         !out.control.empty() || !out.broadcast.empty() || !out.local.empty();
         out = coordinator_->TakeOutput()) {
      local_.insert(local_.end(), out.local.begin(), out.local.end());
      for (auto& message : out.control) Handle(message.member, message.envelope);
      for (auto& broadcast : out.broadcast)
        for (int m : broadcast.charged) Handle(m, broadcast.envelope);
    }
  }

  void Handle(int m, const wire::Envelope& in) {
    Worker& worker = workers_[m];
    const auto member = static_cast<std::uint32_t>(m);
    if (worker.silent) return;
    if (in.has_ping() || in.has_start_package()) {
      if (in.has_start_package()) worker.epoch = in.start_package().epoch();
      wire::Pong pong;
      pong.set_instance(worker.instance);
      pong.set_in_session(in.has_start_package());
      pong.set_epoch(worker.epoch);
      coordinator_->OnPong(m, pong, now_);
    } else if (in.has_index_message()) {
      Push(From<wire::ResampleMessage>(
          member, worker.epoch, &wire::Envelope::mutable_resample_message, [&](auto& resample) {
            resample.set_next_step(in.index_message().next_step());
            for (int slot = 0; slot < in.index_message().owners_size(); ++slot)
              if (in.index_message().owners(slot) == m) resample.add_missing(slot);
          }));
    } else if (in.has_particles() && worker.always_missing) {
      Push(From<wire::MissingPatches>(member, worker.epoch,
                                      &wire::Envelope::mutable_missing_patches, [&](auto& missing) {
                                        missing.set_request(in.particles().transfer());
                                        *missing.mutable_patches() = ToProto({{1, 2, 3, 4}});
                                      }));
    } else if (in.has_particles()) {
      Push(From<wire::ParticlesAck>(
          member, worker.epoch, &wire::Envelope::mutable_particles_ack,
          [&](auto& ack) { ack.set_transfer(in.particles().transfer()); }));
    } else if (in.has_sensor_data() && worker.replies) {
      Push(Reply(member, worker.epoch, in.sensor_data().step(),
                 {in.sensor_data().slot().begin(), in.sensor_data().slot().end()}));
    }
  }

  wire::Envelope Reply(std::uint32_t member, std::uint32_t epoch, std::uint64_t step,
                       std::vector<std::uint32_t> slots) {
    return From<wire::WorkReply>(member, epoch, &wire::Envelope::mutable_work_reply,
                                 [&](auto& reply) {
                                   reply.set_step(step);
                                   for (std::uint32_t slot : slots)
                                     AddResult(reply, slot, {{slot + 0.5, 0, 0}, 1, -1, 1, 1});
                                 });
  }

  void Push(const wire::Envelope& envelope) { coordinator_->OnPushed(envelope, 10, now_); }

  void StartAndJoin() {
    Make();
    Deliver();
    ASSERT_TRUE(coordinator_->AllLive());
    Sync(true);
  }

  void Sync(bool force = false, std::vector<int> parents = {0, 1, 2, 3, 4, 5}) {
    coordinator_->BeginSync(std::move(parents), force, now_);
    Deliver();
  }

  // One step; the step's local slots are matched at once.
  std::vector<matching::MatchResult> Step(std::uint64_t step) {
    local_.clear();
    coordinator_->BeginStep(step, true, {}, std::vector<filter::ParticleWork>(6), now_);
    Deliver();
    MatchLocal();
    return coordinator_->StepDone() ? coordinator_->EndStep(now_)
                                    : std::vector<matching::MatchResult>{};
  }

  void MatchLocal() {
    for (std::uint32_t slot : local_) coordinator_->OnLocalResult(slot, {{-1, 0, 0}}, 0.001, now_);
    local_.clear();
  }

  void Advance(int ms) {
    now_ += milliseconds(ms);
    coordinator_->Tick(now_);
    Deliver();
  }

  double Count(Counter counter) const { return accounting_.Get(counter); }

  Accounting accounting_{"stateful", {"a", "b"}};
  Store store_;
  std::optional<Coordinator> coordinator_;
  Worker workers_[2];
  std::vector<std::uint32_t> local_;
  Time now_ = At(0);
};

TEST_F(Coordination, JoinsHandOutTheParticlesAndStepsCollectTheReplies) {
  StartAndJoin();
  EXPECT_TRUE(coordinator_->SyncDone());
  EXPECT_EQ(coordinator_->Split(), (std::vector<int>{3, 3, 0}));
  EXPECT_EQ(store_.joined, 2);
  EXPECT_EQ(Count(Counter::kParticlesTransferred), 6);
  const auto results = Step(0);
  ASSERT_EQ(results.size(), 6u);
  for (std::uint32_t slot = 0; slot < 6; ++slot) EXPECT_EQ(results[slot].pose.x, slot + 0.5);
  EXPECT_EQ(store_.accepted.size(), 6u);
  Sync();  // the identity with the same owners: a GoOn, no handshake
  EXPECT_TRUE(coordinator_->SyncDone());
  EXPECT_EQ(Count(Counter::kSplitHandshakes), 1);
}

TEST_F(Coordination, DuplicatedReorderedLateAndForeignRepliesAreTakenOnceOrNotAtAll) {
  StartAndJoin();
  workers_[0].replies = workers_[1].replies = false;
  Step(0);
  const std::uint32_t epoch = workers_[1].epoch;
  Push(Reply(1, epoch, 0, {5}));            // reordered: the last slot first
  Push(Reply(1, epoch, 0, {3, 4, 5}));      // and a duplicate of it
  Push(Reply(1, epoch, 1, {0, 1, 2}));      // a step that does not exist yet
  Push(Reply(1, epoch - 1, 0, {0, 1, 2}));  // an older session of member 1
  Push(Reply(1, epoch, 0, {0, 1, 2}));      // member 0's particles
  EXPECT_THROW(Push(Reply(7, 1, 0, {0})), DecodeError) << "no member 7";
  EXPECT_FALSE(coordinator_->StepDone());
  EXPECT_EQ(store_.accepted, (std::vector<std::uint32_t>{5, 3, 4}));
  EXPECT_EQ(Count(Counter::kStaleMessages), 1);
  Push(Reply(0, workers_[0].epoch, 0, {2, 1, 0}));
  EXPECT_TRUE(coordinator_->StepDone());
}

TEST_F(Coordination, AWorkerThatNeverAnswersIsDeadAfterTheTimeoutAndItsParticlesAreMatchedHere) {
  StartAndJoin();
  workers_[1].silent = true;
  Step(0);
  EXPECT_FALSE(coordinator_->StepDone());
  Advance(151);  // silent for resend_after: the step again over the control link
  EXPECT_EQ(Count(Counter::kSensorResends), 1);
  EXPECT_TRUE(local_.empty());
  Advance(1849);  // 2000 ms: not yet
  EXPECT_TRUE(coordinator_->live(1));
  Advance(1);
  EXPECT_FALSE(coordinator_->live(1));
  EXPECT_EQ(local_, (std::vector<std::uint32_t>{3, 4, 5}));
  MatchLocal();
  ASSERT_TRUE(coordinator_->StepDone());
  EXPECT_EQ(coordinator_->EndStep(now_)[4].pose.x, -1);
  EXPECT_EQ(Count(Counter::kRescuedParticles), 3);
  Sync();  // the auto split gives them to the member that is left
  EXPECT_EQ(coordinator_->Split(), (std::vector<int>{6, 0, 0}));
}

TEST_F(Coordination, ABusyWorkerIsDeadAtOnceAndItsParticlesAreMatchedHere) {
  StartAndJoin();
  workers_[1].replies = false;
  Step(0);
  coordinator_->OnBusy(1);  // its budgets are used up (a Busy on the control link)
  Advance(0);
  EXPECT_FALSE(coordinator_->live(1));
  EXPECT_EQ(local_, (std::vector<std::uint32_t>{3, 4, 5}));
  MatchLocal();
  EXPECT_TRUE(coordinator_->StepDone());
  EXPECT_EQ(Count(Counter::kWorkerBusy), 1);
  EXPECT_EQ(Count(Counter::kWorkerDeaths), 1);
}

TEST_F(Coordination, AHelperAnsweringJustUnderTheTimeoutStaysLive) {
  StartAndJoin();
  workers_[1].replies = false;
  Step(0);
  Advance(1999);
  EXPECT_TRUE(coordinator_->live(1));
  Push(Reply(1, workers_[1].epoch, 0, {3, 4, 5}));
  EXPECT_TRUE(coordinator_->StepDone());
  EXPECT_EQ(Count(Counter::kWorkerDeaths), 0);
}

// The livelock of the ACES N = 120 run: a worker that misses patches after every transfer. The
// named patches go twice, then everything, then the worker is dead and the handshake ends.
TEST_F(Coordination, TheHandshakeEndsWhenAWorkerKeepsMissingPatches) {
  Make();
  workers_[1].always_missing = true;
  Deliver();
  Sync(true);
  EXPECT_TRUE(coordinator_->SyncDone());
  EXPECT_FALSE(coordinator_->live(1));
  std::vector<bool> everything;
  for (const Resend& resend : store_.bundles) everything.push_back(resend.everything);
  EXPECT_EQ(everything, (std::vector<bool>{false, false, false, false, true}))
      << "member 0 once; member 1 once, twice again, then everything";
  EXPECT_EQ(Count(Counter::kMissingPatchRounds), 4);
  EXPECT_EQ(Count(Counter::kFullParticleTransfers), 1);
}

TEST_F(Coordination, ARestartedWorkerIsDeadUntilItRejoinsAtTheNextSync) {
  StartAndJoin();
  Step(0);
  workers_[1].instance = 2;  // a new process behind the same endpoint answers a (late) ping
  wire::Pong pong;
  pong.set_instance(2);
  coordinator_->OnPong(1, pong, now_);
  EXPECT_FALSE(coordinator_->live(1));
  Sync();  // answering: a StartPackage, a new epoch, its particles again
  EXPECT_TRUE(coordinator_->live(1));
  EXPECT_EQ(workers_[1].epoch, 3u);
  EXPECT_EQ(coordinator_->Split(), (std::vector<int>{3, 3, 0}));
  EXPECT_EQ(Count(Counter::kWorkerJoins), 3);
}

TEST_F(Coordination, AutoSplitMovesParticlesToTheFasterWorker) {
  StatefulPolicy policy;
  policy.rebalance_interval = 2;
  Make(policy);
  Deliver();
  Sync(true);
  workers_[0].replies = workers_[1].replies = false;
  auto slots_of = [this](int m) {
    std::vector<std::uint32_t> slots;
    for (std::uint32_t slot = 0; slot < 6; ++slot)
      if (coordinator_->owner(slot) == m) slots.push_back(slot);
    return slots;
  };
  for (std::uint64_t step = 0; step < 3; ++step) {
    Step(step);
    now_ += milliseconds(10);  // member 0 is three times as fast
    Push(Reply(0, workers_[0].epoch, step, slots_of(0)));
    now_ += milliseconds(20);
    Push(Reply(1, workers_[1].epoch, step, slots_of(1)));
    ASSERT_TRUE(coordinator_->StepDone());
    coordinator_->EndStep(now_);
    Sync();
  }
  const std::vector<int> split = coordinator_->Split();
  EXPECT_GT(split[0], split[1]) << split[0] << " / " << split[1];
  EXPECT_EQ(split[0] + split[1], 6);
  EXPECT_GE(Count(Counter::kRebalances), 1);
}

TEST_F(Coordination, AFixedSplitIsKeptAndTheRestIsLocal) {
  StatefulPolicy policy;
  policy.split = {1, 4};
  Make(policy);
  Deliver();
  Sync(true);
  EXPECT_EQ(coordinator_->Split(), (std::vector<int>{1, 4, 1}));
  Sync(false, {0, 0, 0, 0, 0, 0});  // resampling: everybody is particle 0's child
  EXPECT_EQ(coordinator_->Split(), (std::vector<int>{1, 4, 1}));
}

TEST_F(Coordination, StepsNearTwoToTheSixtyFourWrapAround) {
  const std::uint64_t last = ~std::uint64_t{0};
  Make({}, last - 1);
  Deliver();
  Sync(true);
  for (std::uint64_t step : {last - 1, last, std::uint64_t{0}}) {
    EXPECT_EQ(Step(step).size(), 6u) << step;
    Sync();
  }
  EXPECT_EQ(store_.accepted.size(), 18u);
}

TEST_F(Coordination, BetweenStepsEachLiveWorkerIsPingedOncePerHeartbeatInterval) {
  StartAndJoin();
  Step(0);
  Sync();
  int pings[2] = {0, 0};
  // As the idle thread does while no scans come: the heartbeat every 100 ms, for 10 s.
  for (int ms = 100; ms <= 10000; ms += 100) {
    now_ += milliseconds(100);
    coordinator_->Heartbeat(now_);
    for (const auto& message : coordinator_->TakeOutput().control) {
      EXPECT_TRUE(message.envelope.has_ping());
      ++pings[message.member];
    }
  }
  // The handshake's control messages went just before: the first ping at 1.1 s, then each second.
  EXPECT_EQ(pings[0], 9);
  EXPECT_EQ(pings[1], 9);
  workers_[1].silent = true;
  Step(1);
  Advance(2100);  // dead: no WorkReply
  ASSERT_FALSE(coordinator_->live(1));
  for (int ms = 0; ms < 3000; ms += 100) {
    now_ += milliseconds(100);
    coordinator_->Heartbeat(now_);
    for (const auto& message : coordinator_->TakeOutput().control) EXPECT_EQ(message.member, 0);
  }
}

}  // namespace
}  // namespace dgmap::transport
