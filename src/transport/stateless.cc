#include "transport/stateless.h"

#include <algorithm>

namespace dgmap::transport {

void WorkQueue::Begin(std::span<const int> preferred, std::size_t executors) {
  queues_.assign(executors + 1, {});
  for (std::size_t slot = 0; slot < preferred.size(); ++slot) {
    const int executor = preferred[slot];
    queues_[executor >= 0 && static_cast<std::size_t>(executor) < executors
                ? static_cast<std::size_t>(executor)
                : executors]
        .push_back(static_cast<int>(slot));
  }
}

bool WorkQueue::empty() const {
  return std::all_of(queues_.begin(), queues_.end(), [](const auto& q) { return q.empty(); });
}

std::vector<int> WorkQueue::Take(std::size_t executor, int most, int executors_alive) {
  std::size_t queued = 0;
  for (const auto& queue : queues_) queued += queue.size();
  const int share =
      static_cast<int>(queued / (2 * static_cast<std::size_t>(std::max(executors_alive, 1))));
  std::vector<int> slots;
  for (int count = std::clamp(share, 1, std::max(most, 1));
       static_cast<int>(slots.size()) < count;) {
    std::deque<int>* from = executor < queues_.size() && !queues_[executor].empty()
                                ? &queues_[executor]
                            : !queues_.back().empty() ? &queues_.back()
                                                      : nullptr;
    if (from != nullptr) {
      slots.push_back(from->front());
      from->pop_front();
      continue;
    }
    auto longest =
        std::max_element(queues_.begin(), queues_.end(),
                         [](const auto& a, const auto& b) { return a.size() < b.size(); });
    if (longest->empty()) break;
    slots.push_back(longest->back());
    longest->pop_back();
  }
  return slots;
}

void Requester::NextWindow(Time now) {
  const int doublings = std::min(std::max(failures_ - 1, 0), 5);
  ping_at_ = now + (failures_ > 0 ? times_.retry_interval * (1 << doublings) : Time::duration{});
  window_end_ = ping_at_ + times_.retry_interval;
  pinged_ = false;
}

bool Requester::WantsPing(Time now) {
  if (live_) return Heartbeat() <= now;
  if (now >= window_end_) NextWindow(now);  // no Pong in the last window
  return !pinged_ && now >= ping_at_;
}

void Requester::Pinged(Time now, bool sent) {
  if (sent) {
    pinged_ = true;
    last_sent_ = now;
  } else {
    ping_at_ = now + std::chrono::milliseconds(10);  // not connected yet: try again soon
  }
}

bool Requester::OnPong() {
  if (live_) return false;
  live_ = true;
  return true;
}

void Requester::Sent(std::vector<int> slots, std::uint64_t id, Time now) {
  flight_.push_back({std::move(slots), id, now, 0});
  last_sent_ = now;
}

Requester::Answer Requester::OnReply(const wire::Envelope& reply, std::uint64_t step) {
  const std::uint64_t id = reply.has_work_reply()        ? reply.work_reply().request()
                           : reply.has_missing_patches() ? reply.missing_patches().request()
                           : reply.has_busy()            ? reply.busy().request()
                                                         : 0;
  auto request = std::find_if(flight_.begin(), flight_.end(),
                              [id](const Request& r) { return r.id == id && id != 0; });
  if (!live_ || request == flight_.end()) return {};  // late or duplicate: not for a request
  if (reply.has_busy()) return {Verdict::kBusy, &*request};
  if (reply.has_missing_patches()) {
    const Retry retry = NextRetry(request->missing_rounds);
    return {retry == Retry::kGiveUp ? Verdict::kFail : Verdict::kResend, &*request, retry};
  }
  const wire::WorkReply& work = reply.work_reply();
  std::vector<int> slots(work.slot().begin(), work.slot().end());
  std::vector<int> asked = request->slots;
  std::sort(slots.begin(), slots.end());
  std::sort(asked.begin(), asked.end());
  const bool fits = work.step() == step && slots == asked;
  return {fits ? Verdict::kAccept : Verdict::kFail, &*request};
}

void Requester::Resent(Request& request, std::uint64_t id, Time now) {
  request.id = id;
  request.sent = now;
  last_sent_ = now;
}

void Requester::Completed(const Request& request) {
  failures_ = 0;
  std::erase_if(flight_, [&](const Request& r) { return &r == &request; });
}

bool Requester::Expired(Time now) const {
  return std::any_of(flight_.begin(), flight_.end(),
                     [&](const Request& r) { return now - r.sent >= times_.timeout; });
}

std::vector<int> Requester::Fail(Time now) {
  std::vector<int> slots;
  for (const Request& request : flight_)
    slots.insert(slots.end(), request.slots.begin(), request.slots.end());
  flight_.clear();
  live_ = false;
  ++failures_;
  NextWindow(now);
  return slots;
}

Time Requester::NextTimer() const {
  if (!live_) return pinged_ ? window_end_ : ping_at_;
  Time oldest = Time::max();
  for (const Request& request : flight_) oldest = std::min(oldest, request.sent);
  return oldest == Time::max() ? Heartbeat() : oldest + times_.timeout;
}

Time Requester::Heartbeat() const {
  // Requests in flight have their timeout (and the worker heard us when they went).
  if (times_.heartbeat.count() <= 0 || !flight_.empty()) return Time::max();
  return last_sent_ + times_.heartbeat;
}

}  // namespace dgmap::transport
