#pragma once
// The Stateless architecture's decisions (paper, Section III-B.1) without sockets or clocks: the
// work queue of particle slots, and one Requester per remote worker that decides when to ping it,
// what a reply means, when a request has waited too long and when the worker has failed.
// StatelessBackend is the thin loop that drives them; docs/PROTOCOL.md has the tables.

#include <chrono>
#include <cstdint>
#include <deque>
#include <span>
#include <vector>

#include "transport/patch_sync.h"

namespace dgmap::transport {

// Slots of one step, queued per executor (the requesters, then the local threads) and in one
// queue for anybody. An executor takes its own first (the particles whose parents it matched,
// whose patches its worker holds), then anybody's, then steals from the back of the longest.
class WorkQueue {
 public:
  // preferred[slot]: the executor that matched the slot's parent, or -1.
  void Begin(std::span<const int> preferred, std::size_t executors);
  // Up to `most` slots, fewer as the queue empties (guided self-scheduling: big batches while
  // there is much to do, single particles at the end so that no executor idles long).
  std::vector<int> Take(std::size_t executor, int most, int executors_alive);
  void GiveBack(int slot) { queues_.back().push_front(slot); }
  bool empty() const;

 private:
  std::vector<std::deque<int>> queues_{1};  // per executor, and a last one for anybody
};

struct RequesterTimes {
  std::chrono::milliseconds timeout{2000};        // a request unanswered this long: failed
  std::chrono::milliseconds retry_interval{250};  // an absent worker is pinged this often
  // A live worker sent nothing this long is pinged, so that it knows we are alive (0: never).
  std::chrono::milliseconds heartbeat{1000};
  int pipeline_depth = 2;  // requests kept at the worker (it starts on the next meanwhile)
};

// A request on its way: its particles and the envelope sequence that names it.
struct Request {
  std::vector<int> slots;
  std::uint64_t id = 0;
  Time sent;
  int missing_rounds = 0;
};

class Requester {
 public:
  enum class Verdict { kIgnore, kAccept, kResend, kFail, kBusy };
  struct Answer {
    Verdict verdict = Verdict::kIgnore;
    Request* request = nullptr;
    Retry retry = Retry::kNamed;  // for kResend
  };

  explicit Requester(const RequesterTimes& times) : times_(times) {}

  bool live() const { return live_; }
  bool HasRoom() const { return live_ && static_cast<int>(flight_.size()) < times_.pipeline_depth; }
  const std::vector<Request>& in_flight() const { return flight_; }

  // Whether a Ping is due now: absent, to find the worker; live, the heartbeat (nothing sent and
  // nothing in flight for an interval). The loop says whether it could send it.
  bool WantsPing(Time now);
  void Pinged(Time now, bool sent);
  // The worker answers a ping: true if it has just (re)joined (a new peer: it may have restarted).
  bool OnPong();
  void Sent(std::vector<int> slots, std::uint64_t id, Time now);
  // What a reply from the worker means during step `step`; a WorkReply that does not fit the
  // request it names (another step, other particles) is kFail; Busy for a request, kBusy.
  Answer OnReply(const wire::Envelope& reply, std::uint64_t step);
  void Resent(Request& request, std::uint64_t id, Time now);
  void Completed(const Request& request);
  // A request has waited the timeout (a helper answering just under it is in time).
  bool Expired(Time now) const;
  // The worker failed us: the slots in flight, for another executor; it is pinged again after a
  // back-off that doubles with each failure in a row (Paranoid Pirate, up to 32 intervals).
  std::vector<int> Fail(Time now);
  Time NextTimer() const;

 private:
  void NextWindow(Time now);
  Time Heartbeat() const;  // when the next heartbeat Ping is due (live)

  RequesterTimes times_;
  bool live_ = false;
  int failures_ = 0;
  std::vector<Request> flight_;
  Time window_end_{};  // the current probe window: one Ping, then wait for its Pong until here
  Time ping_at_{};
  bool pinged_ = false;
  Time last_sent_{};  // anything, for the heartbeat
};

}  // namespace dgmap::transport
