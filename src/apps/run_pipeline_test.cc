// End-to-end runs of `dgmap run` (through RunSlam) on the benchmark logs and on bad input.

#include "apps/run_pipeline.h"

#include <gtest/gtest.h>

#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>

#include "testing/paths.h"

namespace dgmap::apps {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

nlohmann::json ReadStats(const std::filesystem::path& out) { return nlohmann::json::parse(ReadFile(out / "stats.json")); }

std::filesystem::path Scratch(const std::string& name) {
  const auto path = std::filesystem::temp_directory_path() / ("dgmap_run_test_" + name);
  std::filesystem::remove_all(path);
  return path;
}

RunRequest Request(const std::string& dataset, const std::string& log_file, const std::string& out) {
  RunRequest request;
  request.log = testing::DatasetsDir() / dataset / log_file;
  request.relations = testing::DatasetsDir() / dataset / (dataset + ".relations");
  request.out = Scratch(out);
  request.parameters.slam.filter.seed = 1;
  return request;
}

// Bounds measured on this code (docs/ACCURACY.md: intel 0.058 m, aces 0.057 m at N = 30, seed 1),
// with margin; the published GMapping figure for Intel is 0.070 m.
TEST(RunSlam, IntelBagAtDefaults) {
  const RunRequest request = Request("intel", "intel.orig.bag", "intel");
  const RunSummary summary = RunSlam(request);
  EXPECT_EQ(summary.scans_read, 13631u);
  EXPECT_GT(summary.scans_processed, 1000u);
  const nlohmann::json stats = ReadStats(request.out);
  EXPECT_EQ(stats["evaluation"]["used"], 2984);
  EXPECT_LT(stats["evaluation"]["trans_abs"]["mean"].get<double>(), 0.07);
  EXPECT_LT(stats["evaluation"]["rot_abs_deg"]["mean"].get<double>(), 3.0);
  for (const char* file : {"map.pgm", "map.yaml", "map.png", "trajectory.tum", "corrected.clf", "stats.json"})
    EXPECT_TRUE(std::filesystem::exists(request.out / file)) << file;
}

TEST(RunSlam, AcesDerivedCarmenLogAtDefaults) {
  // FLASER lines carry no range limit: the reader detects ACES' "no return" value, 50 m.
  const RunRequest request = Request("aces", "aces.derived.clf.gz", "aces");
  const RunSummary summary = RunSlam(request);
  EXPECT_EQ(summary.scans_read, 7374u);
  const nlohmann::json stats = ReadStats(request.out);
  EXPECT_EQ(stats["evaluation"]["used"], 1279);
  EXPECT_LT(stats["evaluation"]["trans_abs"]["mean"].get<double>(), 0.07);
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
  EXPECT_EQ(ReadStats(request.out)["scans_read"], 300);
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
  request.parameters.distributed.mode = "classical";
  request.parameters.distributed.workers = {"tcp://127.0.0.1:1"};
  EXPECT_THROW(RunSlam(request), std::exception);
  EXPECT_FALSE(std::filesystem::exists(request.out / "trajectory.tum"));
}

}  // namespace
}  // namespace dgmap::apps
