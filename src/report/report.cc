#include "report/report.h"

#include <fmt/format.h>

#include <algorithm>
#include <functional>
#include <initializer_list>
#include <iterator>
#include <optional>
#include <span>
#include <string_view>

#include "eval/map_image.h"
#include "eval/report_files.h"
#include "io/atomic_file.h"
#include "report/pictures.h"

namespace dgmap::report {
namespace {

constexpr const char* kNone = "–";

// The value at a path of keys, or null when any key is missing.
const nlohmann::json* Find(const nlohmann::json& json, std::initializer_list<const char*> keys) {
  const nlohmann::json* node = &json;
  for (const char* key : keys) {
    if (!node->is_object()) return nullptr;
    const auto found = node->find(key);
    if (found == node->end() || found->is_null()) return nullptr;
    node = &*found;
  }
  return node;
}

std::optional<double> Number(const nlohmann::json& json, std::initializer_list<const char*> keys) {
  const nlohmann::json* value = Find(json, keys);
  if (value == nullptr || !value->is_number()) return std::nullopt;
  return value->get<double>();
}

std::string Text(const nlohmann::json& json, std::initializer_list<const char*> keys) {
  const nlohmann::json* value = Find(json, keys);
  if (value == nullptr) return kNone;
  return value->is_string() ? value->get<std::string>() : value->dump();
}

std::string Format(std::optional<double> value, std::string_view format) {
  if (!value) return kNone;
  return fmt::format(fmt::runtime(format), *value);
}

// "mean ± std" of one of eval::ToJson's statistics.
std::string MeanStd(const nlohmann::json& evaluation, const char* key) {
  const auto mean = Number(evaluation, {key, "mean"});
  const auto std = Number(evaluation, {key, "std"});
  if (!mean || !std) return kNone;
  return fmt::format("{:.4g} ± {:.4g}", *mean, *std);
}

std::optional<double> Median(std::vector<double> values) {
  if (values.empty()) return std::nullopt;
  const auto middle = values.begin() + values.size() / 2;
  std::nth_element(values.begin(), middle, values.end());
  return *middle;
}

std::string DataUri(std::string_view type, std::span<const std::uint8_t> bytes) {
  return fmt::format("data:{};base64,{}", type, eval::Base64(bytes));
}

std::string SvgDataUri(std::string_view svg) {
  const auto* bytes = reinterpret_cast<const std::uint8_t*>(svg.data());
  return DataUri("image/svg+xml", {bytes, svg.size()});
}

// The ground truth in the map frame of `run`, if they share stamps.
std::optional<Alignment> AlignGroundTruth(const ReportInput& input, const RunOutput& run) {
  if (input.ground_truth.empty()) return std::nullopt;
  return AlignTrajectory(input.ground_truth, run.trajectory,
                         eval::EvaluateOptions{}.stamp_tolerance);
}

struct TableRow {
  std::string name;
  std::function<std::string(const RunOutput& run)> value;
};

// The lambdas hold pointers, not references: they outlive this function's frame.
std::vector<TableRow> SummaryRows(const ReportInput& input) {
  const ReportInput* report = &input;
  const RunOutput* base = &input.runs.front();
  std::vector<TableRow> rows;
  const auto stat_text = [&rows](std::string name, const char* key) {
    rows.push_back(
        {std::move(name), [key](const RunOutput& run) { return Text(run.stats, {key}); }});
  };
  rows.push_back({"run directory", [](const RunOutput& run) { return run.directory.string(); }});
  stat_text("input", "input");
  stat_text("mode", "mode");
  stat_text("particles", "particles");
  stat_text("seed", "seed");
  rows.push_back({"scans read / processed", [](const RunOutput& run) {
                    return Text(run.stats, {"scans_read"}) + " / " +
                           Text(run.stats, {"scans_processed"});
                  }});
  rows.push_back({"SLAM time [s]", [](const RunOutput& run) {
                    return Format(Number(run.stats, {"time", "slam_seconds"}), "{:.2f}");
                  }});
  rows.push_back({"ms per processed scan (median)", [](const RunOutput& run) {
                    const std::string mean =
                        Format(Number(run.stats, {"time", "ms_per_processed_scan"}), "{:.1f}");
                    const auto median = Median(run.processed_scan_ms);
                    return median ? fmt::format("{} ({:.1f})", mean, *median) : mean;
                  }});
  const bool any_realtime =
      std::any_of(input.runs.begin(), input.runs.end(),
                  [](const RunOutput& run) { return Find(run.stats, {"realtime"}) != nullptr; });
  if (any_realtime) {
    rows.push_back({"real time: rate, queue", [](const RunOutput& run) {
                      if (Find(run.stats, {"realtime"}) == nullptr) return std::string("offline");
                      return Format(Number(run.stats, {"realtime", "rate"}), "{:g}×") + ", " +
                             Text(run.stats, {"realtime", "queue_capacity"}) + " scans";
                    }});
    rows.push_back({"real time: scans dropped (updates delayed)", [](const RunOutput& run) {
                      if (Find(run.stats, {"realtime"}) == nullptr) return std::string(kNone);
                      return Text(run.stats, {"realtime", "scans_dropped"}) + " (" +
                             Text(run.stats, {"realtime", "updates_delayed"}) + ")";
                    }});
    rows.push_back(
        {"real time: arrival to done, median / max [ms]", [](const RunOutput& run) {
           const nlohmann::json* latency = Find(run.stats, {"realtime", "arrival_to_done_ms"});
           if (latency == nullptr || !latency->is_array() || latency->empty())
             return std::string(kNone);
           std::vector<double> values;
           for (const auto& value : *latency)
             if (value.is_number()) values.push_back(value.get<double>());
           if (values.empty()) return std::string(kNone);
           const double largest = *std::max_element(values.begin(), values.end());
           return fmt::format("{:.0f} / {:.0f}", *Median(values), largest);
         }});
  }
  rows.push_back({"peak memory [MB]", [](const RunOutput& run) {
                    return Format(Number(run.stats, {"peak_memory_mb"}), "{:.1f}");
                  }});
  if (input.runs.size() > 1) {
    rows.push_back({"speedup vs " + base->label, [base](const RunOutput& run) {
                      const auto base_seconds = Number(base->stats, {"time", "slam_seconds"});
                      const auto seconds = Number(run.stats, {"time", "slam_seconds"});
                      if (!base_seconds || !seconds || *seconds <= 0.0) return std::string(kNone);
                      return fmt::format("{:.2f}×", *base_seconds / *seconds);
                    }});
  }
  rows.push_back({"relations used / given", [](const RunOutput& run) {
                    if (run.evaluation.is_null()) return std::string(kNone);
                    return Text(run.evaluation, {"used"}) + " / " +
                           Text(run.evaluation, {"relations"});
                  }});
  const auto error_row = [&rows](std::string name, const char* key) {
    rows.push_back(
        {std::move(name), [key](const RunOutput& run) { return MeanStd(run.evaluation, key); }});
  };
  error_row("translational error, abs [m]", "trans_abs");
  error_row("translational error, squared [m²]", "trans_sq");
  error_row("rotational error, abs [deg]", "rot_abs_deg");
  error_row("rotational error, squared [deg²]", "rot_sq_deg2");
  rows.push_back({"relations file", [](const RunOutput& run) {
                    if (!run.relations_file.empty()) return run.relations_file.string();
                    return Text(run.evaluation, {"relations_file"});
                  }});
  if (!input.ground_truth.empty()) {
    rows.push_back({"position RMSE vs ground truth, aligned [m]", [report](const RunOutput& run) {
                      const auto alignment = AlignGroundTruth(*report, run);
                      return alignment ? fmt::format("{:.4g}", alignment->rmse)
                                       : std::string(kNone);
                    }});
  }
  const bool any_interrupted =
      std::any_of(input.runs.begin(), input.runs.end(), [](const RunOutput& run) {
        const nlohmann::json* interrupted = Find(run.stats, {"interrupted"});
        return interrupted != nullptr && interrupted->is_boolean() && interrupted->get<bool>();
      });
  if (any_interrupted) {
    stat_text("interrupted (outputs hold the scans processed so far)", "interrupted");
  }
  stat_text("dgmap version", "version");
  return rows;
}

void WriteTable(const ReportInput& input, fmt::memory_buffer& html) {
  if (input.runs.empty()) return;
  auto out = std::back_inserter(html);
  fmt::format_to(out, "<table class=\"summary\">\n<thead><tr><th></th>");
  for (std::size_t i = 0; i < input.runs.size(); ++i) {
    fmt::format_to(out, "<th><span class=\"swatch\" style=\"background:{}\"></span>{}</th>",
                   RunColor(i), eval::EscapeXml(input.runs[i].label));
  }
  fmt::format_to(out, "</tr></thead>\n<tbody>\n");
  for (const TableRow& row : SummaryRows(input)) {
    fmt::format_to(out, "<tr><th>{}</th>", eval::EscapeXml(row.name));
    for (std::size_t i = 0; i < input.runs.size(); ++i) {
      fmt::format_to(out, "<td>{}</td>", eval::EscapeXml(row.value(input.runs[i])));
    }
    fmt::format_to(out, "</tr>\n");
  }
  fmt::format_to(out, "</tbody>\n</table>\n");
}

void WriteFigure(std::string_view css_class, std::string_view uri, std::string_view caption,
                 fmt::memory_buffer& html) {
  fmt::format_to(std::back_inserter(html),
                 "<figure class=\"{0}\"><img class=\"{0}\" src=\"{1}\" alt=\"{2}\">"
                 "<figcaption>{2}</figcaption></figure>\n",
                 css_class, uri, eval::EscapeXml(caption));
}

constexpr std::string_view kStyle = R"(
body { font-family: sans-serif; margin: 16px auto; max-width: 1180px; color: #222; }
h1 { font-size: 22px; margin: 0 0 10px; }
h2 { font-size: 17px; margin: 22px 0 8px; }
p.note { background: #fff4d6; border-left: 4px solid #e0a800; padding: 4px 8px; margin: 4px 0; }
table.summary { border-collapse: collapse; font-size: 13px; }
table.summary th, table.summary td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; }
table.summary thead th { background: #f0f0f0; }
table.summary tbody th { font-weight: normal; color: #555; }
span.swatch { display: inline-block; width: 10px; height: 10px; margin-right: 6px; }
.pictures { display: flex; flex-wrap: wrap; gap: 16px; margin-top: 16px; }
figure { margin: 0; flex: 0 1 575px; }
figure img { width: 100%; height: auto; border: 1px solid #ccc; }
figure.plot { flex-basis: 100%; }
figcaption { font-size: 12px; color: #555; margin-top: 4px; }
)";

}  // namespace

ReportPictures DrawPictures(const ReportInput& input) {
  ReportPictures pictures;
  if (input.runs.empty()) return pictures;
  const RunOutput& first = input.runs.front();

  // 1. The trajectories over the first run's map: the ground truth moved into its map frame.
  // The ground truth goes last, dashed, so that it shows where it lies on an estimate.
  std::vector<TrajectorySeries> trajectories;
  for (std::size_t i = 0; i < input.runs.size(); ++i) {
    trajectories.push_back({input.runs[i].label, RunColor(i), input.runs[i].trajectory, false});
  }
  std::vector<io::StampedPose> ground_truth_in_map;
  if (!input.ground_truth.empty()) {
    if (const auto alignment = AlignGroundTruth(input, first)) {
      ground_truth_in_map = Transformed(input.ground_truth, alignment->transform);
      trajectories.push_back({"ground truth", kGroundTruthColor, ground_truth_in_map, true});
    } else {
      pictures.notes.push_back("the ground truth " + input.ground_truth_file.string() +
                               " shares no stamps with " + first.label + ": not drawn");
    }
  }
  pictures.trajectories = TrajectoryOverlaySvg(first.map, trajectories);

  // 2. Processing time per processed scan.
  std::vector<ScanTimeSeries> times;
  for (std::size_t i = 0; i < input.runs.size(); ++i) {
    times.push_back({input.runs[i].label, RunColor(i), input.runs[i].processed_scan_ms});
  }
  pictures.scan_time = ScanTimeSvg(times);

  // 3. Error per relation, eval's plot, one series per run that has relation errors.
  std::vector<eval::ErrorPlotSeries> errors;
  for (const RunOutput& run : input.runs) {
    if (run.relation_errors) errors.push_back({run.label, &*run.relation_errors});
  }
  if (!errors.empty()) pictures.relation_errors = eval::ErrorPlotSvg(errors);
  return pictures;
}

std::string ReportHtml(const ReportInput& input, const ReportPictures& pictures) {
  std::string title = "dgmap report";
  for (std::size_t i = 0; i < input.runs.size(); ++i) {
    title += (i == 0 ? ": " : " vs ") + input.runs[i].label;
  }
  fmt::memory_buffer html;
  auto out = std::back_inserter(html);
  fmt::format_to(out,
                 "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
                 "<title>{0}</title>\n<style>{1}</style>\n</head>\n<body>\n<h1>{0}</h1>\n",
                 eval::EscapeXml(title), kStyle);

  std::vector<std::string> notes = input.notes;
  for (const RunOutput& run : input.runs) {
    for (const std::string& note : run.notes) notes.push_back(run.label + ": " + note);
  }
  notes.insert(notes.end(), pictures.notes.begin(), pictures.notes.end());
  for (const std::string& note : notes) {
    fmt::format_to(out, "<p class=\"note\">{}</p>\n", eval::EscapeXml(note));
  }

  WriteTable(input, html);

  // The maps right below the table, so that a first screen shows table and map together.
  fmt::format_to(out, "<div class=\"pictures\">\n");
  if (!input.runs.empty()) {
    const RunOutput& first = input.runs.front();
    WriteFigure("map", DataUri("image/png", first.map_png), "map.png of " + first.label, html);
    std::string caption = "Trajectories in the map frame of " + first.label;
    if (!input.ground_truth.empty()) {
      caption += "; the ground truth (" + input.ground_truth_file.string() +
                 ", dashed) is placed by the least-squares rigid alignment of its positions to " +
                 first.label + "'s at equal stamps";
    }
    WriteFigure("trajectories", SvgDataUri(pictures.trajectories), caption, html);
    for (std::size_t i = 1; i < input.runs.size(); ++i) {
      const RunOutput& run = input.runs[i];
      WriteFigure("map", DataUri("image/png", run.map_png), "map.png of " + run.label, html);
    }
  }
  WriteFigure("plot", SvgDataUri(pictures.scan_time),
              "Processing time of every processed scan; dashed: their mean (the table's ms per "
              "processed scan also counts the time spent on the scans not processed)",
              html);
  if (!pictures.relation_errors.empty()) {
    WriteFigure("plot", SvgDataUri(pictures.relation_errors),
                "Translational error of every relation (log axis), in the relations file's order",
                html);
  }
  fmt::format_to(out, "</div>\n</body>\n</html>\n");
  return fmt::to_string(html);
}

WrittenReport WriteReport(const std::filesystem::path& html, const ReportInput& input) {
  const ReportPictures pictures = DrawPictures(input);
  const std::filesystem::path directory = html.parent_path();
  if (!directory.empty()) std::filesystem::create_directories(directory);
  WrittenReport written;
  const auto write = [](const std::filesystem::path& path, std::string_view text) {
    io::AtomicFile file(path);
    file.Write(text);
    file.Commit();
  };
  // The page last: once it exists, everything it describes does too.
  const std::pair<const char*, const std::string*> files[] = {
      {"trajectories.svg", &pictures.trajectories},
      {"scan_time.svg", &pictures.scan_time},
      {"relation_errors.svg", &pictures.relation_errors}};
  for (const auto& [name, svg] : files) {
    if (svg->empty()) continue;
    written.pictures.push_back(directory / name);
    write(written.pictures.back(), *svg);
  }
  write(html, ReportHtml(input, pictures));
  written.html = html;
  return written;
}

}  // namespace dgmap::report
