#include "transport/stateful.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

namespace dgmap::transport {
namespace {

constexpr int kNobody = -2;

// The (member, epoch) a message from a member names itself by: its fields of those names.

}  // namespace

std::optional<std::pair<std::uint32_t, std::uint32_t>> SenderOf(const wire::Envelope& envelope) {
  if (envelope.body_case() == wire::Envelope::BODY_NOT_SET) return std::nullopt;
  const auto* field = wire::Envelope::descriptor()->FindFieldByNumber(envelope.body_case());
  const google::protobuf::Message& body = envelope.GetReflection()->GetMessage(envelope, field);
  const auto* member = body.GetDescriptor()->FindFieldByName("member");
  const auto* epoch = body.GetDescriptor()->FindFieldByName("epoch");
  if (member == nullptr || epoch == nullptr) return std::nullopt;
  return std::pair(body.GetReflection()->GetUInt32(body, member),
                   body.GetReflection()->GetUInt32(body, epoch));
}

Coordinator::Coordinator(int members, StatefulPolicy policy, Accounting& accounting,
                         ParticleStore& store, wire::StartPackage start)
    : members_(Index(members)),
      policy_(std::move(policy)),
      accounting_(&accounting),
      store_(&store),
      start_(std::move(start)) {}

void Coordinator::Start(int particle_count, std::uint64_t first_step, Time now) {
  particle_count_ = particle_count;
  start_.set_particle_count(static_cast<std::uint32_t>(particle_count));
  owners_.assign(Index(particle_count), kLocal);
  next_step_ = first_step;
  for (Member& member : members_) member.opened = now;
  PingAbsent(now);
}

bool Coordinator::AllLive() const {
  return std::all_of(members_.begin(), members_.end(),
                     [](const Member& m) { return m.state == State::kLive; });
}

// --- members -------------------------------------------------------------------------------------

void Coordinator::PingAbsent(Time now) {
  for (int m = 0; m < static_cast<int>(members_.size()); ++m) {
    Member& member = members_[Index(m)];
    if (member.state == State::kLive || member.state == State::kJoining ||
        now - member.last_ping < policy_.ping_interval)
      continue;
    // Lazy Pirate: now and then a fresh socket (it connects at once, and drops stale messages);
    // not on every ping, so that a slow answer is not thrown away with its socket.
    if (now - member.opened >
        std::max<Time::duration>(std::chrono::seconds(1), 4 * policy_.ping_interval)) {
      out_.reopen.push_back(m);
      member.opened = now;
    }
    member.last_ping = now;
    wire::Envelope ping;
    ping.mutable_ping()->set_nonce(static_cast<std::uint64_t>(m));
    Send(m, std::move(ping));
  }
}

// A member that answers pings gets a StartPackage (a new session, and a new epoch: whatever the
// old session still sends is stale); its Pong from inside the session makes it live.
void Coordinator::Join(int m, Time now) {
  Member& member = members_[Index(m)];
  member.state = State::kJoining;
  member.answering = false;
  member.join_deadline = now + policy_.timeout;
  store_->Joined(m);
  wire::Envelope envelope;
  wire::StartPackage& start = *envelope.mutable_start_package() = start_;
  start.set_member(static_cast<std::uint32_t>(m));
  start.set_epoch(++member.epoch);
  start.set_next_step(next_step_);
  Send(m, std::move(envelope));
}

void Coordinator::OnSendFailed(int m) {
  if (members_[Index(m)].state == State::kJoining) members_[Index(m)].state = State::kAbsent;
}

void Coordinator::OnBusy(int m) {
  Member& member = members_[Index(m)];
  accounting_->Count(Counter::kWorkerBusy);
  if (member.state == State::kJoining) member.state = State::kAbsent;  // asked again later
  if (member.state == State::kLive) DeclareDead(m, "busy");
}

void Coordinator::OnPong(int m, const wire::Pong& pong, Time now) {
  Member& member = members_[Index(m)];
  if (member.state == State::kLive && pong.instance() != member.instance)
    DeclareDead(m, "restarted");
  if (member.state == State::kLive) return;
  if (member.state != State::kJoining) {
    member.instance = pong.instance();
    member.answering = true;
    if (phase_ == Phase::kIdle) Join(m, now);  // joins wait for a sync point (or Start)
    return;
  }
  if (!pong.in_session() || pong.epoch() != member.epoch) return;  // an older Pong
  member.state = State::kLive;
  member.instance = pong.instance();
  member.last_heard = now;
  member.rate = 0.0;
  joined_now_.push_back(m);
  membership_changed_ = true;
  accounting_->Count(Counter::kWorkerJoins);
  spdlog::info("stateful: worker {} joined at step {} (epoch {})", m, next_step_, member.epoch);
  MaybeSynchronize(now);
}

void Coordinator::DeclareDead(int m, const char* why) {
  Member& member = members_[Index(m)];
  spdlog::warn("stateful: worker {} lost ({}): its particles are processed here until it answers",
               m, why);
  member.state = State::kDead;
  member.stage = Stage::kDone;
  ++member.epoch;
  std::replace(owners_.begin(), owners_.end(), m, kLocal);
  membership_changed_ = true;
  accounting_->Count(Counter::kWorkerDeaths);
  if (phase_ != Phase::kStep) return;
  for (std::uint32_t slot : member.slots) {  // the container holds the particles (lazily)
    if (received_[slot] || step_owners_[slot] != m) continue;
    step_owners_[slot] = kLocal;
    ++local_count_;
    out_.local.push_back(slot);
    accounting_->Count(Counter::kRescuedParticles);
  }
}

void Coordinator::OnPushed(const wire::Envelope& envelope, std::size_t bytes, Time now) {
  const auto sender = SenderOf(envelope);
  if (!sender || sender->first >= members_.size())
    throw DecodeError("a " + std::string(KindName(envelope)) + " from no member");
  const int m = static_cast<int>(sender->first);
  Member& member = members_[sender->first];
  accounting_->Received(m, KindName(envelope), bytes);
  // A member we declared dead (or an older session of it) may still talk: not to us any more.
  if (member.state != State::kLive || sender->second != member.epoch)
    return accounting_->Count(Counter::kStaleMessages);
  member.last_heard = now;
  if (envelope.has_work_reply()) return OnReply(m, envelope.work_reply(), now);
  const std::uint64_t awaited = phase_ == Phase::kStep ? step_ : next_step_;
  if (envelope.has_recover() && envelope.recover().step() == awaited && Waiting(member)) {
    accounting_->Count(Counter::kRecoveries);
    SendAgain(m);
  } else if (phase_ == Phase::kHandshake) {
    OnHandshake(m, envelope, now);
  }
}

// --- a step --------------------------------------------------------------------------------------

void Coordinator::BeginStep(std::uint64_t step, bool match, const wire::LaserScan& scan,
                            std::span<const filter::ParticleWork> work, Time now) {
  phase_ = Phase::kStep;
  step_ = step;
  step_start_ = now;
  work_.assign(work.begin(), work.end());
  results_.assign(work.size(), {});
  received_.assign(work.size(), 0);
  outstanding_ = work.size();
  step_owners_ = owners_;
  local_count_ = local_done_ = 0;
  for (Member& member : members_) member.slots.clear();
  for (std::uint32_t slot = 0; slot < work.size(); ++slot) {
    if (owners_[slot] >= 0) members_[Index(owners_[slot])].slots.push_back(slot);
    if (owners_[slot] == kLocal) out_.local.push_back(slot), ++local_count_;
  }
  for (int m = 0; m < static_cast<int>(members_.size()); ++m) {
    Member& member = members_[Index(m)];
    member.received = 0;
    member.busy = 0.0;
    member.resent = false;
    member.sensor.Clear();
    if (member.state != State::kLive) continue;
    // A member without particles still gets a (scan-less) SensorData: the protocol moves in lock
    // step, sync(s) → SensorData(s) → sync(s + 1).
    wire::SensorData& sensor = *member.sensor.mutable_sensor_data();
    sensor.set_step(step);
    sensor.set_match(match);
    if (!member.slots.empty()) *sensor.mutable_scan() = scan;
    sensor.mutable_slot()->Add(member.slots.begin(), member.slots.end());
    std::vector<filter::ParticleWork> chosen;
    for (std::uint32_t slot : member.slots) chosen.push_back(work[slot]);
    AddWork(chosen, sensor.mutable_pose(), sensor.mutable_noise());
    out_.broadcast.push_back({m, member.sensor, {m}});
    member.published = member.last_heard = now;
  }
}

void Coordinator::OnReply(int m, const wire::WorkReply& reply, Time now) {
  if (phase_ != Phase::kStep || reply.step() != step_) return;  // a resend of an earlier step
  Member& member = members_[Index(m)];
  std::size_t taken = 0;
  for (int i = 0; i < reply.slot_size(); ++i) {
    const std::uint32_t slot = reply.slot(i);
    if (slot >= received_.size() || step_owners_[slot] != m || received_[slot]) continue;
    const matching::MatchResult result = ResultAt(reply, i, work_[slot].predicted);
    const geometry::Pose2& p = result.pose;
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.theta))
      continue;  // a pose step that gives no pose: the member will be timed out for it
    results_[slot] = result;
    received_[slot] = 1;
    --outstanding_;
    ++member.received;
    ++taken;
    store_->Accepted(m, step_, slot, result.pose);
  }
  if (member.received == member.slots.size()) member.completed = now;
  accounting_->Matched(m, taken, reply.load().busy_seconds());
  member.busy += reply.load().busy_seconds();
  if (reply.load().wall_seconds() > 0) accounting_->Load(m, reply.load());
}

void Coordinator::OnLocalResult(std::uint32_t slot, const matching::MatchResult& result,
                                double busy, Time now) {
  results_[slot] = result;
  received_[slot] = 1;
  --outstanding_;
  accounting_->Matched(Accounting::kLocal, 1, busy);
  if (++local_done_ == local_count_) local_completed_ = now;
}

std::vector<matching::MatchResult> Coordinator::EndStep(Time now) {
  phase_ = Phase::kIdle;
  const double wait = Seconds(now - step_start_);
  accounting_->Count(Counter::kStepWaitSeconds, wait);
  // What the slowest member's matching does not explain: messages on their way, queues, and the
  // main robot's own hand-offs.
  double busiest = local_count_ > 0 ? Seconds(local_completed_ - step_start_) : 0.0;
  for (const Member& member : members_) busiest = std::max(busiest, member.busy);
  accounting_->Count(Counter::kNetworkWaitSeconds, std::max(0.0, wait - busiest));
  MeasureRates();
  return std::move(results_);
}

// Particles per second of wall time from SensorData to the last reply: what the split must
// balance (it includes the network and whatever else runs on that computer).
void Coordinator::MeasureRates() {
  auto update = [](double& rate, std::size_t particles, Time::duration took) {
    if (particles < 2 || took <= Time::duration{}) return;
    const double measured = static_cast<double>(particles) / Seconds(took);
    rate = rate == 0.0 ? measured : 0.7 * rate + 0.3 * measured;
  };
  for (Member& member : members_)
    if (member.state == State::kLive)
      update(member.rate, member.slots.size(), member.completed - member.published);
  update(local_rate_, local_count_, local_completed_ - step_start_);
}

// --- silence -------------------------------------------------------------------------------------

// A live member we wait for: its replies to the step, or its part of the handshake.
bool Coordinator::Waiting(const Member& member) const {
  return member.state == State::kLive &&
         (phase_ == Phase::kStep ? member.received < member.slots.size()
                                 : phase_ == Phase::kHandshake && member.stage != Stage::kDone);
}

// What a member we wait for needs again, over its control link (a lost broadcast, a SUB that
// joined late): the sync and SensorData of the step, or the last handshake message.
void Coordinator::SendAgain(int m) {
  const Member& member = members_[Index(m)];
  if (phase_ == Phase::kHandshake && member.stage == Stage::kAwaitAck)
    return Send(m, member.particles);
  if (sync_.body_case() != wire::Envelope::BODY_NOT_SET) Send(m, sync_);
  if (phase_ == Phase::kStep && member.sensor.has_sensor_data()) Send(m, member.sensor);
}

// A member silent for resend_after gets what it needs again, once; silent for the timeout, it is
// dead (in a step its particles are matched here). The handshake ends with nobody left to wait for.
void Coordinator::Watch(Time now) {
  bool waiting = false;
  for (int m = 0; m < static_cast<int>(members_.size()); ++m) {
    Member& member = members_[Index(m)];
    if (!Waiting(member)) continue;
    if (now - member.last_heard > policy_.resend_after && !member.resent) {
      member.resent = true;
      accounting_->Count(phase_ == Phase::kStep ? Counter::kSensorResends : Counter::kSyncResends);
      SendAgain(m);
    }
    if (now - member.last_heard > policy_.timeout)
      DeclareDead(m, phase_ == Phase::kStep ? "no WorkReply" : "no answer in the handshake");
    waiting = waiting || Waiting(member);
  }
  if (phase_ == Phase::kHandshake && !waiting) {
    announced_ = owners_;
    phase_ = Phase::kIdle;
  }
}

void Coordinator::Heartbeat(Time now) {
  if (policy_.heartbeat.count() <= 0) return;
  for (int m = 0; m < static_cast<int>(members_.size()); ++m) {
    Member& member = members_[Index(m)];
    if (member.state != State::kLive) continue;
    // Something went since the last look: the interval starts again.
    if (std::exchange(member.sent, false)) {
      member.last_ping = now;
    } else if (now - member.last_ping >= policy_.heartbeat) {
      wire::Envelope ping;
      ping.mutable_ping()->set_nonce(static_cast<std::uint64_t>(m));
      Send(m, std::move(ping));
      member.sent = false;
      member.last_ping = now;
    }
  }
}

void Coordinator::Tick(Time now) {
  PingAbsent(now);
  Heartbeat(now);
  for (std::size_t m = 0; m < members_.size(); ++m) {
    if (members_[m].state != State::kJoining || now < members_[m].join_deadline) continue;
    spdlog::warn("stateful: worker {} answered a ping but not the StartPackage", m);
    members_[m].state = State::kAbsent;
  }
  Watch(now);
  MaybeSynchronize(now);
}

Time Coordinator::NextTimer(Time now) const {
  Time next = now + policy_.ping_interval;
  for (const Member& member : members_) {
    if (member.state == State::kJoining) next = std::min(next, member.join_deadline);
    if (Waiting(member))
      next = std::min(next,
                      member.last_heard + (member.resent ? policy_.timeout : policy_.resend_after));
    if (member.state == State::kAbsent || member.state == State::kDead)
      next = std::min(next, member.last_ping + policy_.ping_interval);
    if (member.state == State::kLive && policy_.heartbeat.count() > 0)
      next = std::min(next, member.last_ping + policy_.heartbeat);
  }
  return std::max(next, now);
}

// --- between steps -------------------------------------------------------------------------------

void Coordinator::BeginSync(std::vector<int> parents, bool force_index, Time now) {
  if (!force_index) next_step_ = step_ + 1;
  parents_ = std::move(parents);
  force_index_ = force_index;
  phase_ = Phase::kJoining;
  for (int m = 0; m < static_cast<int>(members_.size()); ++m)
    if (members_[Index(m)].answering) Join(m, now);
  MaybeSynchronize(now);
}

// The sync goes on once no member is between its StartPackage and its Pong.
void Coordinator::MaybeSynchronize(Time now) {
  if (phase_ == Phase::kJoining &&
      std::none_of(members_.begin(), members_.end(),
                   [](const Member& m) { return m.state == State::kJoining; }))
    Synchronize(now);
}

void Coordinator::Synchronize(Time now) {
  std::vector<int> identity(parents_.size());
  std::iota(identity.begin(), identity.end(), 0);
  // 1. Who holds what next: the quotas, and (auto) only a split worth changing.
  std::vector<int> quota = Quotas();
  const bool automatic = policy_.split.empty();
  const bool rebalance_due = automatic && ++syncs_since_rebalance_ >= policy_.rebalance_interval;
  if (!membership_changed_ && !force_index_ && automatic) {
    if (rebalance_due && BetterSplit(quota)) {
      accounting_->Count(Counter::kRebalances);
      syncs_since_rebalance_ = 0;
    } else {
      quota = Split();
    }
  }
  const std::vector<int> assigned = Assign(quota);
  // 2. The container: brought up to date where a particle moves to another member, resampled.
  std::vector<int> moving;
  for (std::size_t i = 0; i < parents_.size(); ++i)
    if (assigned[i] != owners_[Index(parents_[i])] &&
        std::find(moving.begin(), moving.end(), parents_[i]) == moving.end())
      moving.push_back(parents_[i]);
  const bool index = force_index_ || parents_ != identity || assigned != announced_;
  store_->Resample(parents_, moving, index, next_step_);
  owners_ = assigned;
  membership_changed_ = false;
  // 3. GoOn, or the IndexMessage and the handshake with every live member.
  std::vector<int> live;
  for (int m = 0; m < static_cast<int>(members_.size()); ++m)
    if (members_[Index(m)].state == State::kLive) live.push_back(m);
  sync_.Clear();
  if (!index) {
    sync_.mutable_go_on()->set_next_step(next_step_);
    out_.broadcast.push_back({kAll, sync_, live});
    phase_ = Phase::kIdle;
    return;
  }
  wire::IndexMessage& message = *sync_.mutable_index_message();
  message.set_next_step(next_step_);
  if (parents_ != identity) message.mutable_parents()->Add(parents_.begin(), parents_.end());
  message.mutable_owners()->Add(owners_.begin(), owners_.end());
  out_.broadcast.push_back({kAll, sync_, live});
  // Fresh subscribers may not get the broadcast (slow joiner): send it to them directly too.
  for (int m : std::exchange(joined_now_, {})) Send(m, sync_);
  for (int m : live) {
    members_[Index(m)].stage = Stage::kAwaitResample;
    members_[Index(m)].last_heard = now;
    members_[Index(m)].resent = false;
  }
  accounting_->Count(parents_ == identity ? Counter::kSplitHandshakes
                                          : Counter::kResamplingHandshakes);
  phase_ = Phase::kHandshake;
  Watch(now);
}

// IndexMessage → ResampleMessage (the slots it lacks) → Particles → ParticlesAck; MissingPatches
// in between follow patch_sync.h's rule.
void Coordinator::OnHandshake(int m, const wire::Envelope& envelope, Time now) {
  Member& member = members_[Index(m)];
  if (envelope.has_resample_message() && member.stage == Stage::kAwaitResample &&
      envelope.resample_message().next_step() == next_step_) {
    const wire::ResampleMessage& resample = envelope.resample_message();
    member.transfer_slots.clear();
    for (std::uint32_t slot : resample.missing())
      if (slot < owners_.size() && owners_[slot] == m) member.transfer_slots.push_back(slot);
    if (member.transfer_slots.size() != static_cast<std::size_t>(resample.missing_size()))
      LogRejected("stateful handshake", "a ResampleMessage asking for others' particles");
    member.stage = Stage::kDone;
    member.missing_rounds = 0;
    accounting_->Count(Counter::kParticlesTransferred,
                       static_cast<double>(member.transfer_slots.size()));
    if (!member.transfer_slots.empty()) Transfer(m, {}, now);
  } else if (envelope.has_particles_ack() && member.stage == Stage::kAwaitAck &&
             envelope.particles_ack().transfer() == member.transfer) {
    member.stage = Stage::kDone;
  } else if (envelope.has_missing_patches() && member.stage == Stage::kAwaitAck &&
             envelope.missing_patches().request() == member.transfer) {
    accounting_->Count(Counter::kMissingPatchRounds);
    const Retry retry = NextRetry(member.missing_rounds);
    if (retry == Retry::kGiveUp) {
      DeclareDead(m, "missing patches after it got every one");
    } else {
      const Resend resend = Resend::For(envelope.missing_patches().patches(), retry);
      if (resend.everything) accounting_->Count(Counter::kFullParticleTransfers);
      Transfer(m, resend, now);
    }
  }
  Watch(now);
}

void Coordinator::Transfer(int m, const Resend& resend, Time now) {
  Member& member = members_[Index(m)];
  std::size_t contents = 0;
  member.particles.Clear();
  wire::Particles& particles = *member.particles.mutable_particles();
  particles.set_next_step(next_step_);
  particles.set_transfer(member.transfer = ++transfers_);
  particles.mutable_slot()->Add(member.transfer_slots.begin(), member.transfer_slots.end());
  particles.set_patches(store_->Bundle(m, member.transfer_slots, resend, contents));
  accounting_->Count(Counter::kPatchesTransferred, static_cast<double>(contents));
  Send(m, member.particles);
  member.stage = Stage::kAwaitAck;
  member.resent = false;
  member.last_heard = now;
}

// --- the split -----------------------------------------------------------------------------------

std::vector<int> Coordinator::Split() const {
  std::vector<int> count(members_.size() + 1, 0);
  for (int owner : owners_) ++count[Column(owner)];
  return count;
}

// How many particles each member should hold (members, then the main robot last): the fixed
// split for the live members, or in proportion to the measured rates ("auto"; an unmeasured
// member counts as the mean), by largest remainders so that the counts add up to N exactly.
std::vector<int> Coordinator::Quotas() const {
  const std::size_t k = members_.size();
  std::vector<int> quota(k + 1, 0);
  if (!policy_.split.empty()) {
    for (std::size_t m = 0; m < k; ++m)
      if (members_[m].state == State::kLive) quota[m] = policy_.split[m];
    quota[k] = particle_count_ - std::accumulate(quota.begin(), quota.end(), 0);
    return quota;
  }
  std::vector<double> weight(k + 1, 0.0);
  double known = 0.0;
  int known_count = 0, live = 0;
  for (const Member& member : members_)
    if (member.state == State::kLive && member.rate > 0) known += member.rate, ++known_count;
  if (policy_.local_threads > 0 && local_rate_ > 0) known += local_rate_, ++known_count;
  const double mean = known_count > 0 ? known / known_count : 1.0;
  for (std::size_t m = 0; m < k; ++m)
    if (members_[m].state == State::kLive)
      weight[m] = members_[m].rate > 0 ? members_[m].rate : mean, ++live;
  if (policy_.local_threads > 0 || live == 0) weight[k] = local_rate_ > 0 ? local_rate_ : mean;
  const double total = std::accumulate(weight.begin(), weight.end(), 0.0);
  std::vector<std::pair<double, std::size_t>> remainders;
  int handed_out = 0;
  for (std::size_t m = 0; m <= k; ++m) {
    const double exact = particle_count_ * weight[m] / total;
    handed_out += quota[m] = static_cast<int>(std::floor(exact));
    remainders.emplace_back(exact - quota[m], m);
  }
  std::sort(remainders.begin(), remainders.end(),
            [](const auto& a, const auto& b) { return a.first > b.first; });
  for (std::size_t i = 0; handed_out < particle_count_; ++i, ++handed_out)
    ++quota[remainders[i % remainders.size()].second];
  return quota;
}

// The owners after resampling: a child stays with whoever holds its parent while that member's
// quota allows (no transfer), the rest fill the remaining quotas.
std::vector<int> Coordinator::Assign(const std::vector<int>& quota) const {
  std::vector<int> count(members_.size() + 1, 0);
  std::vector<int> assigned(parents_.size(), kNobody);
  for (std::size_t i = 0; i < parents_.size(); ++i) {
    const int holder = owners_[Index(parents_[i])];
    if (count[Column(holder)] < quota[Column(holder)]) ++count[Column(assigned[i] = holder)];
  }
  std::size_t next = 0;
  for (int& owner : assigned) {
    if (owner != kNobody) continue;
    while (count[next] >= quota[next]) ++next;
    owner = next == members_.size() ? kLocal : static_cast<int>(next);
    ++count[next];
  }
  return assigned;
}

// Worth moving particles? Only if the slowest member would finish at least 10% sooner.
bool Coordinator::BetterSplit(const std::vector<int>& proposed) const {
  auto makespan = [&](const std::vector<int>& counts) {
    double worst = 0.0;
    for (std::size_t m = 0; m < counts.size(); ++m) {
      if (counts[m] == 0) continue;
      const double rate = m < members_.size() ? members_[m].rate : local_rate_;
      if (rate <= 0) return std::numeric_limits<double>::infinity();
      worst = std::max(worst, counts[m] / rate);
    }
    return worst;
  };
  return makespan(proposed) < 0.9 * makespan(Split());
}

}  // namespace dgmap::transport
