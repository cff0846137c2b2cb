#pragma once
// Fault injection for tests (root only): two network namespaces joined by a veth pair, whose link
// can be delayed, made lossy, cut and restored. Processes run in a namespace through the command
// prefix of Exec() (`ip netns exec NAME`, e.g. SpawnOptions::prefix); the test itself can open a
// socket in one with SocketIn().
//
// Names start with "dgsec" and carry the creating process's id, so they collide with nobody's and
// leftovers of a test that was killed are recognised: every new pair first removes the pairs whose
// creator is gone. The destructor ends the processes still inside the namespaces (by their pid,
// from `ip netns pids`) and deletes both namespaces, which deletes the veth pair.
//
// Impairments use the kernel's netem qdisc when it has one. Without it (some cloud kernels lack
// sch_netem) loss and cuts fall back to iptables rules in the namespaces (the statistic match);
// a delay then cannot be made and Impair throws ImpairmentUnsupported, which a test reports as a
// skip with its message.

#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace dgmap::testing {

class ImpairmentUnsupported : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Impairment {
  double loss_percent = 0.0;               // packets dropped at random, 0–100
  std::chrono::milliseconds delay{0};      // added to every packet
  std::chrono::milliseconds jitter{0};     // ± around the delay (netem's uniform jitter)
};

// Runs a shell command; its output (stdout and stderr) and exit status.
struct CommandResult {
  int status = -1;
  std::string output;
};

inline CommandResult RunCommand(const std::string& command) {
  CommandResult result;
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return result;
  std::array<char, 512> buffer{};
  while (std::fgets(buffer.data(), buffer.size(), pipe) != nullptr) result.output += buffer.data();
  const int status = pclose(pipe);
  result.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

class NamespacePair {
 public:
  enum Side { kA = 0, kB = 1 };

  // Why this machine cannot make namespaces ("" when it can).
  static std::string Unavailable() {
    if (geteuid() != 0) return "needs root (network namespaces)";
    if (RunCommand("command -v ip").status != 0) return "needs ip (iproute2)";
    return "";
  }

  // Whether the kernel has netem (probed once, in a throwaway namespace).
  static bool HasNetem() {
    static const bool has = [] {
      NamespacePair probe;
      return probe.Try(kA, "tc qdisc add dev " + probe.interface(kA) + " root netem delay 1ms");
    }();
    return has;
  }

  NamespacePair() {
    static std::atomic<int> counter{0};
    RemoveLeftovers();
    const std::string stem = "dgsec" + std::to_string(getpid()) + "x" + std::to_string(counter++);
    const int subnet = 1 + static_cast<int>((getpid() * 7 + counter) % 250);
    for (int side = 0; side < 2; ++side) {
      names_[side] = stem + (side == kA ? "a" : "b");
      addresses_[side] = "10.213." + std::to_string(subnet) + "." + std::to_string(side + 1);
    }
    // Interface names are at most 15 characters: the pid and counter keep them unique.
    interfaces_[kA] = "dgs" + std::to_string(getpid() % 1000000) + "v" +
                      std::to_string(counter.load() % 100) + "a";
    interfaces_[kB] = interfaces_[kA].substr(0, interfaces_[kA].size() - 1) + "b";
    try {
      Must("ip netns add " + names_[kA]);
      Must("ip netns add " + names_[kB]);
      Must("ip link add " + interfaces_[kA] + " netns " + names_[kA] + " type veth peer name " +
           interfaces_[kB] + " netns " + names_[kB]);
      for (int side = 0; side < 2; ++side) {
        const auto s = static_cast<Side>(side);
        Must(In(s) + "ip link set lo up");
        Must(In(s) + "ip addr add " + addresses_[side] + "/24 dev " + interfaces_[side]);
        Must(In(s) + "ip link set " + interfaces_[side] + " up");
      }
    } catch (...) {
      Remove();
      throw;
    }
  }

  ~NamespacePair() { Remove(); }
  NamespacePair(const NamespacePair&) = delete;
  NamespacePair& operator=(const NamespacePair&) = delete;

  const std::string& name(Side side) const { return names_[side]; }
  const std::string& address(Side side) const { return addresses_[side]; }
  const std::string& interface(Side side) const { return interfaces_[side]; }

  // The command prefix that runs a program in a namespace.
  std::vector<std::string> Exec(Side side) const { return {"ip", "netns", "exec", names_[side]}; }

  // Applies `impairment` to the packets leaving `side` (both sides: the link both ways), in place
  // of what was there. Throws ImpairmentUnsupported for a delay on a kernel without netem.
  void Impair(const Impairment& impairment, bool both_ways = true) {
    for (int side = 0; side < (both_ways ? 2 : 1); ++side) Apply(static_cast<Side>(side), impairment);
  }
  // 100 % loss both ways: the link is cut, no packet passes, no connection is told.
  void Cut() { Impair({.loss_percent = 100.0}); }
  // The link as made: no loss, no delay.
  void Restore() { Impair({}); }

  // A socket of `type` (SOCK_STREAM, SOCK_DGRAM) that lives in `side`'s namespace, made by a
  // thread that enters the namespace (a thread's namespace is its own). The caller closes it.
  int SocketIn(Side side, int type) const {
    int result = -1;
    std::string error;
    std::thread maker([&] {
      const int ns = open(("/var/run/netns/" + names_[side]).c_str(), O_RDONLY | O_CLOEXEC);
      if (ns < 0 || setns(ns, CLONE_NEWNET) != 0) {
        error = "cannot enter " + names_[side];
      } else {
        result = socket(AF_INET, type | SOCK_CLOEXEC, 0);
      }
      if (ns >= 0) close(ns);
    });
    maker.join();
    if (result < 0) throw std::runtime_error("SocketIn: " + error);
    return result;
  }

 private:
  std::string In(Side side) const { return "ip netns exec " + names_[side] + " "; }

  static void Must(const std::string& command) {
    const CommandResult result = RunCommand(command);
    if (result.status != 0) {
      throw std::runtime_error("network namespaces: '" + command + "' failed: " + result.output);
    }
  }
  bool Try(Side side, const std::string& command) const {
    return RunCommand(In(side) + command).status == 0;
  }

  void Apply(Side side, const Impairment& impairment) {
    const std::string device = interfaces_[side];
    // Clear what the last Impair set (either kind).
    Try(side, "tc qdisc del dev " + device + " root");
    Try(side, "iptables -F OUTPUT");
    const bool none = impairment.loss_percent <= 0.0 && impairment.delay.count() == 0;
    if (none) return;
    if (HasNetem()) {
      std::ostringstream command;
      command << "tc qdisc add dev " << device << " root netem";
      if (impairment.delay.count() > 0) {
        command << " delay " << impairment.delay.count() << "ms";
        if (impairment.jitter.count() > 0) command << " " << impairment.jitter.count() << "ms";
      }
      if (impairment.loss_percent > 0.0) command << " loss " << impairment.loss_percent << "%";
      Must(In(side) + command.str());
      return;
    }
    if (impairment.delay.count() > 0) {
      throw ImpairmentUnsupported(
          "a delay needs the kernel's netem qdisc (sch_netem), which this kernel lacks");
    }
    if (RunCommand("command -v iptables").status != 0) {
      throw ImpairmentUnsupported("loss without netem needs iptables (scripts/install-deps)");
    }
    std::string rule = "iptables -A OUTPUT -o " + device;
    if (impairment.loss_percent < 100.0) {
      char probability[32];
      std::snprintf(probability, sizeof probability, "%.6f", impairment.loss_percent / 100.0);
      rule += std::string(" -m statistic --mode random --probability ") + probability;
    }
    Must(In(side) + rule + " -j DROP");
  }

  // Ends the processes left in a namespace (by pid) and deletes it.
  static void RemoveNamespace(const std::string& name) {
    std::istringstream pids(RunCommand("ip netns pids " + name).output);
    for (pid_t pid; pids >> pid;) kill(pid, SIGKILL);
    RunCommand("ip netns del " + name);
  }

  void Remove() {
    for (const std::string& name : names_) {
      if (!name.empty()) RemoveNamespace(name);
    }
  }

  // Pairs made by processes that no longer run (a test killed before its destructor).
  static void RemoveLeftovers() {
    const std::regex ours("^dgsec([0-9]+)x[0-9]+[ab]$");
    std::istringstream list(RunCommand("ip netns list").output);
    for (std::string line; std::getline(list, line);) {
      const std::string name = line.substr(0, line.find(' '));
      std::smatch match;
      if (!std::regex_match(name, match, ours)) continue;
      if (std::filesystem::exists("/proc/" + match[1].str())) continue;
      RemoveNamespace(name);
    }
  }

  std::array<std::string, 2> names_;
  std::array<std::string, 2> addresses_;
  std::array<std::string, 2> interfaces_;
};

}  // namespace dgmap::testing
