// `dgmap run --spawn-workers K` end to end: the program's outputs are byte-identical to the
// classical mode's, and the worker processes it started are gone when it has finished.

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/prctl.h>

#include <cerrno>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "testing/paths.h"
#include "testing/temporary_directory.h"
#include "testing/transport_support.h"

namespace dgmap::transport {
namespace {

std::string Slurp(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

// The output directories of this test process, removed when it ends.
const dgmap::testing::TemporaryDirectory& Scratch() {
  static const dgmap::testing::TemporaryDirectory directory("dgmap_cli_test");
  return directory;
}

std::filesystem::path RunDgmap(const std::string& name, const std::string& mode_arguments) {
  const std::filesystem::path out = Scratch() / name;
  const std::string command =
      test::DgmapProgram().string() + " run " +
      (dgmap::testing::DatasetsDir() / "intel" / "intel.orig.bag").string() + " --out " +
      out.string() + " --particles 20 --max-scans 700 --seed 3 --quiet " + mode_arguments;
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
  return out;
}

bool Running(pid_t pid) { return kill(pid, 0) == 0 || errno != ESRCH; }

TEST(DgmapRun, SpawnedWorkersGiveTheClassicalBytesAndAreStoppedAfterwards) {
  const std::filesystem::path classical = RunDgmap("classical", "");
  const std::string trajectory = Slurp(classical / "trajectory.tum");
  const std::string map = Slurp(classical / "map.pgm");
  ASSERT_FALSE(trajectory.empty());
  for (const std::string mode : {"stateless", "stateful", "threads"}) {
    const std::string workers = mode == "threads" ? " --local-workers 3" : " --spawn-workers 2";
    const std::filesystem::path out = RunDgmap(mode, "--mode " + mode + workers);
    EXPECT_EQ(Slurp(out / "trajectory.tum"), trajectory) << mode;
    EXPECT_EQ(Slurp(out / "map.pgm"), map) << mode;
    if (mode == "threads") continue;
    const nlohmann::json stats = nlohmann::json::parse(Slurp(out / "stats.json"));
    ASSERT_TRUE(stats.contains("distributed")) << mode;
    const nlohmann::json& distributed = stats["distributed"];
    ASSERT_EQ(distributed["spawned_worker_pids"].size(), 2u);
    for (const auto& pid : distributed["spawned_worker_pids"])
      EXPECT_FALSE(Running(pid.get<pid_t>())) << mode;
    for (const auto& worker : distributed["workers"])
      EXPECT_GT(worker["particles_matched"].get<int>(), 0) << mode;
  }
  std::filesystem::remove_all(classical.parent_path());
}

// Our children (with PR_SET_CHILD_SUBREAPER, also the orphans of our children).
std::vector<pid_t> Children() {
  std::vector<pid_t> children;
  for (const auto& entry : std::filesystem::directory_iterator("/proc")) {
    const std::string name = entry.path().filename();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream stat(entry.path() / "stat");
    std::string line;
    if (!std::getline(stat, line)) continue;
    const auto close = line.rfind(')');
    if (close == std::string::npos) continue;
    std::istringstream fields(line.substr(close + 2));
    char state = 0;
    pid_t parent = 0;
    fields >> state >> parent;
    if (parent == getpid() && state != 'Z') children.push_back(std::stoi(name));
  }
  return children;
}

TEST(DgmapRun, BadDistributedSettingsAreErrorsAndLeaveNoWorkers) {
  // Workers the run started and did not stop would become our children when it ends.
  ASSERT_EQ(prctl(PR_SET_CHILD_SUBREAPER, 1), 0);
  // More particles handed out than there are: an error after the workers were started.
  const std::filesystem::path out = Scratch() / "bad";
  const std::string command =
      test::DgmapProgram().string() + " run " +
      (dgmap::testing::DatasetsDir() / "intel" / "intel.orig.bag").string() + " --out " +
      out.string() +
      " --particles 10 --max-scans 50 --quiet --mode stateful --spawn-workers 2 "
      "--split 8,8 2>/dev/null";
  EXPECT_NE(std::system(command.c_str()), 0);
  const std::string classical_workers =
      test::DgmapProgram().string() + " run " +
      (dgmap::testing::DatasetsDir() / "intel" / "intel.orig.bag").string() + " --out " +
      out.string() + " --max-scans 10 --quiet --spawn-workers 1 2>/dev/null";
  EXPECT_NE(std::system(classical_workers.c_str()), 0) << "classical takes no workers";
  std::filesystem::remove_all(out);
  const std::vector<pid_t> leaked = Children();
  EXPECT_TRUE(leaked.empty()) << leaked.size() << " worker(s) outlived the failed run";
  for (pid_t pid : leaked) kill(pid, SIGKILL);
  prctl(PR_SET_CHILD_SUBREAPER, 0);
}

TEST(WorkerProcess, StopEndsTheProcess) {
  pid_t pid = 0;
  {
    WorkerProcess worker = test::SpawnWorker();
    pid = worker.pid();
    EXPECT_TRUE(worker.Alive());
    EXPECT_TRUE(Running(pid));
  }
  EXPECT_FALSE(Running(pid));
}

}  // namespace
}  // namespace dgmap::transport
