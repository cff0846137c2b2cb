#pragma once
// The Stateful architecture's main-robot side (paper, Section III-B.2) as a state machine without
// sockets or clocks: the members (workers) and their sessions, the split of the particles, each
// step's SensorData and replies, and the resampling handshake. StatefulBackend is the thin loop
// that drives it and keeps the Particle Container; docs/PROTOCOL.md has the tables.
//
//   member:    absent ─Pong→ joining ─Pong(in session)→ live ─silent/restarted→ dead ─Pong→ …
//   each step: SensorData(s) to each live member → WorkReplies (a silent member's particles are
//              matched here) → sync: GoOn, or IndexMessage → ResampleMessage → Particles ↔
//              MissingPatches … → ParticlesAck with every live member.

#include <chrono>
#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "transport/accounting.h"
#include "transport/patch_sync.h"
#include "transport/validate.h"

namespace dgmap::transport {

struct StatefulPolicy {
  std::chrono::milliseconds resend_after{150};   // silent this long: resend over the control link
  std::chrono::milliseconds timeout{2000};       // silent this long: the member is dead
  std::chrono::milliseconds ping_interval{250};  // absent and dead members are pinged this often
  int rebalance_interval = 8;                    // syncs between "auto" split decisions
  std::vector<int> split;                        // particles per member; empty: "auto"
  int local_threads = 0;                         // the main robot's own share (and who rescues)
};

// What the coordinator needs of the Particle Container (the back end's, or a test's).
class ParticleStore {
 public:
  virtual ~ParticleStore() = default;
  // A member's reply for `slot` at `step` was taken: the container registers it lazily.
  virtual void Accepted(int member, std::uint64_t step, std::uint32_t slot,
                        const geometry::Pose2& pose) = 0;
  // A member (re)joined: a new peer that holds nothing.
  virtual void Joined(int member) = 0;
  // Slot i takes slot parents[i]'s particle; the particles of `moving` go to another member, so
  // they are brought up to date first. `indexed`: an IndexMessage follows step `step`.
  virtual void Resample(std::span<const int> parents, std::span<const int> moving, bool indexed,
                        std::uint64_t step) = 0;
  // The compressed bundle of the maps of `slots` for `member`, and the patch contents it carries.
  virtual std::string Bundle(int member, const std::vector<std::uint32_t>& slots,
                             const Resend& resend, std::size_t& contents) = 0;
};

class Coordinator {
 public:
  static constexpr int kLocal = -1;  // the main robot, as an owner
  static constexpr int kAll = -1;    // a broadcast to every member

  struct Output {
    struct Control {
      int member;
      wire::Envelope envelope;
    };
    struct Broadcast {
      int member;  // the topic: this member's, or everybody's (kAll)
      wire::Envelope envelope;
      std::vector<int> charged;  // the members that get a copy
    };
    std::vector<Control> control;
    std::vector<Broadcast> broadcast;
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

  // From the PULL link (any member: the body names it), or a member's control link.
  void OnPushed(const wire::Envelope& envelope, std::size_t bytes, Time now);
  void OnPong(int member, const wire::Pong& pong, Time now);  // on its control link
  void OnSendFailed(int member);  // a control message could not go (no connection)
  void OnLocalResult(std::uint32_t slot, const matching::MatchResult& result, double busy,
                     Time now);
  void Tick(Time now);
  Time NextTimer(Time now) const;
  Output TakeOutput() { return std::exchange(out_, {}); }

  std::vector<int> Split() const;  // particles per member, then the main robot's
  int owner(std::uint32_t slot) const { return owners_[slot]; }
  bool live(int member) const { return members_[member].state == State::kLive; }

 private:
  enum class Phase { kIdle, kStep, kJoining, kHandshake };
  enum class State { kAbsent, kJoining, kLive, kDead };
  enum class Stage { kAwaitResample, kAwaitAck, kDone };
  struct Member {
    State state = State::kAbsent;
    std::uint32_t epoch = 0;
    std::uint64_t instance = 0;
    bool answering = false;
    Time last_heard{}, last_ping{}, opened{}, join_deadline{};
    double rate = 0.0;  // particles per second, 0: not measured yet
    // The step.
    std::vector<std::uint32_t> slots;
    std::size_t received = 0;
    double busy = 0.0;
    bool resent = false;
    Time published{}, completed{};
    wire::Envelope sensor;
    // The handshake.
    Stage stage = Stage::kDone;
    std::vector<std::uint32_t> transfer_slots;
    std::uint64_t transfer = 0;
    wire::Envelope particles;
    int missing_rounds = 0;
  };

  void Join(int member, Time now);
  void OnReply(int member, const wire::WorkReply& reply, Time now);
  void OnHandshake(int member, const wire::Envelope& envelope, Time now);
  void Transfer(int member, const Resend& resend, Time now);
  void DeclareDead(int member, const char* why);
  void MaybeSynchronize(Time now);
  void Synchronize(Time now);
  void WatchStep(Time now);
  void WatchHandshake(Time now);
  void PingAbsent(Time now);
  void ResendStep(int member);
  void MeasureRates();
  std::vector<int> Quotas() const;
  std::vector<int> Assign(const std::vector<int>& quota) const;
  bool BetterSplit(const std::vector<int>& proposed) const;
  std::size_t Column(int owner) const;
  void Send(int member, wire::Envelope envelope);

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
  // The sync.
  std::vector<int> parents_;
  bool force_index_ = false;
  wire::Envelope sync_;  // the sync message of the current step, for resends
  // The step.
  std::uint64_t step_ = 0;
  Time step_start_{}, local_completed_{};
  std::vector<filter::ParticleWork> work_;
  std::vector<int> step_owners_;
  std::vector<char> received_;
  std::vector<matching::MatchResult> results_;
  std::size_t outstanding_ = 0;
  std::size_t local_count_ = 0, local_done_ = 0;
};

}  // namespace dgmap::transport
