// `dgmap eval TRAJECTORY RELATIONS`: the relations metric of Kümmerle et al. (2009) on a trajectory
// file, as Freiburg's metricEvaluator computes it (convention: src/eval/README-eval.md).

#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include "apps/command.h"
#include "eval/map_image.h"
#include "eval/metric.h"
#include "eval/report_files.h"
#include "eval/trajectory_io.h"

namespace dgmap::apps {
namespace {

struct EvalArguments {
  std::string trajectory;
  std::string relations;
  std::string odometry;
  bool json = false;
  std::string per_relation;
  std::string plot;
  std::string overview;
  std::string map;
  eval::EvaluateOptions options;
  eval::OverviewOptions overview_options;
};

void PrintTable(const eval::Report& report, const eval::EvaluateOptions& options) {
  const std::size_t within =
      2 * report.used - report.endpoints_from_odometry - report.endpoints_beyond_tolerance;
  std::printf("relations %zu   used %zu   unmatched %zu\n", report.relations, report.used,
              report.unmatched);
  std::printf(
      "pose lookup: %zu stamps within %.3g s, %zu by odometry, %zu nearest beyond %.3g s\n\n",
      within, options.stamp_tolerance, report.endpoints_from_odometry,
      report.endpoints_beyond_tolerance, options.stamp_tolerance);
  std::printf("%-16s %12s %12s %12s %12s\n", "", "mean", "std", "min", "max");
  const auto row = [](const char* name, const eval::ErrorStatistics& statistics) {
    std::printf("%-16s %12.6f %12.6f %12.6f %12.6f\n", name, statistics.mean, statistics.std,
                statistics.min, statistics.max);
  };
  row("trans abs [m]", report.translational_abs);
  row("trans sq [m^2]", report.translational_sq);
  row("rot abs [deg]", report.rotational_abs_deg);
  row("rot sq [deg^2]", report.rotational_sq_deg2);
}

// Nothing is dropped silently: every pose taken from afar and every unmatched relation is said.
void PrintWarnings(const eval::Report& report, const EvalArguments& arguments,
                   std::size_t trajectory_poses) {
  if (trajectory_poses == 0) {
    std::fprintf(stderr, "dgmap eval: warning: %s holds no poses\n", arguments.trajectory.c_str());
  }
  if (report.endpoints_beyond_tolerance > 0) {
    std::fprintf(stderr,
                 "dgmap eval: warning: %zu relation stamps have no trajectory pose within %.3g s "
                 "and no odometry; the nearest pose was used (largest gap %.3f s)%s\n",
                 report.endpoints_beyond_tolerance, arguments.options.stamp_tolerance,
                 report.largest_gap_beyond_tolerance,
                 arguments.odometry.empty() ? "; --odometry LOG bridges them" : "");
  }
  if (report.unmatched > 0) {
    std::fprintf(stderr,
                 "dgmap eval: warning: %zu of %zu relations unmatched: a stamp lies more than "
                 "%.3g s outside the trajectory%s\n",
                 report.unmatched, report.relations, arguments.options.span_margin,
                 arguments.options.odometry_beyond_span ? " and the odometry" : "");
  }
}

void RunEval(const EvalArguments& arguments) {
  const auto trajectory = eval::ReadTrajectory(arguments.trajectory);
  const auto relations = eval::ReadRelations(arguments.relations);
  std::vector<io::OdometrySample> odometry;
  if (!arguments.odometry.empty()) odometry = eval::ReadOdometry(arguments.odometry);
  // Read the map before printing, so that a bad map fails before any output claims success.
  std::optional<eval::MapImage> map;
  if (!arguments.map.empty()) map = eval::ReadMapYaml(arguments.map);

  const eval::Report report = eval::Evaluate(trajectory, relations, arguments.options, odometry);
  PrintWarnings(report, arguments, trajectory.size());
  if (arguments.json) {
    std::printf("%s\n", eval::ToJson(report).dump(2).c_str());
  } else {
    PrintTable(report, arguments.options);
  }
  std::fflush(stdout);

  if (!arguments.per_relation.empty()) eval::WritePerRelation(arguments.per_relation, report);
  if (!arguments.plot.empty()) {
    const eval::ErrorPlotSeries series[] = {{"", &report}};
    eval::WriteErrorPlotSvg(arguments.plot, series);
  }
  if (!arguments.overview.empty()) {
    eval::WriteOverviewSvg(arguments.overview, trajectory, report, map ? &*map : nullptr,
                           arguments.overview_options);
  }
}

void Setup(CLI::App& program) {
  auto arguments = std::make_shared<EvalArguments>();
  auto* eval = program.add_subcommand(
      "eval", "Relations metric (Kuemmerle et al. 2009) of a trajectory against ground truth");
  eval->add_option("TRAJECTORY", arguments->trajectory,
                   "TUM trajectory or corrected CARMEN log (.clf, .gz)")
      ->required()
      ->check(CLI::ExistingFile);
  eval->add_option("RELATIONS", arguments->relations, "relations file: t1 t2 x y z roll pitch yaw")
      ->required()
      ->check(CLI::ExistingFile);
  eval->add_option("--odometry", arguments->odometry,
                   "CARMEN log whose odometry bridges stamps between trajectory poses")
      ->check(CLI::ExistingFile);
  eval->add_flag("--json", arguments->json, "print one JSON object instead of the table");
  eval->add_option("--per-relation", arguments->per_relation,
                   "write t1 t2 dx dy dtheta trans_err rot_err_deg per relation");
  eval->add_option("--plot", arguments->plot, "write the translational error per relation (SVG)");
  auto* overview = eval->add_option("--overview", arguments->overview,
                                    "write the trajectory and the worst relations (SVG)");
  eval->add_option("--map", arguments->map, "map_server YAML of the map to draw under --overview")
      ->check(CLI::ExistingFile)
      ->needs(overview);
  eval->add_option("--marked", arguments->overview_options.marked_relations,
                   "relations with the largest error to mark in --overview")
      ->capture_default_str();
  eval->add_option("--stamp-tolerance", arguments->options.stamp_tolerance,
                   "seconds within which the nearest trajectory pose is taken as is")
      ->capture_default_str();
  eval->add_option("--span-margin", arguments->options.span_margin,
                   "seconds outside the trajectory beyond which a stamp is unmatched")
      ->capture_default_str();
  eval->add_flag("--odometry-beyond-span", arguments->options.odometry_beyond_span,
                 "let --odometry also reach stamps outside the trajectory's span");
  eval->callback([arguments] { RunEval(*arguments); });
}

const CommandRegistration registration{"eval", Setup};

}  // namespace
}  // namespace dgmap::apps
