#include "transport/worker_session.h"

#include <algorithm>

namespace dgmap::transport {
namespace {

[[noreturn]] void Refuse(const std::string& what) { throw DecodeError(what); }

}  // namespace

WorkerSession::WorkerSession(std::uint64_t run, const wire::StartPackage& start, PatchCache& cache,
                             std::function<wire::WorkerLoad(double)> load,
                             const DecodeLimits& limits)
    : run_(run),
      member_(start.member()),
      epoch_(start.epoch()),
      particle_count_(start.particle_count()),
      matcher_(FromProto(start.matcher())),
      grid_(FromProto(start.grid())),
      cache_(&cache),
      load_(std::move(load)),
      limits_(limits),
      step_(start.next_step()) {}

SessionOutput WorkerSession::OnMessage(const wire::Envelope& envelope, Time now) {
  SessionOutput out;
  Dispatch(envelope, now, out);
  return out;
}

void WorkerSession::Dispatch(const wire::Envelope& envelope, Time now, SessionOutput& out) {
  switch (envelope.body_case()) {
    case wire::Envelope::kGoOn:
      return OnSync(envelope, envelope.go_on().next_step(), now, out);
    case wire::Envelope::kIndexMessage:
      return OnSync(envelope, envelope.index_message().next_step(), now, out);
    case wire::Envelope::kSensorData:
      return OnSensor(envelope, now, out);
    case wire::Envelope::kParticles:
      return OnParticles(envelope.particles(), now, out);
    default:
      Refuse("a " + std::string(KindName(envelope)) + " is not for a Stateful session");
  }
}

void WorkerSession::OnSync(const wire::Envelope& envelope, std::uint64_t next_step, Time now,
                           SessionOutput& out) {
  if (phase_ == Phase::kAwaitSync && next_step == step_) {
    if (envelope.has_index_message()) {
      ApplyIndex(envelope.index_message(), out);
    } else {
      phase_ = Phase::kAwaitSensor;
    }
    return Advance(now, out);
  }
  if (next_step == step_ && envelope.has_index_message() && last_resample_ &&
      last_resample_->resample_message().next_step() == next_step) {
    out.push.push_back(*last_resample_);  // the main robot did not get our ResampleMessage
    return;
  }
  if (next_step != step_ && next_step - step_ <= kWindow) {
    Keep(envelope, next_step, kSync);
    // sync(s + 1) while s is being processed is normal; anything else means we missed something.
    if (!(phase_ == Phase::kProcessing && next_step == step_ + 1)) RequestRecovery(now, out);
  }
}

void WorkerSession::OnSensor(const wire::Envelope& envelope, Time now, SessionOutput& out) {
  const wire::SensorData& sensor = envelope.sensor_data();
  if (finished_step_ == sensor.step()) {
    out.push.push_back(Reply(finished_, *finished_step_, 0.0, true));  // they did not arrive
  } else if (phase_ == Phase::kAwaitSensor && sensor.step() == step_) {
    StartStep(sensor, now, out);
  } else if (!(phase_ == Phase::kProcessing && sensor.step() == step_) &&
             sensor.step() - step_ <= kWindow) {
    Keep(envelope, sensor.step(), kSensor);  // we missed a sync message or the Particles
    RequestRecovery(now, out);
  }
}

void WorkerSession::OnParticles(const wire::Particles& particles, Time now, SessionOutput& out) {
  if (phase_ != Phase::kAwaitParticles || particles.next_step() != step_) {
    if (last_ack_ == particles.transfer()) out.push.push_back(Ack());  // ours was lost
    return;
  }
  const PatchBundle bundle = DecompressBundle(particles.patches(), limits_);
  if (room_ && !room_(bundle.contents.size()))
    throw OverBudget("particles: no room for " + std::to_string(bundle.contents.size()) +
                     " patches");
  if (bundle.maps.size() != static_cast<std::size_t>(particles.slot_size()))
    Refuse("particles: " + std::to_string(bundle.maps.size()) + " patch tables for " +
           std::to_string(particles.slot_size()) + " slots");
  const ContentIndex contents = IndexContents(bundle.contents);
  std::vector<PatchKey> missing;
  std::unordered_map<std::uint32_t, KeyedMap> built;
  for (int i = 0; i < particles.slot_size(); ++i)
    if (std::find(awaiting_.begin(), awaiting_.end(), particles.slot(i)) != awaiting_.end())
      built.emplace(particles.slot(i), AssembleMap(grid_, bundle.maps[static_cast<std::size_t>(i)],
                                                   contents, *cache_, run_, missing));
  if (!missing.empty()) {
    for (auto& [slot, map] : built) partial_.insert_or_assign(slot, std::move(map));
    wire::Envelope answer;
    wire::MissingPatches& request = Signed(answer.mutable_missing_patches());
    request.set_request(particles.transfer());
    *request.mutable_patches() = ToProto(missing);
    out.push.push_back(std::move(answer));
    return;
  }
  partial_.clear();
  for (auto& [slot, map] : built) {
    maps_.insert_or_assign(slot, std::move(map));
    std::erase(awaiting_, slot);
  }
  last_ack_ = particles.transfer();
  out.push.push_back(Ack());
  if (awaiting_.empty()) phase_ = Phase::kAwaitSensor;
  Advance(now, out);  // a SensorData may have come (resent) while the maps were missing
}

void WorkerSession::Keep(const wire::Envelope& envelope, std::uint64_t step, Kind kind) {
  for (Early& early : early_)
    if (early.step == step && early.kind == kind) return void(early.envelope = envelope);
  early_.push_back({step, kind, envelope});
}

// Applies the buffered message the protocol waits for, if it is there; drops what is stale.
void WorkerSession::Advance(Time now, SessionOutput& out) {
  while (phase_ == Phase::kAwaitSync || phase_ == Phase::kAwaitSensor) {
    const Kind wanted = phase_ == Phase::kAwaitSync ? kSync : kSensor;
    std::erase_if(early_, [&](const Early& e) {
      return e.step - step_ > kWindow || (e.step == step_ && e.kind < wanted);
    });
    auto it = std::find_if(early_.begin(), early_.end(),
                           [&](const Early& e) { return e.step == step_ && e.kind == wanted; });
    if (it == early_.end()) return;
    const wire::Envelope envelope = std::move(it->envelope);
    early_.erase(it);
    // Its own error boundary: a refusal drops this message, not the output of the message or the
    // result that made its turn come (OnResult and Tick are called outside any boundary).
    try {
      Dispatch(envelope, now, out);
    } catch (const DecodeError& error) {
      LogRejected("worker session (a message that waited)", error.what());
    }
  }
}

// The maps the new owners give this member: copies of the parents held (patches are shared
// copy-on-write), and a ResampleMessage naming the slots whose parents are not here.
void WorkerSession::ApplyIndex(const wire::IndexMessage& index, SessionOutput& out) {
  if (static_cast<std::uint32_t>(index.owners_size()) != particle_count_)
    Refuse("an IndexMessage with " + std::to_string(index.owners_size()) + " owners for " +
           std::to_string(particle_count_) + " particles");
  // Name the patches the held maps changed since the last IndexMessage (s, slot, px, py), s the
  // last step processed: the names the main robot gives the same contents when it brings its
  // container up to s. Naming once per handshake copies a written patch once per interval.
  if (finished_step_)
    for (auto& [slot, map] : maps_)
      for (KeyedMap::Change& change : map.NameChanges(*finished_step_, slot))
        cache_->Insert(run_, change.key, std::move(change.patch), /*keep=*/false);
  std::unordered_map<std::uint32_t, KeyedMap> held;
  std::size_t copied = 0;  // copies share their patches, not their tables: bound those
  wire::Envelope answer;
  wire::ResampleMessage& resample = Signed(answer.mutable_resample_message());
  resample.set_next_step(index.next_step());
  for (std::uint32_t slot = 0; slot < particle_count_; ++slot) {
    if (index.owners(static_cast<int>(slot)) != static_cast<std::int32_t>(member_)) continue;
    const std::uint32_t parent =
        index.parents().empty() ? slot : index.parents(static_cast<int>(slot));
    if (auto it = maps_.find(parent); it != maps_.end()) {
      if ((copied += it->second.table_patches()) > limits_.max_bundle_patches)
        Refuse("an IndexMessage whose copies' tables pass " +
               std::to_string(limits_.max_bundle_patches) + " patches");
      held.emplace(slot, it->second);
    } else {
      resample.add_missing(slot);
    }
  }
  maps_ = std::move(held);
  awaiting_.assign(resample.missing().begin(), resample.missing().end());
  partial_.clear();
  phase_ = awaiting_.empty() ? Phase::kAwaitSensor : Phase::kAwaitParticles;
  last_resample_ = answer;
  out.push.push_back(std::move(answer));
}

std::size_t WorkerSession::table_bytes() const {
  // While a step's tasks run, their threads grow the maps: the figure of before the step.
  if (processing()) return table_bytes_;
  std::size_t bytes = 0;
  for (const auto* maps : {&maps_, &partial_})
    for (const auto& [slot, map] : *maps) bytes += map.table_bytes();
  table_bytes_ = bytes;
  return bytes;
}

wire::Envelope WorkerSession::Ack() const {
  wire::Envelope envelope;
  Signed(envelope.mutable_particles_ack()).set_transfer(*last_ack_);
  return envelope;
}

void WorkerSession::StartStep(const wire::SensorData& sensor, Time now, SessionOutput& out) {
  for (std::uint32_t slot : sensor.slot())
    if (!maps_.contains(slot))  // out of step with the main robot: it times us out, resyncs us
      Refuse("SensorData for slot " + std::to_string(slot) + ", which this worker does not hold");
  scan_ = std::make_shared<const geometry::LaserScan>(FromProto(sensor.scan()));
  prepared_ =
      std::make_shared<const matching::PreparedScan>(matching::PrepareScan(*scan_, matcher_));
  match_ = sensor.match();
  const std::vector<filter::ParticleWork> work = WorkOf(sensor.pose(), sensor.noise());
  outstanding_ = work.size();
  finished_.Clear();
  finished_step_.reset();
  phase_ = Phase::kProcessing;
  for (std::size_t i = 0; i < work.size(); ++i)
    out.tasks.push_back({step_, sensor.slot(static_cast<int>(i)), work[i]});
  if (work.empty()) FinishStep(now, out);
}

matching::MatchResult WorkerSession::Compute(const SessionTask& task) {
  // Each task writes its own slot's map; nothing else changes while the step's tasks run.
  if (room_ && !room_(0)) throw OverBudget("no room for the maps of a step");  // ends the session
  KeyedMap& map = maps_.at(task.slot);
  const filter::ScanStep step{task.step, scan_.get(), prepared_.get(), match_};
  // No naming here: the patches a scan changes are named at the next IndexMessage.
  return filter::ProcessParticle(map.grid(), step, task.work, matcher_);
}

SessionOutput WorkerSession::OnResult(const SessionTask& task, const matching::MatchResult& result,
                                      double busy_seconds, Time now) {
  SessionOutput out;
  if (phase_ != Phase::kProcessing || task.step != step_) return out;
  if (unsent_.slot_size() == 0) first_unsent_ = now;
  AddResult(unsent_, task.slot, result, &task.work.predicted);
  AddResult(finished_, task.slot, result, &task.work.predicted);
  unsent_busy_ += busy_seconds;
  // Results go in batches: the main robot hears progress (and so that we are alive) without
  // paying an envelope per particle.
  if (static_cast<std::size_t>(unsent_.slot_size()) >= kBatch && outstanding_ > 1)
    Flush(false, out);
  if (--outstanding_ == 0) FinishStep(now, out);
  return out;
}

SessionOutput WorkerSession::Tick(Time now) {
  SessionOutput out;
  if (unsent_.slot_size() > 0 && now - first_unsent_ > kBatchAge) Flush(false, out);
  return out;
}

wire::Envelope WorkerSession::Reply(const wire::WorkReply& results, std::uint64_t step, double busy,
                                    bool last) const {
  wire::Envelope envelope;
  *envelope.mutable_work_reply() = results;
  wire::WorkReply& reply = Signed(envelope.mutable_work_reply());
  reply.set_step(step);
  // The last batch of a step also carries the process clocks (for the CPU load figures).
  if (last) {
    *reply.mutable_load() = load_(busy);
  } else {
    reply.mutable_load()->set_busy_seconds(busy);
  }
  return envelope;
}

void WorkerSession::Flush(bool last, SessionOutput& out) {
  if (unsent_.slot_size() == 0) return;
  out.push.push_back(Reply(unsent_, step_, unsent_busy_, last));
  unsent_.Clear();
  unsent_busy_ = 0.0;
}

void WorkerSession::FinishStep(Time now, SessionOutput& out) {
  Flush(true, out);
  finished_step_ = step_;
  phase_ = Phase::kAwaitSync;
  ++step_;
  Advance(now, out);
}

void WorkerSession::RequestRecovery(Time now, SessionOutput& out) {
  if (now - last_recover_ < kRecoverGap) return;
  last_recover_ = now;
  wire::Envelope envelope;
  Signed(envelope.mutable_recover()).set_step(step_);
  out.push.push_back(std::move(envelope));
}

bool WorkerRuns::Admit(std::uint64_t run, const std::string& key, bool claims,
                       std::string_view kind, Time now) {
  auto it = runs_.find(run);
  if (it == runs_.end()) {
    if (!claims) return true;
    std::optional<security::PeerQuota::Lease> lease = quota_.Lend(key);
    if (lease) runs_.emplace(run, Run{key, std::move(*lease), now});
    return lease.has_value();
  }
  if (it->second.key != key)
    Refuse("a " + std::string(kind) + " for run " + std::to_string(run) + " from key " + key +
           ", not from the key that started the run");
  it->second.last_heard = now;
  return true;
}

void WorkerRuns::Heard(std::uint64_t run, Time now) {
  if (auto it = runs_.find(run); it != runs_.end()) it->second.last_heard = now;
}

void WorkerRuns::Hold(std::uint64_t run) {
  if (auto it = runs_.find(run); it != runs_.end()) it->second.holds = true;
}

void WorkerRuns::Refused(std::uint64_t run) {
  if (auto it = runs_.find(run); it != runs_.end() && !it->second.holds) runs_.erase(it);
}

std::vector<std::uint64_t> WorkerRuns::Expire(Time now) {
  std::vector<std::uint64_t> expired;
  std::erase_if(runs_, [&](const auto& entry) {
    const bool idle = now - entry.second.last_heard > idle_;
    if (idle) expired.push_back(entry.first);
    return idle;
  });
  return expired;
}

}  // namespace dgmap::transport
