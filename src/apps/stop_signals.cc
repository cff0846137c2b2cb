#include "apps/stop_signals.h"

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <stdexcept>

namespace dgmap::apps {
namespace {

std::atomic<bool> stop_requested{false};
std::atomic<int> signal_number{0};
std::atomic<bool> installed{false};
int wake_pipe[2] = {-1, -1};  // [0] read by the watchdog; the handler writes 's', the end 'q'

extern "C" void OnStopSignal(int signal) {
  signal_number = signal;
  stop_requested = true;
  const char byte = 's';
  [[maybe_unused]] const ssize_t written = write(wake_pipe[1], &byte, 1);  // async-signal-safe
}

}  // namespace

const std::atomic<bool>& StopSignals::flag() { return stop_requested; }

StopSignals::StopSignals(std::string role, std::chrono::milliseconds grace)
    : role_(std::move(role)), grace_(grace) {
  if (installed.exchange(true)) throw std::logic_error("StopSignals: one at a time");
  if (pipe2(wake_pipe, O_CLOEXEC) != 0) {
    installed = false;
    throw std::runtime_error("StopSignals: pipe failed");
  }
  stop_requested = false;
  signal_number = 0;
  watchdog_ = std::thread([this] { Watch(); });
  previous_int_ = std::signal(SIGINT, OnStopSignal);
  previous_term_ = std::signal(SIGTERM, OnStopSignal);
}

StopSignals::~StopSignals() {
  std::signal(SIGINT, previous_int_);
  std::signal(SIGTERM, previous_term_);
  const char byte = 'q';
  [[maybe_unused]] const ssize_t written = write(wake_pipe[1], &byte, 1);
  watchdog_.join();
  close(wake_pipe[0]);
  close(wake_pipe[1]);
  wake_pipe[0] = wake_pipe[1] = -1;
  installed = false;
}

void StopSignals::Watch() {
  char byte = 0;
  // Until the first signal (or the end).
  while (read(wake_pipe[0], &byte, 1) != 1) {}
  if (byte == 'q') return;
  pollfd item{wake_pipe[0], POLLIN, 0};
  const int ready = poll(&item, 1, static_cast<int>(grace_.count()));
  if (ready == 1 && read(wake_pipe[0], &byte, 1) == 1 && byte == 'q') return;
  // Still running after the grace, or a second signal: end it now.
  std::fprintf(stderr, "%s: %s; ending now\n", role_.c_str(),
               ready == 1 ? "a second stop signal" : "still busy after the stop signal's grace");
  std::fflush(stderr);
  _exit(128 + signal_number.load());
}

}  // namespace dgmap::apps
