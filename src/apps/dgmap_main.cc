// The `dgmap` program: run, eval, simulate, worker, report, … (see each *_command.cc).

#include <algorithm>
#include <cstdio>
#include <exception>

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

int main(int argc, char** argv) {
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
