#pragma once
// The report of one run, or of several compared side by side (e.g. classical vs. stateful): a
// summary table, the map, the trajectories over the map, the processing time per scan and the
// error per relation, as one HTML page that needs nothing beside it.

#include <filesystem>
#include <string>
#include <vector>

#include "io/log.h"
#include "report/run_data.h"

namespace dgmap::report {

struct ReportInput {
  std::vector<RunOutput>
      runs;  // the first is the run the report is about; the others compare with it
  std::vector<io::StampedPose> ground_truth;  // world frame, any stamp order; empty: none
  std::filesystem::path ground_truth_file;    // for the captions
  std::vector<std::string> notes;             // shown above the table (e.g. a mode not run)
};

// The pictures as SVG documents; relation_errors is empty when no run has relation errors.
struct ReportPictures {
  std::string trajectories;  // the first run's map with every trajectory and the ground truth
  std::string scan_time;
  std::string relation_errors;
  std::vector<std::string> notes;  // what could not be drawn, and why
};

ReportPictures DrawPictures(const ReportInput& input);

// The page, with every picture (the runs' map.png and `pictures`) embedded as a data: URI.
std::string ReportHtml(const ReportInput& input, const ReportPictures& pictures);

struct WrittenReport {
  std::filesystem::path html;
  std::vector<std::filesystem::path> pictures;
};

// Writes the page to `html` and, for use elsewhere, its pictures beside it as trajectories.svg,
// scan_time.svg and relation_errors.svg. Each file is written atomically; throws
// std::runtime_error naming the file that could not be written.
WrittenReport WriteReport(const std::filesystem::path& html, const ReportInput& input);

}  // namespace dgmap::report
