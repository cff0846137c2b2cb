// `dgmap run` as a user types it: options that only the command line has.

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "testing/paths.h"

namespace dgmap {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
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
  const std::filesystem::path work =
      std::filesystem::temp_directory_path() / ("dgmap_run_command_" + std::to_string(::getpid()));
  std::filesystem::remove_all(work);
  std::filesystem::create_directories(work);
  // Three FLASER lines of five beams in a 2 m wide corridor, no PARAM lines.
  {
    std::ofstream log(work / "corridor.clf");
    for (int i = 0; i < 3; ++i)
      log << "FLASER 5 1.0 1.41 3.0 1.41 1.0 " << 0.1 * i << " 0 0 " << 0.1 * i << " 0 0 "
          << 1.0 + i << " host " << 1.0 + i << "\n";
  }
  const std::string dgmap = (testing::BinaryDir() / "dgmap").string();
  auto run = [&](const std::string& extra, const std::string& out) {
    const std::string command = dgmap + " run '" + (work / "corridor.clf").string() + "' --out '" +
                                (work / out).string() + "' --quiet " + extra + " 2>'" +
                                (work / (out + ".err")).string() + "'";
    return std::system(command.c_str());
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
  std::filesystem::remove_all(work);
}

}  // namespace
}  // namespace dgmap
