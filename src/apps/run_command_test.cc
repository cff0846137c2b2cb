// `dgmap run` as a user types it: options that only the command line has.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "testing/paths.h"
#include "testing/temporary_directory.h"

namespace dgmap {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// Runs `dgmap run LOG --out WORK/OUT --quiet EXTRA`, its stderr into WORK/OUT.err; the exit status.
int RunDgmap(const std::filesystem::path& work, const std::string& log, const std::string& out,
             const std::string& extra) {
  const std::string command = (testing::BinaryDir() / "dgmap").string() + " run '" +
                              (work / log).string() + "' --out '" + (work / out).string() +
                              "' --quiet " + extra + " 2>'" + (work / (out + ".err")).string() +
                              "'";
  return std::system(command.c_str());
}

// The FOV a corrected log declares (it writes the layout of the scans it read; none for the
// default 180°), or -1.
double DeclaredFov(const std::filesystem::path& corrected) {
  std::istringstream lines(ReadFile(corrected));
  std::string line;
  while (std::getline(lines, line)) {
    std::istringstream fields(line);
    std::string kind, name;
    double value = 0.0;
    if (fields >> kind >> name >> value && kind == "PARAM" && name == "robot_front_laser_fov")
      return value;
  }
  return -1.0;
}

TEST(DgmapRunCommand, CarmenFovSpreadsTheFlaserBeamsOverTheGivenAngle) {
  const testing::TemporaryDirectory scratch("dgmap_run_command");  // removed pass or fail
  const std::filesystem::path& work = scratch.path();
  // Three FLASER lines of five beams in a 2 m wide corridor, no PARAM lines.
  {
    std::ofstream log(work / "corridor.clf");
    for (int i = 0; i < 3; ++i)
      log << "FLASER 5 1.0 1.41 3.0 1.41 1.0 " << 0.1 * i << " 0 0 " << 0.1 * i << " 0 0 "
          << 1.0 + i << " host " << 1.0 + i << "\n";
  }
  auto run = [&](const std::string& extra, const std::string& out) {
    return RunDgmap(work, "corridor.clf", out, extra);
  };

  ASSERT_EQ(run("", "default"), 0) << ReadFile(work / "default.err");
  ASSERT_EQ(run("--carmen-fov 179", "fov179"), 0) << ReadFile(work / "fov179.err");
  EXPECT_EQ(DeclaredFov(work / "default" / "corrected.clf"), -1.0);
  EXPECT_NEAR(DeclaredFov(work / "fov179" / "corrected.clf"), 179.0, 1e-3);
  // Out of range: an error naming the option, nothing written.
  EXPECT_NE(run("--carmen-fov 0", "bad"), 0);
  EXPECT_NE(ReadFile(work / "bad.err").find("--carmen-fov"), std::string::npos)
      << ReadFile(work / "bad.err");
  EXPECT_FALSE(std::filesystem::exists(work / "bad"));
}

// The odometry slot of the corrected log's FLASER lines: the odometry each scan was given.
std::vector<double> FlaserOdometryX(const std::filesystem::path& corrected) {
  std::istringstream lines(ReadFile(corrected));
  std::string line;
  std::vector<double> xs;
  while (std::getline(lines, line)) {
    std::istringstream fields(line);
    std::string kind;
    int beams = 0;
    if (!(fields >> kind >> beams) || kind != "FLASER") continue;
    double value = 0.0;
    for (int i = 0; i < beams + 3; ++i) fields >> value;  // ranges, then the pose slot
    fields >> value;
    xs.push_back(value);
  }
  return xs;
}

TEST(DgmapRunCommand, OdomAtScanPreviousTakesTheOdometryLineBeforeEachScan) {
  const testing::TemporaryDirectory scratch("dgmap_odom_at_scan");  // removed pass or fail
  const std::filesystem::path& work = scratch.path();
  {
    // ODOM at x = 0, 0.1, 0.2, … every 0.1 s; a scan 0.05 s after each even one.
    std::ofstream log(work / "burst.clf");
    for (int i = 0; i < 6; ++i) {
      log << "ODOM " << 0.1 * i << " 0 0 0 0 0 " << 1.0 + 0.1 * i << " host " << 1.0 + 0.1 * i
          << "\n";
      if (i % 2 == 0)
        log << "FLASER 5 1.0 1.41 3.0 1.41 1.0 9 9 0 9 9 0 " << 1.05 + 0.1 * i << " host "
            << 1.05 + 0.1 * i << "\n";
    }
  }
  auto run = [&](const std::string& extra, const std::string& out) {
    return RunDgmap(work, "burst.clf", out, extra);
  };

  ASSERT_EQ(run("", "line"), 0) << ReadFile(work / "line.err");
  ASSERT_EQ(run("--odom-at-scan previous", "previous"), 0) << ReadFile(work / "previous.err");
  // By default a FLASER line's own odometry slot (9); with previous, the ODOM line before it.
  const std::vector<double> line = FlaserOdometryX(work / "line" / "corrected.clf");
  const std::vector<double> previous = FlaserOdometryX(work / "previous" / "corrected.clf");
  ASSERT_EQ(line.size(), 3u);
  ASSERT_EQ(previous.size(), 3u);
  for (double x : line) EXPECT_EQ(x, 9.0);
  EXPECT_NEAR(previous[0], 0.0, 1e-9);
  EXPECT_NEAR(previous[1], 0.2, 1e-9);
  EXPECT_NEAR(previous[2], 0.4, 1e-9);
  EXPECT_NE(run("--odom-at-scan nearest", "bad"), 0);
  EXPECT_NE(ReadFile(work / "bad.err").find("--odom-at-scan"), std::string::npos)
      << ReadFile(work / "bad.err");
}

// Corrupt data in a log that is otherwise fine: one odometry sample a thousand kilometres off and
// a reading of 5 km where the PARAM line allows 10^9 m. The run goes to the end (it used to run out
// of memory), names what it set aside on stderr and in stats.json, and keeps the trajectory where
// the good data puts it.
TEST(DgmapRunCommand, CorruptOdometryAndRangesAreReportedAndSetAside) {
  const testing::TemporaryDirectory scratch("dgmap_corrupt");  // removed pass or fail
  const std::filesystem::path& work = scratch.path();
  {
    std::ofstream log(work / "corrupt.clf");
    log << "PARAM robot_front_laser_max 1e9 0 host 0\n";
    for (int i = 0; i < 8; ++i) {
      const double x = i == 4 ? 1e6 : 0.1 * i;
      log << "FLASER 5 1.0 1.41 " << (i == 6 ? "5000" : "3.0") << " 1.41 1.0 " << x << " 0 0 " << x
          << " 0 0 " << 1.0 + i << " host " << 1.0 + i << "\n";
    }
  }
  ASSERT_EQ(RunDgmap(work, "corrupt.clf", "out", ""), 0) << ReadFile(work / "out.err");
  const std::string err = ReadFile(work / "out.err");
  EXPECT_NE(
      err.find("warning: scan 4: the odometry jumps 1e+06 m between two scans (stamp 5.000000)"),
      std::string::npos)
      << err;
  EXPECT_NE(
      err.find("warning: scan 5: the odometry jumps 1e+06 m between two scans (stamp 6.000000)"),
      std::string::npos)
      << err;
  EXPECT_NE(err.find("warning: 1 readings beyond 1000 m"), std::string::npos) << err;
  const auto stats = nlohmann::json::parse(ReadFile(work / "out" / "stats.json"));
  ASSERT_EQ(stats["odometry_jumps"].size(), 2u);
  EXPECT_EQ(stats["odometry_jumps"][0]["scan"], 4);
  EXPECT_EQ(stats["implausible_ranges"], 1);
  EXPECT_EQ(stats["scans_read"], 8);
  // Every pose stays near the 0.7 m the good odometry covers (less the two dropped steps).
  std::istringstream tum(ReadFile(work / "out" / "trajectory.tum"));
  std::string line;
  int poses = 0;
  while (std::getline(tum, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream fields(line);
    double stamp = 0.0, x = 0.0, y = 0.0;
    fields >> stamp >> x >> y;
    EXPECT_LT(std::hypot(x, y), 1.0) << line;
    ++poses;
  }
  EXPECT_EQ(poses, 8);
}

}  // namespace
}  // namespace dgmap
