// The report on a small synthetic run directory whose numbers are known: a square drive in a
// world frame, its estimate in a rotated map frame with one pose off by 0.1 m.

#include "report/report.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <numbers>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/test_files.h"
#include "eval/trajectory_io.h"
#include "report/pictures.h"
#include "report/run_data.h"

namespace dgmap::report {
namespace {

using eval::testing::ReadText;
using eval::testing::ScratchDirectory;

// Where the estimate's map frame lies in the world: the ground truth is placed back by it.
const geometry::Pose2 kMapInWorld{20.0, 7.0, std::numbers::pi / 2.0};
constexpr std::size_t kPoses = 21;

std::vector<io::StampedPose> GroundTruth() {
  // A 2 × 2 m square in the map frame, 0.4 m a pose, expressed in the world frame.
  std::vector<io::StampedPose> truth;
  for (std::size_t i = 0; i < kPoses; ++i) {
    const double s = 0.4 * double(i % 20);
    geometry::Pose2 in_map;
    if (s < 2.0) {
      in_map = {s, 0.0, 0.0};
    } else if (s < 4.0) {
      in_map = {2.0, s - 2.0, std::numbers::pi / 2.0};
    } else if (s < 6.0) {
      in_map = {6.0 - s, 2.0, -std::numbers::pi};
    } else {
      in_map = {0.0, 8.0 - s, -std::numbers::pi / 2.0};
    }
    truth.push_back({100.0 + double(i), geometry::Compose(kMapInWorld, in_map)});
  }
  return truth;
}

std::string Base64Decode(std::string_view text) {
  const std::string alphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string bytes;
  unsigned int bits = 0;
  int count = 0;
  for (const char c : text) {
    if (c == '=') break;
    const auto value = alphabet.find(c);
    if (value == std::string::npos) ADD_FAILURE() << "not base64: " << c;
    bits = (bits << 6) | static_cast<unsigned int>(value);
    count += 6;
    if (count >= 8) {
      count -= 8;
      bytes += static_cast<char>((bits >> count) & 0xFF);
    }
  }
  return bytes;
}

// Every src="…" of the page: decoded data: URIs, or the text of the file it names.
std::vector<std::string> Pictures(const std::string& html, const std::filesystem::path& directory) {
  std::vector<std::string> pictures;
  for (auto at = html.find("src=\""); at != std::string::npos; at = html.find("src=\"", at + 1)) {
    const auto begin = at + 5;
    const std::string source = html.substr(begin, html.find('"', begin) - begin);
    if (source.rfind("data:", 0) == 0) {
      const auto comma = source.find(',');
      EXPECT_NE(source.find(";base64"), std::string::npos) << source.substr(0, 40);
      pictures.push_back(Base64Decode(std::string_view(source).substr(comma + 1)));
    } else {
      EXPECT_TRUE(std::filesystem::exists(directory / source)) << source;
      pictures.push_back(ReadText(directory / source));
    }
  }
  return pictures;
}

bool IsPng(const std::string& bytes) { return bytes.rfind("\x89PNG\r\n\x1a\n", 0) == 0; }
bool IsSvg(const std::string& text) { return text.find("<svg") != std::string::npos; }

std::size_t Count(const std::string& text, const std::string& what) {
  std::size_t count = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++count;
  return count;
}

class ReportTest : public ::testing::Test {
 protected:
  // sim/ground_truth.tum, sim/relations and the run sim/run, laid out as a simulated run is.
  void SetUp() override {
    std::filesystem::create_directories(run_);
    const std::vector<io::StampedPose> truth = GroundTruth();
    eval::WriteTum(scratch_.File("sim/ground_truth.tum"), truth);
    {
      std::ofstream relations(relations_);
      for (std::size_t i = 0; i + 1 < truth.size(); ++i) {
        const geometry::Pose2 motion = geometry::Relative(truth[i].pose, truth[i + 1].pose);
        relations << truth[i].stamp << ' ' << truth[i + 1].stamp << ' ' << motion.x << ' '
                  << motion.y << " 0 0 0 " << motion.theta << '\n';
      }
    }
    // The estimate: the truth in the map frame, pose 10 pushed 0.1 m along x, so that the two
    // relations touching it are off by 0.1 m and the mean of 20 is 0.01 m.
    std::vector<io::StampedPose> estimate = Transformed(truth, geometry::Inverse(kMapInWorld));
    estimate[10].pose.x += 0.1;
    eval::WriteTum(run_ / "trajectory.tum", estimate);
    {
      std::ofstream corrected(run_ / "corrected.clf");
      for (const io::StampedPose& pose : estimate) {
        corrected << "ODOM " << pose.pose.x << ' ' << pose.pose.y << ' ' << pose.pose.theta
                  << " 0 0 0 " << pose.stamp << " test " << pose.stamp << '\n';
      }
    }
    WriteMap(run_);
    nlohmann::json stats = {{"version", "test-version"},
                            {"input", "synthetic.clf"},
                            {"mode", "classical"},
                            {"particles", 30},
                            {"seed", 7},
                            {"scans_read", 210},
                            {"scans_processed", 21},
                            {"interrupted", false},
                            {"time", {{"slam_seconds", 1.5}, {"ms_per_processed_scan", 71.43}}},
                            {"peak_memory_mb", 42.5},
                            {"evaluation", {{"relations_file", relations_.string()}}}};
    for (std::size_t i = 0; i < kPoses; ++i) stats["processed_scan_ms"].push_back(60.0 + i);
    WriteStats(run_, stats);
  }

  static void WriteStats(const std::filesystem::path& run, const nlohmann::json& stats) {
    std::ofstream(run / "stats.json") << stats.dump(2);
  }

  // A 30 × 30 cell map at 0.1 m from (−0.5, −0.5): unknown around, free inside, a wall ring.
  static void WriteMap(const std::filesystem::path& run) {
    std::ofstream(run / "map.yaml") << "image: map.pgm\nresolution: 0.1\n"
                                       "origin: [-0.5, -0.5, 0.0]\nnegate: 0\n";
    std::ofstream pgm(run / "map.pgm", std::ios::binary);
    pgm << "P5\n30 30\n255\n";
    for (int row = 0; row < 30; ++row) {
      for (int column = 0; column < 30; ++column) {
        const bool outside = row < 2 || row > 27 || column < 2 || column > 27;
        const bool wall = row == 2 || row == 27 || column == 2 || column == 27;
        pgm.put(static_cast<char>(outside ? 205 : wall ? 0 : 254));
      }
    }
  }

  ScratchDirectory scratch_;
  std::filesystem::path run_ = scratch_.File("sim/run");
  std::filesystem::path relations_ = scratch_.File("sim/relations");
};

TEST_F(ReportTest, LoadRunEvaluatesEveryRelation) {
  const RunOutput run = LoadRun(run_);
  EXPECT_EQ(run.label, "run");
  ASSERT_TRUE(run.relation_errors.has_value());
  EXPECT_EQ(run.relation_errors->used, 20u);
  EXPECT_NEAR(run.relation_errors->translational_abs.mean, 0.01, 1e-6);
  EXPECT_NEAR(run.relation_errors->translational_abs.std, 0.03, 1e-6);
  EXPECT_EQ(run.processed_scan_ms.size(), kPoses);
  EXPECT_EQ(run.map.width, 30);
  EXPECT_TRUE(run.notes.empty()) << run.notes.front();
}

TEST_F(ReportTest, HtmlHoldsTheTableValues) {
  ReportInput input;
  input.runs.push_back(LoadRun(run_));
  const std::string html = ReportHtml(input, DrawPictures(input));
  for (const char* value : {"synthetic.clf", "classical", "<td>30</td>", "<td>7</td>", "210 / 21",
                            "<td>1.50</td>", "71.4 (70.0)", "<td>42.5</td>", "<td>20 / 20</td>",
                            "<td>0.01 ± 0.03</td>", "test-version"}) {
    EXPECT_NE(html.find(value), std::string::npos) << value;
  }
  // One run: no speedup, no ground truth row.
  EXPECT_EQ(html.find("speedup"), std::string::npos);
  EXPECT_EQ(html.find("RMSE"), std::string::npos);
}

TEST_F(ReportTest, WrittenReportReferencesPicturesThatExist) {
  ReportInput input;
  input.runs.push_back(LoadRun(run_));
  input.ground_truth = eval::ReadTrajectory(scratch_.File("sim/ground_truth.tum"));
  input.ground_truth_file = scratch_.File("sim/ground_truth.tum");
  const WrittenReport written = WriteReport(run_ / "report.html", input);

  const std::string html = ReadText(written.html);
  const std::vector<std::string> pictures = Pictures(html, run_);
  // map.png, the trajectories, the time per scan, the error per relation.
  ASSERT_EQ(pictures.size(), 4u);
  EXPECT_TRUE(IsPng(pictures[0]));
  for (std::size_t i = 1; i < pictures.size(); ++i) EXPECT_TRUE(IsSvg(pictures[i])) << i;
  const std::string& trajectories = pictures[1];
  EXPECT_NE(trajectories.find("<image class=\"map\""), std::string::npos);
  EXPECT_NE(trajectories.find("xlink:href=\"data:image/png;base64,"), std::string::npos);
  EXPECT_EQ(Count(trajectories, "class=\"trajectory\""), 2u);  // the run and the ground truth
  EXPECT_NE(trajectories.find("data-label=\"ground truth\""), std::string::npos);
  EXPECT_EQ(Count(pictures[3], "class=\"relation\""), 20u);

  // The ground truth lies on the estimate but for the one moved pose.
  EXPECT_NE(html.find("RMSE"), std::string::npos);
  for (const auto& file : written.pictures) {
    EXPECT_TRUE(std::filesystem::file_size(file) > 0) << file;
  }
  EXPECT_EQ(written.pictures.size(), 3u);
}

TEST_F(ReportTest, ComparedRunsBecomeColumnsAndSeries) {
  const std::filesystem::path other = scratch_.File("sim/faster");
  std::filesystem::copy(run_, other);
  nlohmann::json stats = nlohmann::json::parse(std::ifstream(other / "stats.json"));
  stats["time"]["slam_seconds"] = 0.75;
  stats["mode"] = "stateful";
  WriteStats(other, stats);

  ReportInput input;
  input.runs.push_back(LoadRun(run_));
  input.runs.push_back(LoadRun(other));
  const ReportPictures pictures = DrawPictures(input);
  const std::string html = ReportHtml(input, pictures);
  EXPECT_NE(html.find("<title>dgmap report: run vs faster</title>"), std::string::npos);
  EXPECT_NE(html.find("speedup vs run</th><td>1.00×</td><td>2.00×</td>"), std::string::npos);
  EXPECT_NE(html.find("<td>classical</td><td>stateful</td>"), std::string::npos);
  EXPECT_EQ(Count(pictures.scan_time, "class=\"scan-time\""), 2u);
  EXPECT_EQ(Count(pictures.relation_errors, "class=\"series\""), 2u);
  EXPECT_EQ(Count(pictures.trajectories, "class=\"trajectory\""), 2u);
  // Both maps are shown.
  EXPECT_EQ(Count(html, "<img class=\"map\""), 2u);
}

// A real-time replay says in the report that its result depends on timing, with its drops and
// latencies beside an offline run's.
TEST_F(ReportTest, ARealTimeRunSaysItsResultDependsOnTiming) {
  const std::filesystem::path realtime = scratch_.File("sim/realtime");
  std::filesystem::copy(run_, realtime);
  nlohmann::json stats = nlohmann::json::parse(std::ifstream(realtime / "stats.json"));
  stats["timing_dependent"] = true;
  stats["realtime"] = {{"notice", "real-time replay: this result depends on timing"},
                       {"rate", 8.0},
                       {"queue_capacity", 100},
                       {"scans_dropped", 57},
                       {"updates_delayed", 9},
                       {"arrival_to_done_ms", {40.0, 250.0, 90.0}}};
  WriteStats(realtime, stats);
  ReportInput input;
  input.runs.push_back(LoadRun(run_));
  input.runs.push_back(LoadRun(realtime));
  const std::string html = ReportHtml(input, DrawPictures(input));
  EXPECT_NE(html.find("realtime: real-time replay: this result depends on timing"),
            std::string::npos);
  for (const char* value : {"<td>offline</td><td>8×, 100 scans</td>", "<td>–</td><td>57 (9)</td>",
                            "<td>–</td><td>90 / 250</td>"})
    EXPECT_NE(html.find(value), std::string::npos) << value;
}

TEST_F(ReportTest, MissingRelationsFileLeavesANoteAndTheRunsOwnNumbers) {
  nlohmann::json stats = nlohmann::json::parse(std::ifstream(run_ / "stats.json"));
  stats["evaluation"] = {{"relations_file", "nowhere/relations"},
                         {"relations", 5},
                         {"used", 4},
                         {"trans_abs", {{"mean", 0.125}, {"std", 0.5}}}};
  WriteStats(run_, stats);
  ReportInput input;
  input.runs.push_back(LoadRun(run_));
  EXPECT_FALSE(input.runs[0].relation_errors.has_value());
  const ReportPictures pictures = DrawPictures(input);
  EXPECT_TRUE(pictures.relation_errors.empty());
  const std::string html = ReportHtml(input, pictures);
  EXPECT_NE(html.find("nowhere/relations (recorded in stats.json) not found"), std::string::npos);
  EXPECT_NE(html.find("<td>4 / 5</td>"), std::string::npos);
  EXPECT_NE(html.find("<td>0.125 ± 0.5</td>"), std::string::npos);
  EXPECT_EQ(Count(html, "<img "), 3u);  // map, trajectories, time per scan
}

TEST_F(ReportTest, WithoutCorrectedLogTheNoteSaysSo) {
  std::filesystem::remove(run_ / "corrected.clf");
  const RunOutput run = LoadRun(run_);
  ASSERT_EQ(run.notes.size(), 1u);
  EXPECT_NE(run.notes[0].find("corrected.clf not found"), std::string::npos);
}

TEST_F(ReportTest, MissingStatsIsAnErrorNamingTheFile) {
  std::filesystem::remove(run_ / "stats.json");
  try {
    LoadRun(run_);
    FAIL() << "expected an error";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find((run_ / "stats.json").string()), std::string::npos)
        << error.what();
  }
}

TEST_F(ReportTest, MalformedStatsIsAnErrorNamingTheFile) {
  std::ofstream(run_ / "stats.json") << "{\"particles\": 30,";
  EXPECT_THROW(LoadRun(run_), io::InputError);
}

TEST(AlignTrajectoryTest, RecoversTheRigidMotionBetweenFrames) {
  const std::vector<io::StampedPose> truth = GroundTruth();
  const std::vector<io::StampedPose> estimate = Transformed(truth, geometry::Inverse(kMapInWorld));
  const auto alignment = AlignTrajectory(truth, estimate, 0.01);
  ASSERT_TRUE(alignment.has_value());
  const geometry::Pose2 expected = geometry::Inverse(kMapInWorld);
  EXPECT_NEAR(alignment->transform.x, expected.x, 1e-9);
  EXPECT_NEAR(alignment->transform.y, expected.y, 1e-9);
  EXPECT_NEAR(alignment->transform.theta, expected.theta, 1e-9);
  EXPECT_EQ(alignment->pairs, kPoses);
  EXPECT_NEAR(alignment->rmse, 0.0, 1e-9);
}

TEST(AlignTrajectoryTest, NeedsTwoPosesWithEqualStamps) {
  const std::vector<io::StampedPose> truth = GroundTruth();
  std::vector<io::StampedPose> shifted = truth;
  for (io::StampedPose& pose : shifted) pose.stamp += 0.5;
  EXPECT_FALSE(AlignTrajectory(truth, shifted, 0.1).has_value());
  EXPECT_FALSE(AlignTrajectory(std::span(truth).first(1), truth, 0.1).has_value());
}

TEST(TrajectoryOverlayTest, WidensForPosesOutsideTheMap) {
  eval::MapImage map;
  map.width = 100;
  map.height = 50;
  map.resolution = 0.1;
  const std::vector<io::StampedPose> poses = {{0.0, {-5.0, 1.0, 0.0}}, {1.0, {2.0, 1.0, 0.0}}};
  const TrajectorySeries series[] = {{"outside", "#000000", poses, false}};
  const std::string svg = TrajectoryOverlaySvg(map, series);
  // x = −5 m is 50 pixels left of the map, plus a margin.
  EXPECT_NE(svg.find("viewBox=\"-53.00 0.00 153.00 50.00\""), std::string::npos) << svg;
}

TEST(ScanTimeTest, OneCurveAndOneMeanPerSeries) {
  const std::vector<double> fast = {1.0, 2.0, 3.0}, slow = {10.0, 20.0};
  const ScanTimeSeries series[] = {{"fast", "#111111", fast}, {"slow", "#222222", slow}};
  const std::string svg = ScanTimeSvg(series);
  EXPECT_EQ(Count(svg, "class=\"scan-time\""), 2u);
  EXPECT_EQ(Count(svg, "class=\"mean\""), 2u);
  EXPECT_NE(svg.find("fast (mean 2.0 ms)"), std::string::npos);
  EXPECT_NE(svg.find("slow (mean 15.0 ms)"), std::string::npos);
}

}  // namespace
}  // namespace dgmap::report
