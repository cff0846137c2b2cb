#pragma once
// A run directory as `dgmap run --out DIR` leaves it, read back for the report: stats.json, the
// map, the trajectory and, when its relations file can be found, the error of every relation.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/map_image.h"
#include "eval/metric.h"
#include "io/log.h"

namespace dgmap::report {

struct RunLoadOptions {
  // The relations to evaluate the trajectory against; empty: the file stats.json names, if any.
  std::filesystem::path relations;
};

struct RunOutput {
  std::string label;  // the directory's name: table column and legend text
  std::filesystem::path directory;
  nlohmann::json stats;               // stats.json as the run wrote it
  eval::MapImage map;                 // map.yaml and its image, for drawing in the map frame
  std::vector<std::uint8_t> map_png;  // map.png as the run wrote it (else the map.yaml image)
  std::vector<io::StampedPose> trajectory;
  std::vector<double> processed_scan_ms;  // stats.json's time of every processed scan

  // The error of every relation; empty when no relations file was found.
  std::optional<eval::Report> relation_errors;
  std::filesystem::path relations_file;  // where relation_errors came from
  // The relation-error summary of the table (eval::ToJson's keys): relation_errors when computed,
  // so that table and plot agree, else stats.json's "evaluation"; null when there is neither.
  nlohmann::json evaluation;

  std::vector<std::string> notes;  // what the report cannot show of this run, and why
};

// Reads `directory`. stats.json, map.yaml (with its image) and trajectory.tum are required, since
// `dgmap run` writes all of them before it ends: throws std::runtime_error / io::InputError naming
// the file when one is missing or malformed. A relations file that cannot be found only leaves a
// note, unless options.relations names it explicitly.
RunOutput LoadRun(const std::filesystem::path& directory, const RunLoadOptions& options = {});

}  // namespace dgmap::report
