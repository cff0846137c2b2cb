#include "report/run_data.h"

#include <cerrno>
#include <cstring>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include "eval/trajectory_io.h"

namespace dgmap::report {
namespace {

std::vector<std::uint8_t> ReadBytes(const std::filesystem::path& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw std::runtime_error(path.string() + ": cannot read: " + std::strerror(errno));
  return {std::istreambuf_iterator<char>(file), std::istreambuf_iterator<char>()};
}

nlohmann::json ReadStats(const std::filesystem::path& directory) {
  const std::filesystem::path path = directory / "stats.json";
  if (!std::filesystem::exists(path)) {
    throw std::runtime_error(path.string() +
                             ": not found (is the directory a `dgmap run --out` directory?)");
  }
  std::ifstream file(path);
  try {
    return nlohmann::json::parse(file);
  } catch (const nlohmann::json::parse_error& error) {
    throw io::InputError(path.string() + ": " + error.what());
  }
}

std::vector<double> ProcessedScanTimes(const nlohmann::json& stats,
                                       const std::filesystem::path& directory) {
  const auto found = stats.find("processed_scan_ms");
  if (found == stats.end()) return {};
  if (!found->is_array()) {
    throw io::InputError((directory / "stats.json").string() +
                         ": processed_scan_ms: expected an array of milliseconds");
  }
  std::vector<double> times;
  for (const auto& value : *found) {
    if (!value.is_number()) {
      throw io::InputError((directory / "stats.json").string() +
                           ": processed_scan_ms: expected numbers, found " + value.dump());
    }
    times.push_back(value.get<double>());
  }
  return times;
}

// The directory's own name, also for "RUN/" and "." (whose filename() is empty or ".").
std::string Label(const std::filesystem::path& directory) {
  std::filesystem::path normal = std::filesystem::absolute(directory).lexically_normal();
  if (normal.filename().empty()) normal = normal.parent_path();
  return normal.filename().string();
}

// The relations file to evaluate against: the one asked for, else the one the run recorded.
std::optional<std::filesystem::path> FindRelations(const nlohmann::json& stats,
                                                   const RunLoadOptions& options, RunOutput& run) {
  if (!options.relations.empty()) {
    if (!std::filesystem::exists(options.relations)) {
      throw std::runtime_error(options.relations.string() + ": relations file not found");
    }
    return options.relations;
  }
  const auto evaluation = stats.find("evaluation");
  if (evaluation == stats.end() || !evaluation->contains("relations_file")) {
    run.notes.push_back("no relations file recorded in stats.json: no error per relation");
    return std::nullopt;
  }
  const std::filesystem::path recorded = (*evaluation)["relations_file"].get<std::string>();
  if (!std::filesystem::exists(recorded)) {
    // A relative path is relative to where `dgmap run` was started, which is not recorded.
    run.notes.push_back("relations file " + recorded.string() +
                        " (recorded in stats.json) not found from here: no error per relation; "
                        "give it with --relations");
    return std::nullopt;
  }
  return recorded;
}

void EvaluateRelations(const std::filesystem::path& relations_file, RunOutput& run) {
  // The odometry bridges relation stamps between processed scans, as `dgmap run` does with the
  // input log's odometry; corrected.clf holds the same ODOM lines and lives in the run directory.
  std::vector<io::OdometrySample> odometry;
  const std::filesystem::path corrected = run.directory / "corrected.clf";
  if (std::filesystem::exists(corrected)) {
    odometry = eval::ReadOdometry(corrected);
  } else {
    run.notes.push_back(
        "corrected.clf not found: relation stamps between processed scans take "
        "the nearest pose, so the errors may differ from the run's own");
  }
  run.relations_file = relations_file;
  run.relation_errors =
      eval::Evaluate(run.trajectory, eval::ReadRelations(relations_file), {}, odometry);
  run.evaluation = eval::ToJson(*run.relation_errors);
}

}  // namespace

RunOutput LoadRun(const std::filesystem::path& directory, const RunLoadOptions& options) {
  if (!std::filesystem::is_directory(directory)) {
    throw std::runtime_error(directory.string() + ": not a directory");
  }
  RunOutput run;
  run.directory = directory;
  run.label = Label(directory);
  run.stats = ReadStats(directory);
  if (!run.stats.is_object()) {
    throw io::InputError((directory / "stats.json").string() + ": expected a JSON object");
  }
  run.processed_scan_ms = ProcessedScanTimes(run.stats, directory);
  run.map = eval::ReadMapYaml(directory / "map.yaml");
  const std::filesystem::path png = directory / "map.png";
  run.map_png = std::filesystem::exists(png) ? ReadBytes(png) : run.map.png;

  const std::filesystem::path trajectory = directory / "trajectory.tum";
  if (!std::filesystem::exists(trajectory)) {
    throw std::runtime_error(trajectory.string() + ": not found");
  }
  run.trajectory = eval::ReadTrajectory(trajectory);
  // A real-time replay says so: its drops, and so its result, depend on the machine's speed.
  if (const auto realtime = run.stats.find("realtime");
      realtime != run.stats.end() && realtime->is_object()) {
    const auto notice = realtime->find("notice");
    run.notes.push_back(notice != realtime->end() && notice->is_string()
                            ? notice->get<std::string>()
                            : std::string("real-time replay: the result depends on timing"));
  }

  if (const auto relations = FindRelations(run.stats, options, run)) {
    EvaluateRelations(*relations, run);
  } else if (const auto evaluation = run.stats.find("evaluation"); evaluation != run.stats.end()) {
    run.evaluation = *evaluation;
  }
  return run;
}

}  // namespace dgmap::report
