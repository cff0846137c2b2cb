// SIGTERM and Ctrl-C end a process within 1 s whatever it does: a process stuck in a loop that
// never looks at the flag is ended by the watchdog; a worker busy matching for a main robot and
// the main robot itself both end within 1 s of SIGTERM.

#include "apps/stop_signals.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <sstream>
#include <thread>

#include "testing/paths.h"
#include "testing/processes.h"
#include "testing/temporary_directory.h"

namespace dgmap::apps {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

// Forks a child that installs StopSignals and then runs `body`; returns its pid.
template <typename Body>
pid_t ForkWithStopSignals(std::chrono::milliseconds grace, Body body) {
  const pid_t pid = fork();
  if (pid == 0) {
    {
      const StopSignals stop("test child", grace);
      body(stop);
    }
    _exit(0);
  }
  return pid;
}

// How long `pid` takes to end after `signal`, and its wait status; the test fails past `bound`.
std::pair<std::chrono::milliseconds, int> TimeToEnd(pid_t pid, int signal,
                                                    std::chrono::milliseconds bound) {
  const auto start = Clock::now();
  kill(pid, signal);
  int status = 0;
  while (waitpid(pid, &status, WNOHANG) != pid) {
    if (Clock::now() - start > bound) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      ADD_FAILURE() << "still running " << bound.count() << " ms after signal " << signal;
      break;
    }
    std::this_thread::sleep_for(2ms);
  }
  return {std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - start), status};
}

TEST(StopSignals, AStuckProcessIsEndedAfterTheGrace) {
  const pid_t pid = ForkWithStopSignals(300ms, [](const StopSignals&) {
    std::atomic<std::uint64_t> spins{0};
    for (;;) spins.fetch_add(1, std::memory_order_relaxed);  // never looks at the flag
  });
  std::this_thread::sleep_for(100ms);
  const auto [elapsed, status] = TimeToEnd(pid, SIGTERM, 2s);
  EXPECT_GE(elapsed, 250ms);
  EXPECT_LT(elapsed, 1s);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 128 + SIGTERM) << status;
}

TEST(StopSignals, AnOrderlyStopEndsNormallyAndASecondSignalAtOnce) {
  const pid_t orderly = ForkWithStopSignals(5s, [](const StopSignals& stop) {
    while (!stop.requested()) std::this_thread::sleep_for(1ms);
  });
  std::this_thread::sleep_for(100ms);
  const auto [elapsed, status] = TimeToEnd(orderly, SIGINT, 2s);
  EXPECT_LT(elapsed, 500ms);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;

  const pid_t stuck = ForkWithStopSignals(5s, [](const StopSignals&) {
    for (;;) std::this_thread::sleep_for(1ms);
  });
  std::this_thread::sleep_for(100ms);
  kill(stuck, SIGINT);
  std::this_thread::sleep_for(50ms);
  const auto [second, second_status] = TimeToEnd(stuck, SIGINT, 2s);
  EXPECT_LT(second, 500ms);
  EXPECT_TRUE(WIFEXITED(second_status) && WEXITSTATUS(second_status) == 128 + SIGINT);
}

// user + system CPU time of a process in clock ticks (/proc/PID/stat fields 14 and 15).
long CpuTicks(pid_t pid) {
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(stat)), std::istreambuf_iterator<char>());
  std::istringstream fields(text.substr(text.rfind(')') + 2));
  std::string field;
  long utime = 0, stime = 0;
  for (int i = 3; i <= 15 && fields >> field; ++i) {
    if (i == 14) utime = std::stol(field);
    if (i == 15) stime = std::stol(field);
  }
  return utime + stime;
}

// The endpoint from a worker's first line ("dgmap worker: listening on ENDPOINT").
std::string WaitForEndpoint(const testing::ChildProcess& worker) {
  const auto end = Clock::now() + 20s;
  while (Clock::now() < end) {
    const std::string output = worker.Output();
    const std::size_t at = output.find("listening on ");
    const std::size_t line_end = output.find('\n', at);
    if (at != std::string::npos && line_end != std::string::npos)
      return output.substr(at + 13, line_end - at - 13);
    std::this_thread::sleep_for(10ms);
  }
  return "";
}

TEST(StopSignals, ABusyWorkerAndItsMainRobotEachEndWithinOneSecondOfSigterm) {
  const testing::TemporaryDirectory directory("dgmap_stop");  // removed pass or fail
  const std::filesystem::path& scratch = directory.path();
  const std::string dgmap = (testing::BinaryDir() / "dgmap").string();
  for (const std::string mode : {"stateless", "stateful"}) {
    testing::ChildProcess worker = testing::ChildProcess::Start(
        {dgmap, "worker", "--endpoint", "tcp://127.0.0.1:*", "--insecure", "--quiet"},
        scratch / (mode + "-worker.txt"));
    const std::string endpoint = WaitForEndpoint(worker);
    ASSERT_FALSE(endpoint.empty()) << worker.Output();
    testing::ChildProcess main = testing::ChildProcess::Start(
        {dgmap, "run", (testing::DatasetsDir() / "intel" / "intel.derived.clf.gz").string(),
         "--out", (scratch / mode).string(), "--quiet", "--particles", "150", "--mode", mode,
         "--workers", endpoint, "--insecure"},
        scratch / (mode + "-main.txt"));
    // Wait until the worker is busy matching (its CPU time grows).
    long ticks = CpuTicks(worker.pid());
    for (int i = 0; i < 300 && CpuTicks(worker.pid()) < ticks + 20; ++i)
      std::this_thread::sleep_for(20ms);
    ticks = CpuTicks(worker.pid());
    std::this_thread::sleep_for(200ms);
    ASSERT_GT(CpuTicks(worker.pid()), ticks) << "the worker is not busy: " << main.Output();

    const auto worker_start = Clock::now();
    worker.Signal(SIGTERM);
    EXPECT_TRUE(worker.WaitFor(1s).has_value()) << mode << ": the worker outlived SIGTERM by 1 s";
    const auto worker_ms =
        std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - worker_start);

    const auto main_start = Clock::now();
    main.Signal(SIGTERM);
    EXPECT_TRUE(main.WaitFor(1s).has_value()) << mode << ": the main robot outlived SIGTERM by 1 s";
    const auto main_ms =
        std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - main_start);
    std::printf("%s: worker ended %lld ms after SIGTERM, main robot %lld ms\n", mode.c_str(),
                static_cast<long long>(worker_ms.count()), static_cast<long long>(main_ms.count()));
  }
}

}  // namespace
}  // namespace dgmap::apps
