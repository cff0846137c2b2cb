#pragma once
// SIGINT (Ctrl-C) and SIGTERM end a worker or a main robot within a bound, whatever it is doing.
// The first signal sets requested() (the loops poll it and stop in order: a run writes what it has
// computed, a worker says goodbye); if the process has not finished `grace` later — a matching
// task that runs on, a peer that does not answer — a watchdog thread ends it with
// _exit(128 + signal) after one line on standard error. A second signal ends it at once.

#include <atomic>
#include <chrono>
#include <string>
#include <thread>

namespace dgmap::apps {

class StopSignals {
 public:
  static constexpr std::chrono::milliseconds kDefaultGrace{700};

  // Installs the handlers (one StopSignals per process at a time: std::logic_error otherwise).
  // `role` names the process in the line written when the watchdog ends it.
  explicit StopSignals(std::string role, std::chrono::milliseconds grace = kDefaultGrace);
  // Restores the previous handlers and stops the watchdog.
  ~StopSignals();
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

  bool requested() const { return flag().load(); }
  // The flag the signal sets (for loops that take an atomic<bool>).
  static const std::atomic<bool>& flag();

 private:
  void Watch();

  std::string role_;
  std::chrono::milliseconds grace_;
  void (*previous_int_)(int) = nullptr;
  void (*previous_term_)(int) = nullptr;
  std::thread watchdog_;
};

}  // namespace dgmap::apps
