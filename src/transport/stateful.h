#pragma once
// The Stateful architecture's main-robot side (paper, Section III-B.2) as a state machine without
// sockets or clocks: the members (workers) and their sessions, the split of the particles, each
// step's SensorData and replies, and the resampling handshake. StatefulBackend is the loop that
// drives it and keeps the Particle Container; docs/PROTOCOL.md has the tables.

#include <chrono>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "transport/accounting.h"
#include "transport/distributed_backend.h"
#include "transport/patch_sync.h"
#include "transport/validate.h"

namespace dgmap::transport {

// The (member, epoch) a message of the Stateful protocol says it comes from, if its kind has them.
std::optional<std::pair<std::uint32_t, std::uint32_t>> SenderOf(const wire::Envelope& envelope);

// What the coordinator needs of the Particle Container (the back end's, or a test's).
class ParticleStore {
 public:
  virtual ~ParticleStore() = default;
  // A member's reply for `slot` at `step` was taken (the container registers it lazily).
  virtual void Accepted(int member, std::uint64_t step, std::uint32_t slot,
                        const geometry::Pose2& pose) = 0;
  virtual void Joined(int member) = 0;  // a new peer: it holds nothing
  // Slot i takes slot parents[i]'s particle; the `moving` particles go to another member, so
  // they are brought up to date first. `indexed`: an IndexMessage follows step `step` - 1.
  virtual void Resample(std::span<const int> parents, std::span<const int> moving, bool indexed,
                        std::uint64_t step) = 0;
  // The compressed bundle of the maps of `slots` for `member`, and how many contents it carries.
  virtual std::string Bundle(int member, const std::vector<std::uint32_t>& slots,
                             const Resend& resend, std::size_t& contents) = 0;
};

class Coordinator {
 public:
  static constexpr int kLocal = -1;  // the main robot, as an owner
  static constexpr int kAll = -1;    // a broadcast's topic: every member's

  struct Output {
    struct Message {
      int member;  // control: the recipient; broadcast: the topic (a member's, or kAll)
      wire::Envelope envelope;
      std::vector<int> charged = {};  // broadcast: the members that get a copy
    };
    std::vector<Message> control, broadcast;
    std::vector<std::uint32_t> local;  // slots of this step to match here
    std::vector<int> reopen;           // members whose control link to renew
  };

  // start: the StartPackage's options, ports and host; the rest is filled in per member.
  Coordinator(int members, StatefulPolicy policy, Accounting& accounting, ParticleStore& store,
              wire::StartPackage start);

  void Start(int particle_count, std::uint64_t first_step, Time now);
  bool AllLive() const;
  void BeginStep(std::uint64_t step, bool match, const wire::LaserScan& scan,
                 std::span<const filter::ParticleWork> work, Time now);
  bool StepDone() const { return phase_ == Phase::kStep && outstanding_ == 0; }
  std::vector<matching::MatchResult> EndStep(Time now);
  // After each step (parents: the identity when the filter did not resample); the first one
  // (force_index) hands out the particles.
  void BeginSync(std::vector<int> parents, bool force_index, Time now);
  bool SyncDone() const { return phase_ == Phase::kIdle; }

  // From the PULL link (the body names its member), and a member's control link.
  void OnPushed(const wire::Envelope& envelope, std::size_t bytes, Time now);
  void OnPong(int member, const wire::Pong& pong, Time now);
  void OnSendFailed(int member);  // a control message could not go (no connection)
  void OnBusy(int member);        // the worker has no room for our session (its budgets)
  void OnLocalResult(std::uint32_t slot, const matching::MatchResult& result, double busy,
                     Time now);
  void Tick(Time now);
  // Pings the live members sent nothing since an interval; also between the back end's calls.
  void Heartbeat(Time now);
  Time NextTimer(Time now) const;
  Output TakeOutput() { return std::exchange(out_, {}); }

  std::vector<int> Split() const;  // particles per member, then the main robot's
  int owner(std::uint32_t slot) const { return owners_[slot]; }
  bool live(int member) const { return members_[Index(member)].state == State::kLive; }

 private:
  enum class Phase { kIdle, kStep, kJoining, kHandshake };
  enum class State { kAbsent, kJoining, kLive, kDead };
  enum class Stage { kAwaitResample, kAwaitAck, kDone };
  struct Member {
    State state = State::kAbsent;
    std::uint32_t epoch = 0;
    std::uint64_t instance = 0;
    bool answering = false;
    Time last_heard{}, last_ping{}, opened{}, join_deadline{}, published{}, completed{};
    bool sent = false;  // on the control link since the last heartbeat (at last_ping)
    double rate = 0.0;  // particles per second, 0: not measured yet
    std::vector<std::uint32_t> slots;  // of the step
    std::size_t received = 0;
    double busy = 0.0;
    bool resent = false;
    wire::Envelope sensor;
    Stage stage = Stage::kDone;  // of the handshake
    std::vector<std::uint32_t> transfer_slots;
    std::uint64_t transfer = 0;
    wire::Envelope particles;
    int missing_rounds = 0;
  };
  static std::size_t Index(int member) { return static_cast<std::size_t>(member); }

  void Send(int m, wire::Envelope envelope) {
    members_[Index(m)].sent = true;
    out_.control.push_back({m, std::move(envelope)});
  }
  void PingAbsent(Time now);
  void Join(int m, Time now);
  void DeclareDead(int m, const char* why);
  void OnReply(int m, const wire::WorkReply& reply, Time now);
  void OnHandshake(int m, const wire::Envelope& envelope, Time now);
  void Transfer(int m, const Resend& resend, Time now);
  bool Waiting(const Member& member) const;
  void SendAgain(int m);
  void Watch(Time now);
  void MaybeSynchronize(Time now);
  void Synchronize(Time now);
  void MeasureRates();
  std::vector<int> Quotas() const;
  std::vector<int> Assign(const std::vector<int>& quota) const;
  bool BetterSplit(const std::vector<int>& proposed) const;
  std::size_t Column(int owner) const { return owner == kLocal ? members_.size() : Index(owner); }

  std::vector<Member> members_;
  StatefulPolicy policy_;
  Accounting* accounting_;
  ParticleStore* store_;
  wire::StartPackage start_;
  Output out_;

  Phase phase_ = Phase::kIdle;
  int particle_count_ = 0;
  std::vector<int> owners_;      // member per slot, kLocal for the main robot
  std::vector<int> announced_;   // owners as the members last heard them
  std::uint64_t next_step_ = 0;  // the step the next SensorData is for
  bool membership_changed_ = true;
  int syncs_since_rebalance_ = 0;
  double local_rate_ = 0.0;
  std::uint64_t transfers_ = 0;
  std::vector<int> joined_now_;
  std::vector<int> parents_;  // of the sync
  bool force_index_ = false;
  wire::Envelope sync_;  // the sync message of the current step, for resends
  std::uint64_t step_ = 0;
  Time step_start_{}, local_completed_{};
  std::vector<filter::ParticleWork> work_;
  std::vector<int> step_owners_;
  std::vector<char> received_;
  std::vector<matching::MatchResult> results_;
  std::size_t outstanding_ = 0, local_count_ = 0, local_done_ = 0;
};

}  // namespace dgmap::transport
