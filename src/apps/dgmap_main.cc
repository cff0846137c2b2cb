// The `dgmap` program: run, eval, simulate, worker, report, … (see each *_command.cc).

#include <algorithm>
#include <cstdio>
#include <exception>
#include <string_view>
#include <vector>

#include "apps/command.h"

namespace dgmap::apps {

std::vector<std::pair<std::string, CommandSetup>>& RegisteredCommands() {
  static std::vector<std::pair<std::string, CommandSetup>> commands;
  return commands;
}

CommandRegistration::CommandRegistration(std::string name, CommandSetup setup) {
  auto& commands = RegisteredCommands();
  commands.emplace_back(std::move(name), std::move(setup));
  std::sort(commands.begin(), commands.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
}

}  // namespace dgmap::apps

namespace {

// roslaunch appends its special arguments (__name:=…, __log:=…) to every node's command line;
// they are ROS's, never dgmap's, so that `dgmap worker` can run as a ROS node they are dropped.
std::vector<char*> WithoutRosArguments(int argc, char** argv) {
  std::vector<char*> kept;
  for (int i = 0; i < argc; ++i) {
    const std::string_view argument = argv[i];
    const bool ros = i > 0 && argument.starts_with("__") && argument.find(":=") != std::string_view::npos;
    if (!ros) kept.push_back(argv[i]);
  }
  return kept;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<char*> arguments = WithoutRosArguments(argc, argv);
  argc = static_cast<int>(arguments.size());
  argv = arguments.data();
  CLI::App program{"dgmap: distributed GMapping SLAM"};
  program.require_subcommand(1);
  program.set_version_flag("--version", DGMAP_VERSION);
  for (auto& [name, setup] : dgmap::apps::RegisteredCommands()) setup(program);
  try {
    program.parse(argc, argv);
  } catch (const CLI::ParseError& error) {
    return program.exit(error);
  } catch (const std::exception& error) {
    std::fprintf(stderr, "dgmap: error: %s\n", error.what());
    return 1;
  }
  return 0;
}
