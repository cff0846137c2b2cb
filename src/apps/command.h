#pragma once
// Sub-commands of the `dgmap` program register themselves here: each *_command.cc file defines one
// static CommandRegistration, so adding a command touches no other file.

#include <CLI/CLI.hpp>

#include <functional>
#include <string>
#include <vector>

namespace dgmap::apps {

using CommandSetup = std::function<void(CLI::App& program)>;

struct CommandRegistration {
  CommandRegistration(std::string name, CommandSetup setup);
};

// Commands in name order (so `dgmap --help` is stable).
std::vector<std::pair<std::string, CommandSetup>>& RegisteredCommands();

}  // namespace dgmap::apps
