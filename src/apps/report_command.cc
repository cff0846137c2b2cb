// `dgmap report RUN_DIR [--compare OTHER_RUN_DIR…]`: the HTML report of `dgmap run` outputs, with
// compared runs as extra columns and series (src/report/report.h).

#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "apps/command.h"
#include "eval/trajectory_io.h"
#include "report/report.h"
#include "report/run_data.h"

namespace dgmap::apps {
namespace {

struct ReportArguments {
  std::filesystem::path run;
  std::vector<std::filesystem::path> compare;
  std::filesystem::path ground_truth;
  std::filesystem::path relations;
  std::filesystem::path out;
  std::vector<std::string> notes;
};

void RunReport(const ReportArguments& arguments) {
  report::ReportInput input;
  report::RunLoadOptions load;
  load.relations = arguments.relations;
  input.runs.push_back(report::LoadRun(arguments.run, load));
  for (const std::filesystem::path& other : arguments.compare) {
    input.runs.push_back(report::LoadRun(other, load));
  }

  // A simulated run's directory usually sits beside the simulation's own files.
  std::filesystem::path ground_truth = arguments.ground_truth;
  if (ground_truth.empty()) {
    const std::filesystem::path beside = arguments.run / ".." / "ground_truth.tum";
    if (std::filesystem::exists(beside)) ground_truth = beside.lexically_normal();
  }
  if (!ground_truth.empty()) {
    input.ground_truth = eval::ReadTrajectory(ground_truth);
    input.ground_truth_file = ground_truth;
  }
  input.notes = arguments.notes;

  const std::filesystem::path html =
      arguments.out.empty() ? arguments.run / "report.html" : arguments.out;
  const report::WrittenReport written = report::WriteReport(html, input);
  std::printf("report: %s\n", written.html.string().c_str());
}

void Setup(CLI::App& program) {
  auto arguments = std::make_shared<ReportArguments>();
  auto* command = program.add_subcommand(
      "report", "HTML report of `dgmap run` outputs: table, map, trajectories, time, errors");
  command->add_option("RUN_DIR", arguments->run, "output directory of `dgmap run`")
      ->required()
      ->check(CLI::ExistingDirectory);
  command->add_option("--compare", arguments->compare, "further run directories to compare with")
      ->check(CLI::ExistingDirectory);
  command
      ->add_option("--ground-truth", arguments->ground_truth,
                   "ground-truth trajectory (TUM) to draw; default RUN_DIR/../ground_truth.tum "
                   "when it exists")
      ->check(CLI::ExistingFile);
  command
      ->add_option("--relations", arguments->relations,
                   "relations file to evaluate every run against; default the one in stats.json")
      ->check(CLI::ExistingFile);
  command->add_option("--out", arguments->out, "the HTML file; default RUN_DIR/report.html");
  command->add_option("--note", arguments->notes, "a line to show above the table (repeatable)");
  command->callback([arguments] { RunReport(*arguments); });
}

const CommandRegistration registration{"report", Setup};

}  // namespace
}  // namespace dgmap::apps
