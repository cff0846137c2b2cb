// Issue 15's failure class in the simulator: the corridor world (a ring of two 75 m corridors whose
// doors repeat every 8 m) driven with an odometry whose heading drifts strongly (0.4 rad per metre,
// the `heading-drift` preset). A filter fed that odometry does not survive it at N = 30: a wing of
// the map turns, the loop does not close, the error is metres instead of centimetres. At the
// defaults the odometry heading check finds the wheels off within 1.2 m and hands the filter the
// laser-odometry front end, which holds.

#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "testing/paths.h"
#include "testing/temporary_directory.h"

namespace dgmap {
namespace {

void Shell(const std::string& command) { ASSERT_EQ(std::system(command.c_str()), 0) << command; }

std::string Dgmap() { return (testing::BinaryDir() / "dgmap").string(); }

// The simulated log, once for every test of the suite.
class CorridorAccuracyTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    work_ = testing::MakeTemporaryDirectory("dgmap_corridor_accuracy");
    Shell(Dgmap() + " simulate --world corridor --seed 1 --out '" + (work_ / "sim").string() + "' >/dev/null");
  }
  static void TearDownTestSuite() { std::filesystem::remove_all(work_); }

  // `dgmap run` on the simulated log at N = 30 with `extra` arguments: the mean absolute
  // translational relation error (m) and rotational one (degrees).
  static std::pair<double, double> Run(const std::string& name, const std::string& extra) {
    const std::filesystem::path out = work_ / name;
    const std::filesystem::path sim = work_ / "sim";
    const std::string command = Dgmap() + " run '" + (sim / "log.clf").string() + "' --out '" + out.string() +
                                "' --particles 30 --relations '" + (sim / "relations").string() + "' --quiet " +
                                extra;
    if (std::system(command.c_str()) != 0) {
      ADD_FAILURE() << command;
      return {0.0, 0.0};
    }
    const nlohmann::json stats = nlohmann::json::parse(std::ifstream(out / "stats.json"));
    const nlohmann::json& evaluation = stats.at("evaluation");
    return {evaluation.at("trans_abs").at("mean").get<double>(),
            evaluation.at("rot_abs_deg").at("mean").get<double>()};
  }

  static inline std::filesystem::path work_;
};

TEST_F(CorridorAccuracyTest, WithoutTheHeadingCheckTheWheelsFail) {
  const auto [translation, rotation] = Run("no_check", "--set odometry_heading_check=false");
  std::printf("corridor, N = 30, odometry_heading_check=false: %.4f m, %.2f deg\n", translation,
              rotation);
  // Measured 2.37 m / 6.95° (seed 0; 2.4–6.5 m over seeds 0–11); the office is at 0.013 m.
  EXPECT_GT(translation, 0.5);
  EXPECT_GT(rotation, 2.0);
}

// At the defaults the heading check fires within the first 1.2 m of the log (scan 17) and the
// front end's scans keep the heading the wheels lose.
TEST_F(CorridorAccuracyTest, DefaultsHold) {
  const auto [translation, rotation] = Run("defaults", "");
  std::printf("corridor, N = 30, defaults: %.4f m, %.2f deg\n", translation, rotation);
  // Measured 0.0195 m / 0.08° (seed 0; before the final map and the timing term 0.0198 m; the
  // 12 seeds: docs/ACCURACY.md).
  EXPECT_LE(translation, 0.02);
  EXPECT_LE(rotation, 1.0);
  const nlohmann::json stats =
      nlohmann::json::parse(std::ifstream(work_ / "defaults" / "stats.json"));
  const nlohmann::json& fired = stats.at("odometry_heading_check_fired");
  ASSERT_TRUE(fired.is_object()) << fired;
  EXPECT_LE(fired.at("scan").get<int>(), 25);
}

}  // namespace
}  // namespace dgmap
