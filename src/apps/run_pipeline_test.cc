// End-to-end runs of `dgmap run` (through RunSlam) on the benchmark logs and on bad input.

#include "apps/run_pipeline.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <iterator>
#include <numbers>
#include <nlohmann/json.hpp>

#include "config/parameters.h"
#include "testing/paths.h"
#include "testing/temporary_directory.h"

namespace dgmap::apps {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

nlohmann::json ReadStats(const std::filesystem::path& out) { return nlohmann::json::parse(ReadFile(out / "stats.json")); }

// A path for one output directory, in this test process's own temporary directory.
std::filesystem::path Scratch(const std::string& name) {
  static const testing::TemporaryDirectory directory("dgmap_run_test");
  return directory / name;
}

RunRequest Request(const std::string& dataset, const std::string& log_file, const std::string& out) {
  RunRequest request;
  request.log = testing::DatasetsDir() / dataset / log_file;
  request.relations = testing::DatasetsDir() / dataset / (dataset + ".relations");
  request.out = Scratch(out);
  request.parameters.slam.filter.seed = 1;
  return request;
}

double MeanTranslationError(const nlohmann::json& stats) {
  return stats["evaluation"]["trans_abs"]["mean"].get<double>();
}
double MeanRotationError(const nlohmann::json& stats) {
  return stats["evaluation"]["rot_abs_deg"]["mean"].get<double>();
}

// Bounds measured on this code (issue 15; N = 30, seed 1): Intel bag 0.0361 m / 0.60° at the
// defaults (matched poses between updates, fused with the odometry), 0.0416 m interpolated, 0.058 m
// with slam_gmapping's odometry rule; ACES derived CLF 0.0385 m / 0.40° at the defaults, 0.0401 m
// / 0.88° interpolated. With margin; the published GMapping figure for Intel is 0.070 m.
TEST(RunSlam, IntelBagAtDefaultsAndWithTheOdometryRuleBetweenUpdates) {
  const RunRequest request = Request("intel", "intel.orig.bag", "intel");
  const RunSummary summary = RunSlam(request);
  EXPECT_EQ(summary.scans_read, 13631u);
  EXPECT_GT(summary.scans_processed, 1000u);
  const nlohmann::json stats = ReadStats(request.out);
  EXPECT_EQ(stats["evaluation"]["used"], 2984);
  EXPECT_EQ(stats["parameters"]["trajectory_between_updates"], "matched");
  EXPECT_LT(MeanTranslationError(stats), 0.04);
  EXPECT_LT(MeanRotationError(stats), 0.7);
  for (const char* file : {"map.pgm", "map.yaml", "map.png", "trajectory.tum", "corrected.clf", "stats.json"})
    EXPECT_TRUE(std::filesystem::exists(request.out / file)) << file;

  // slam_gmapping's rule (the last update ⊕ the odometry since): the same filter and map, the
  // error of the odometry between updates.
  RunRequest odometry = request;
  odometry.out = Scratch("intel_odometry");
  config::SetParameter(odometry.parameters, "trajectory_between_updates", "odometry", "test");
  const RunSummary odometry_summary = RunSlam(odometry);
  EXPECT_EQ(odometry_summary.scans_processed, summary.scans_processed);
  const nlohmann::json odometry_stats = ReadStats(odometry.out);
  EXPECT_LT(MeanTranslationError(odometry_stats), 0.07);
  EXPECT_LT(MeanTranslationError(stats), 0.7 * MeanTranslationError(odometry_stats));
  EXPECT_LT(MeanRotationError(stats), 0.5 * MeanRotationError(odometry_stats));
  EXPECT_EQ(ReadFile(odometry.out / "map.pgm"), ReadFile(request.out / "map.pgm"));
}

TEST(RunSlam, AcesDerivedCarmenLogAtDefaultsAndWithInterpolatedPosesBetweenUpdates) {
  // FLASER lines carry no range limit: the reader detects ACES' "no return" value, 50 m.
  const RunRequest request = Request("aces", "aces.derived.clf.gz", "aces");
  const RunSummary summary = RunSlam(request);
  EXPECT_EQ(summary.scans_read, 7374u);
  const nlohmann::json stats = ReadStats(request.out);
  EXPECT_EQ(stats["evaluation"]["used"], 1279);
  EXPECT_LT(MeanTranslationError(stats), 0.045);
  EXPECT_LT(MeanRotationError(stats), 0.6);

  RunRequest interpolated = request;
  interpolated.out = Scratch("aces_interpolated");
  config::SetParameter(interpolated.parameters, "trajectory_between_updates", "interpolated",
                       "test");
  RunSlam(interpolated);
  const nlohmann::json interpolated_stats = ReadStats(interpolated.out);
  EXPECT_LT(MeanTranslationError(stats), MeanTranslationError(interpolated_stats));
  EXPECT_LT(MeanRotationError(stats), MeanRotationError(interpolated_stats));
  EXPECT_EQ(ReadFile(interpolated.out / "map.pgm"), ReadFile(request.out / "map.pgm"));
}

TEST(RunSlam, SameSeedGivesByteIdenticalOutputs) {
  RunRequest first = Request("intel", "intel.orig.bag", "seed_a");
  first.max_scans = 2500;
  first.relations.clear();
  RunRequest second = first;
  second.out = Scratch("seed_b");
  RunSlam(first);
  RunSlam(second);
  for (const char* file : {"trajectory.tum", "map.pgm", "corrected.clf"})
    EXPECT_EQ(ReadFile(first.out / file), ReadFile(second.out / file)) << file;
  RunRequest other = first;
  other.out = Scratch("seed_c");
  other.parameters.slam.filter.seed = 2;
  RunSlam(other);
  EXPECT_NE(ReadFile(first.out / "trajectory.tum"), ReadFile(other.out / "trajectory.tum"));
}

TEST(RunSlam, TrajectoryHasOnePosePerScanWithMicrosecondStamps) {
  RunRequest request = Request("intel", "intel.orig.bag", "tum");
  request.max_scans = 300;
  request.relations.clear();
  RunSlam(request);
  std::ifstream in(request.out / "trajectory.tum");
  std::string line;
  int poses = 0;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    ++poses;
    const std::string stamp = line.substr(0, line.find(' '));
    ASSERT_EQ(stamp.size() - stamp.find('.'), 7u) << line;  // six decimals
  }
  EXPECT_EQ(poses, 300);
  const nlohmann::json stats = ReadStats(request.out);
  EXPECT_EQ(stats["scans_read"], 300);
  // The processed scans by stamp, in order, the first scan first.
  const auto& processed = stats["processed_scan_stamps"];
  ASSERT_EQ(processed.size(), stats["scans_processed"].get<std::size_t>());
  ASSERT_GE(processed.size(), 2u);
  EXPECT_NEAR(processed[0].get<double>(), 976052857.337530, 1e-6);
  for (std::size_t i = 1; i < processed.size(); ++i)
    EXPECT_LT(processed[i - 1].get<double>(), processed[i].get<double>());
}

// Decision 2 of issue 15: the mean observation log-likelihood in stats.json tells which beam
// layout fits a log, without ground truth. ACES' 180 FLASER beams fit better as a 180° scanner
// without its last reading (HalfCircleLayout, the default) than spread over 180° inclusive.
TEST(RunSlam, MeanLogLikelihoodPrefersTheHalfCircleLayoutOnAces) {
  RunRequest centred = Request("aces", "aces.derived.clf.gz", "ll_centred");
  centred.max_scans = 2500;
  centred.relations.clear();
  RunRequest spread = centred;
  spread.out = Scratch("ll_spread");
  spread.read.carmen.fov = std::numbers::pi;
  RunSlam(centred);
  RunSlam(spread);
  const double centred_ll = ReadStats(centred.out)["mean_log_likelihood"].get<double>();
  const double spread_ll = ReadStats(spread.out)["mean_log_likelihood"].get<double>();
  EXPECT_LT(centred_ll, 0.0);
  EXPECT_GT(centred_ll, spread_ll);
}

TEST(RunSlam, MalformedLogIsAnErrorNamingFileAndLine) {
  const auto directory = Scratch("bad");
  std::filesystem::create_directories(directory);
  const auto log = directory / "bad.clf";
  std::ofstream(log) << "FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 1.0 host 1.0\nFLASER 3 1.0 x 1.0 0 0 0 0 0 0 2.0 host 2.0\n";
  RunRequest request;
  request.log = log;
  request.out = directory / "out";
  try {
    RunSlam(request);
    FAIL() << "no error";
  } catch (const std::exception& error) {
    EXPECT_NE(std::string(error.what()).find("bad.clf:2"), std::string::npos) << error.what();
  }
  EXPECT_FALSE(std::filesystem::exists(request.out / "stats.json"));
}

TEST(RunSlam, UnknownModeIsRejectedBeforeAnythingIsWritten) {
  RunRequest request = Request("intel", "intel.orig.bag", "mode");
  request.relations.clear();
  request.max_scans = 10;
  request.parameters.distributed.mode = config::Mode::kClassical;
  request.parameters.distributed.workers = {"tcp://127.0.0.1:1"};
  EXPECT_THROW(RunSlam(request), std::exception);
  EXPECT_FALSE(std::filesystem::exists(request.out / "trajectory.tum"));
}

// --realtime with room for every scan: nothing can be dropped, so the run is the offline run's
// bits, and it says that its result depends on timing.
TEST(RunSlamRealtime, WithoutDropsItIsTheOfflineRun) {
  RunRequest offline = Request("intel", "intel.orig.bag", "rt_offline");
  offline.max_scans = 1200;
  offline.relations.clear();
  RunRequest realtime = offline;
  realtime.out = Scratch("rt_roomy");
  realtime.realtime_rate = 400.0;  // the first 1,200 scans' 230 s in 0.6 s
  realtime.parameters.node.scan_queue_size = 1200;
  RunSlam(offline);
  const RunSummary summary = RunSlam(realtime);
  EXPECT_EQ(summary.scans_dropped, 0u);
  for (const char* file : {"trajectory.tum", "map.pgm", "corrected.clf"})
    EXPECT_EQ(ReadFile(realtime.out / file), ReadFile(offline.out / file)) << file;
  const nlohmann::json stats = ReadStats(realtime.out);
  EXPECT_TRUE(stats["timing_dependent"].get<bool>());
  EXPECT_FALSE(ReadStats(offline.out)["timing_dependent"].get<bool>());
  const nlohmann::json& rt = stats["realtime"];
  EXPECT_NE(rt["notice"].get<std::string>().find("depends on"), std::string::npos);
  EXPECT_EQ(rt["rate"], 400.0);
  EXPECT_EQ(rt["scans_dropped"], 0);
  EXPECT_LE(rt["queue_high_water"].get<std::size_t>(), 1200u);
  EXPECT_GE(rt["queue_high_water"].get<std::size_t>(), 1u);
  const auto& latency = rt["arrival_to_done_ms"];
  const auto& step = stats["processed_scan_ms"];
  ASSERT_EQ(latency.size(), stats["scans_processed"].get<std::size_t>());
  // A scan is done no sooner than its own processing took.
  for (std::size_t i = 0; i < latency.size(); ++i)
    EXPECT_GE(latency[i].get<double>(), step[i].get<double>() - 1e-6) << i;
}

// A filter that cannot keep up: scans are dropped and counted, their odometry still reaches the
// filter (every frame has a pose), and the dropped stamps are listed.
TEST(RunSlamRealtime, AFilterThatFallsBehindDropsScansButKeepsTheirOdometry) {
  RunRequest request = Request("intel", "intel.orig.bag", "rt_busy");
  request.max_scans = 2000;
  request.relations.clear();
  request.realtime_rate = 20000.0;  // 390 s of log in 20 ms: far more than the filter can do
  request.parameters.node.scan_queue_size = 2;
  const RunSummary summary = RunSlam(request);
  EXPECT_GT(summary.scans_dropped, 1000u);
  const nlohmann::json stats = ReadStats(request.out);
  const nlohmann::json& rt = stats["realtime"];
  EXPECT_EQ(rt["scans_dropped"].get<std::uint64_t>(), summary.scans_dropped);
  EXPECT_EQ(rt["odometry_forgotten"], 0);
  EXPECT_LE(rt["queue_high_water"].get<std::size_t>(), 2u);
  EXPECT_GT(rt["updates_delayed"].get<std::uint64_t>(), 0u);
  std::uint64_t listed = 0;
  double previous = 0.0;
  for (const auto& range : rt["dropped_stamp_ranges"]) {
    ASSERT_EQ(range.size(), 2u);
    EXPECT_LE(range[0].get<double>(), range[1].get<double>());
    EXPECT_GT(range[0].get<double>(), previous);
    previous = range[1].get<double>();
    ++listed;
  }
  EXPECT_GT(listed, 0u);
  // Only scans that arrived can have been processed.
  EXPECT_GE(stats["scans_processed"].get<std::uint64_t>(), 1u);
  EXPECT_LE(stats["scans_processed"].get<std::uint64_t>(), 2000u - summary.scans_dropped);
  // One pose per frame read: the dropped ones too.
  std::ifstream in(request.out / "trajectory.tum");
  std::string line;
  int poses = 0;
  while (std::getline(in, line)) poses += !line.empty() && line[0] != '#' ? 1 : 0;
  EXPECT_EQ(poses, 2000);
}

TEST(RunSlamRealtime, ARateThatIsNotPositiveIsRejectedBeforeAnythingIsWritten) {
  RunRequest request = Request("intel", "intel.orig.bag", "rt_bad");
  request.relations.clear();
  for (const double rate : {0.0, -1.0, std::nan("")}) {
    request.realtime_rate = rate;
    EXPECT_THROW(RunSlam(request), config::ParameterError);
    EXPECT_FALSE(std::filesystem::exists(request.out));
  }
}

}  // namespace
}  // namespace dgmap::apps
