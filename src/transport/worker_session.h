#pragma once
// A worker's Stateful session (paper, Section III-B.2): the particles one main robot's run gave
// this worker, and the protocol it follows with them, as a state machine without sockets or
// clocks. The worker's loop feeds it that run's messages (broadcast and control alike), the
// results of its matching tasks and the time, and sends what it returns. docs/PROTOCOL.md has the
// table of states.
//
//   sync(s) → [ResampleMessage → Particles … → ParticlesAck] → SensorData(s) → WorkReplies
//   → sync(s + 1) …          (sync: GoOn, or IndexMessage after resampling or a new split)
//
// The broadcast and the control link are not ordered with each other, so a message for a later
// step may come first: it waits in a buffer that holds at most two kinds for kWindow + 1 steps.

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <unordered_map>
#include <vector>

#include "security/peer_quota.h"
#include "transport/patch_sync.h"
#include "transport/validate.h"

namespace dgmap::transport {

// Matching one slot of the step being processed.
struct SessionTask {
  std::uint64_t step = 0;
  std::uint32_t slot = 0;
  filter::ParticleWork work;
};

struct SessionOutput {
  std::vector<wire::Envelope> push;  // to the main robot
  std::vector<SessionTask> tasks;    // to run with Compute, results back through OnResult
};

class WorkerSession {
 public:
  static constexpr std::uint64_t kWindow = 2;  // steps ahead a message may wait for
  static constexpr std::size_t kBatch = 32;    // results per WorkReply while a step goes on
  static constexpr std::chrono::milliseconds kBatchAge{50};    // … or after this long
  static constexpr std::chrono::milliseconds kRecoverGap{50};  // between two Recover requests

  // load(busy): the process clocks for the last WorkReply of a step (the CPU load figures).
  WorkerSession(std::uint64_t run, const wire::StartPackage& start, PatchCache& cache,
                std::function<wire::WorkerLoad(double busy)> load, const DecodeLimits& limits = {});

  // Throws DecodeError for a message that does not fit (the loop's error boundary logs it).
  SessionOutput OnMessage(const wire::Envelope& envelope, Time now);
  SessionOutput OnResult(const SessionTask& task, const matching::MatchResult& result,
                         double busy_seconds, Time now);
  SessionOutput Tick(Time now);  // sends results that waited kBatchAge

  // Whether the process has room for `patches` more: a Particles message's contents (without
  // room it is refused with OverBudget before they are made), or 0 before a task writes a map
  // (without room the task throws OverBudget, which ends the session).
  void LimitPatches(std::function<bool(std::size_t patches)> room) { room_ = std::move(room); }

  // The work of one task; thread-safe for distinct slots of the step being processed.
  matching::MatchResult Compute(const SessionTask& task);

  bool processing() const { return phase_ == Phase::kProcessing; }
  std::uint64_t run() const { return run_; }
  std::uint32_t member() const { return member_; }
  std::uint32_t epoch() const { return epoch_; }
  std::uint64_t next_step() const { return step_; }
  std::size_t held() const { return maps_.size(); }
  // Of the maps held and being transferred; while processing(), the figure from before the step
  // (the compute threads grow the maps: the I/O thread must not read them then).
  std::size_t table_bytes() const;
  std::size_t waiting() const { return early_.size(); }

 private:
  enum class Phase { kAwaitSync, kAwaitParticles, kAwaitSensor, kProcessing };
  enum Kind { kSync = 0, kSensor = 1 };  // the order of one step's messages
  struct Early {
    std::uint64_t step;
    Kind kind;
    wire::Envelope envelope;
  };

  void Dispatch(const wire::Envelope& envelope, Time now, SessionOutput& out);
  void OnSync(const wire::Envelope& envelope, std::uint64_t next_step, Time now,
              SessionOutput& out);
  void OnSensor(const wire::Envelope& envelope, Time now, SessionOutput& out);
  void OnParticles(const wire::Particles& particles, Time now, SessionOutput& out);
  void Keep(const wire::Envelope& envelope, std::uint64_t step, Kind kind);
  void Advance(Time now, SessionOutput& out);
  void ApplyIndex(const wire::IndexMessage& index, SessionOutput& out);
  void StartStep(const wire::SensorData& sensor, Time now, SessionOutput& out);
  void RequestRecovery(Time now, SessionOutput& out);
  void Flush(bool last, SessionOutput& out);
  void FinishStep(Time now, SessionOutput& out);
  wire::Envelope Reply(const wire::WorkReply& results, std::uint64_t step, double busy,
                       bool last) const;
  wire::Envelope Ack() const;
  // The body of a message to the main robot, named by its sender (as SenderOf reads it).
  template <typename Body>
  Body& Signed(Body* body) const {
    body->set_member(member_);
    body->set_epoch(epoch_);
    return *body;
  }

  std::uint64_t run_;
  std::uint32_t member_, epoch_, particle_count_;
  matching::MatcherOptions matcher_;
  grid::GridOptions grid_;
  PatchCache* cache_;
  std::function<wire::WorkerLoad(double)> load_;
  std::function<bool(std::size_t)> room_;
  DecodeLimits limits_;
  Time last_recover_{};

  Phase phase_ = Phase::kAwaitSync;
  std::uint64_t step_;
  std::unordered_map<std::uint32_t, KeyedMap> maps_;  // the slots held
  // Maps of an unfinished transfer: they keep the patches found so far alive (and findable in
  // the cache) while the rest is asked for, however small the cache.
  std::unordered_map<std::uint32_t, KeyedMap> partial_;
  std::vector<std::uint32_t> awaiting_;  // slots the last IndexMessage left missing
  std::optional<wire::Envelope> last_resample_;
  std::optional<std::uint64_t> last_ack_;  // transfer
  std::vector<Early> early_;

  // The step being processed, and the finished one (for a resend).
  std::shared_ptr<const geometry::LaserScan> scan_;
  std::shared_ptr<const matching::PreparedScan> prepared_;
  bool match_ = true;
  std::size_t outstanding_ = 0;
  wire::WorkReply unsent_, finished_;
  double unsent_busy_ = 0.0;
  Time first_unsent_{};
  std::optional<std::uint64_t> finished_step_;
  mutable std::size_t table_bytes_ = 0;  // table_bytes() when last not processing
};

// The runs a worker keeps anything for (docs/SECURITY.md, "Liveness" and "Budgets"): which key
// started each (its first WorkPackage or StartPackage), and when its main robot was last heard.
// Every message of a run from that key is hearing from it, a Ping included: a main robot that is
// alive pings while it sends nothing else (a robot standing still), so a run silent for the idle
// limit has lost its main robot, whatever its session is doing.
class WorkerRuns {
 public:
  WorkerRuns(std::size_t per_peer, std::size_t total, std::chrono::milliseconds idle)
      : quota_(per_peer, total), idle_(idle) {}

  // A message of `run` from `key` (plaintext peers all have the key ""). Throws DecodeError when
  // another key started the run; false when it claims (`claims`: a WorkPackage or StartPackage)
  // a new run that the key's or the process's budget of runs has no room for. A message of a run
  // that is not here and does not claim it (a Ping) changes nothing.
  bool Admit(std::uint64_t run, const std::string& key, bool claims, std::string_view kind,
             Time now);
  void Heard(std::uint64_t run, Time now);  // on the run's broadcast (from its main robot)
  void Hold(std::uint64_t run);             // it keeps something here now
  void Refused(std::uint64_t run);          // its claim was refused: nobody's if it holds nothing
  void Forget(std::uint64_t run) { runs_.erase(run); }
  // The runs silent longer than the idle limit, forgotten.
  std::vector<std::uint64_t> Expire(Time now);
  bool contains(std::uint64_t run) const { return runs_.contains(run); }
  std::size_t size() const { return runs_.size(); }

 private:
  struct Run {
    std::string key;
    security::PeerQuota::Lease lease;  // of the runs budget
    Time last_heard;
    bool holds = false;
  };
  security::PeerQuota quota_;  // before runs_: it outlives their leases
  std::chrono::milliseconds idle_;
  std::map<std::uint64_t, Run> runs_;
};

}  // namespace dgmap::transport
