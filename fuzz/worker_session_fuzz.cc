// The worker's Stateful session logic (transport/worker_session.h) without sockets: a script
// (fuzz/session_script.h) of messages, waits and task results drives one WorkerSession as the
// worker's loop would. Each message goes through the link's checks first (parse, Validate; the
// protocol version is set so that mutations need not find it); a DecodeError from OnMessage is
// the loop's error boundary. Task results come back in any order, the matching itself runs
// (Compute). Checked after every step of the script:
// - OnMessage throws nothing but DecodeError; OnResult and Tick throw nothing (the worker calls
//   them outside any error boundary);
// - a task is for a slot the session holds, of the step it processes, each slot once per step,
//   and no message takes the session out of that step while its tasks are out (the compute
//   threads read the maps then);
// - everything it sends is a valid message (the main robot's Validate) of the session's member
//   and epoch, and answers something it was sent: a WorkReply only for tasks it was given, an Ack
//   or a MissingPatches only for a transfer it received, a ResampleMessage only for a sync step
//   it received, a Recover for no later step than its own, and Recovers at most one per
//   kRecoverGap;
// - bounded state: at most particle-count maps held, at most two kinds of early message for
//   kWindow + 1 steps, a bounded number of messages per input, the cache within its budget;
// - at the end, with every result returned, no step is left processing.

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <set>
#include <string>
#include <utility>

#include "fuzz/fuzz_target.h"
#include "fuzz/session_script.h"
#include "transport/patch_sync.h"
#include "transport/validate.h"
#include "transport/worker_session.h"

namespace {

namespace transport = dgmap::transport;
namespace wire = dgmap::wire;
using transport::SessionOutput;
using transport::SessionTask;
using transport::Time;
using transport::WorkerSession;

constexpr std::uint64_t kRun = 0x5e55;
constexpr std::size_t kCacheBytes = std::size_t{1} << 20;
// Messages one input may make the session send: enough for every buffered step to go through.
constexpr std::size_t kMaxPushPerCall = 4 * (WorkerSession::kWindow + 1) + 4;

// DGMAP_FUZZ_TRACE=1: each message in and out on standard error (to see what a seed does).
bool Tracing() {
  static const bool tracing = std::getenv("DGMAP_FUZZ_TRACE") != nullptr;
  return tracing;
}

class Driver {
 public:
  Driver(const dgmap::fuzz::ScriptHeader& header, Time start)
      : cache_(kCacheBytes),
        session_(
            kRun, StartPackage(header), cache_,
            [](double busy) {
              wire::WorkerLoad load;
              load.set_busy_seconds(busy);
              return load;
            },
            Limits()),
        now_(start),
        particles_(header.particles_minus_one % 8 + 1),
        first_step_(header.next_step) {}

  static transport::DecodeLimits Limits() {
    transport::DecodeLimits limits;
    limits.max_message_bytes = std::size_t{1} << 16;
    limits.max_inflated_bytes = std::size_t{4} << 20;
    limits.max_map_patches = std::size_t{1} << 16;
    return limits;
  }

  void Message(std::string_view bytes) {
    wire::Envelope envelope;
    if (!envelope.ParseFromArray(bytes.data(), static_cast<int>(bytes.size()))) return;
    envelope.set_protocol_version(transport::kProtocolVersion);
    envelope.set_run_id(kRun);
    try {
      transport::Validate(envelope, Limits());
    } catch (const transport::DecodeError&) {
      return;  // the link drops it
    }
    Received(envelope);
    if (Tracing())
      std::fprintf(stderr, "in  %s\n", std::string(transport::KindName(envelope)).c_str());
    try {
      Check(session_.OnMessage(envelope, now_));
    } catch (const transport::DecodeError& error) {
      // The loop's error boundary logs it; the session must be as good as before.
      if (Tracing()) std::fprintf(stderr, "    refused: %s\n", error.what());
    }
    CheckState();
  }

  void Wait(std::uint8_t milliseconds) {
    now_ += std::chrono::milliseconds(milliseconds);
    Check(session_.Tick(now_));
    CheckState();
  }

  // n tasks' results, the oldest or the newest first.
  void Results(std::size_t n, bool newest_first) {
    while (n-- > 0 && !tasks_.empty()) {
      SessionTask task = newest_first ? tasks_.back() : tasks_.front();
      newest_first ? tasks_.pop_back() : tasks_.pop_front();
      FUZZ_CHECK(session_.processing() && session_.next_step() == task.step);
      const dgmap::matching::MatchResult result = session_.Compute(task);
      now_ += std::chrono::microseconds(100);
      Check(session_.OnResult(task, result, 1e-4, now_));
      CheckState();
    }
  }

  void Finish() {
    // Buffered messages may start further steps as each finishes; each needs its own message.
    for (int round = 0;
         round <= 2 * static_cast<int>(WorkerSession::kWindow + 1) && !tasks_.empty(); ++round)
      Results(tasks_.size(), false);
    FUZZ_CHECK(tasks_.empty());
    FUZZ_CHECK(!session_.processing());
    Wait(255);
  }

 private:
  static wire::StartPackage StartPackage(const dgmap::fuzz::ScriptHeader& header) {
    wire::StartPackage start;
    start.set_member(header.member);
    start.set_epoch(header.epoch);
    start.set_particle_count(header.particles_minus_one % 8 + 1);
    transport::SetOptions(start, {}, {});
    start.set_next_step(header.next_step);
    return start;
  }

  // What the session was sent, which its answers must refer to.
  void Received(const wire::Envelope& envelope) {
    if (envelope.has_particles()) transfers_.insert(envelope.particles().transfer());
    if (envelope.has_index_message()) syncs_.insert(envelope.index_message().next_step());
  }

  void Check(SessionOutput output) {
    FUZZ_CHECK(output.push.size() <= kMaxPushPerCall);
    FUZZ_CHECK(output.tasks.size() <= particles_);
    std::set<std::uint32_t> slots;
    for (const SessionTask& task : output.tasks) {
      FUZZ_CHECK(session_.processing() && task.step == session_.next_step());
      FUZZ_CHECK(task.slot < particles_ && slots.insert(task.slot).second);
      FUZZ_CHECK(given_.insert({task.step, task.slot}).second);  // once per step
      tasks_.push_back(task);
      if (Tracing())
        std::fprintf(stderr, "    task step %llu slot %u\n",
                     static_cast<unsigned long long>(task.step), task.slot);
    }
    for (wire::Envelope& envelope : output.push) CheckSent(envelope);
  }

  void CheckSent(wire::Envelope& envelope) {
    if (Tracing())
      std::fprintf(stderr, "out %s (next step %llu)\n",
                   std::string(transport::KindName(envelope)).c_str(),
                   static_cast<unsigned long long>(session_.next_step()));
    envelope.set_protocol_version(transport::kProtocolVersion);
    envelope.set_run_id(kRun);
    transport::Validate(envelope, transport::DecodeLimits{});  // a DecodeError aborts: a bug
    std::uint32_t member = 0, epoch = 0;
    switch (envelope.body_case()) {
      case wire::Envelope::kWorkReply: {
        const wire::WorkReply& reply = envelope.work_reply();
        member = reply.member(), epoch = reply.epoch();
        for (std::uint32_t slot : reply.slot()) FUZZ_CHECK(given_.contains({reply.step(), slot}));
        break;
      }
      case wire::Envelope::kParticlesAck:
        member = envelope.particles_ack().member(), epoch = envelope.particles_ack().epoch();
        FUZZ_CHECK(transfers_.contains(envelope.particles_ack().transfer()));
        break;
      case wire::Envelope::kMissingPatches:
        member = envelope.missing_patches().member(), epoch = envelope.missing_patches().epoch();
        FUZZ_CHECK(transfers_.contains(envelope.missing_patches().request()));
        break;
      case wire::Envelope::kResampleMessage:
        member = envelope.resample_message().member(), epoch = envelope.resample_message().epoch();
        FUZZ_CHECK(syncs_.contains(envelope.resample_message().next_step()));
        break;
      case wire::Envelope::kRecover:
        member = envelope.recover().member(), epoch = envelope.recover().epoch();
        FUZZ_CHECK(envelope.recover().step() <= session_.next_step());
        FUZZ_CHECK(!last_recover_ || now_ - *last_recover_ >= WorkerSession::kRecoverGap);
        last_recover_ = now_;
        break;
      default:  // a session sends nothing else
        std::fprintf(stderr, "worker_session: the session sent a %s\n",
                     std::string(transport::KindName(envelope)).c_str());
        std::abort();
    }
    FUZZ_CHECK(member == session_.member() && epoch == session_.epoch());
  }

  void CheckState() const {
    FUZZ_CHECK(session_.held() <= particles_);
    FUZZ_CHECK(session_.waiting() <= 2 * (WorkerSession::kWindow + 1));
    FUZZ_CHECK(session_.next_step() >= first_step_);
    FUZZ_CHECK(cache_.kept() * sizeof(dgmap::grid::Patch) <= kCacheBytes);
    FUZZ_CHECK(!tasks_.empty() || !session_.processing());
  }

  transport::PatchCache cache_;
  WorkerSession session_;
  Time now_;
  std::uint32_t particles_;
  std::uint64_t first_step_;
  std::deque<SessionTask> tasks_;
  std::set<std::pair<std::uint64_t, std::uint32_t>> given_;
  std::set<std::uint64_t> transfers_, syncs_;
  std::optional<Time> last_recover_;
};

}  // namespace

DGMAP_FUZZ_TARGET(worker_session) {
  dgmap::fuzz::ScriptReader script(data, size);
  const std::optional<dgmap::fuzz::ScriptHeader> header = script.Header();
  if (!header) return 0;
  Driver driver(*header, Time{} + std::chrono::seconds(1000));
  while (const std::optional<dgmap::fuzz::ScriptRecord> record = script.Next()) {
    switch (record->op) {
      case dgmap::fuzz::ScriptOp::kMessage:
        driver.Message(record->message);
        break;
      case dgmap::fuzz::ScriptOp::kWait:
        driver.Wait(record->operand);
        break;
      case dgmap::fuzz::ScriptOp::kResults:
        driver.Results(record->operand >> 1, (record->operand & 1) != 0);
        break;
      case dgmap::fuzz::ScriptOp::kAllResults:
        driver.Results(~std::size_t{0}, false);
        break;
    }
  }
  driver.Finish();
  return 0;
}
