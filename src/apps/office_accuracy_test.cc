// The simulator issue's acceptance, end to end through the `dgmap` program as a user runs it: SLAM
// on the simulated office at default parameters and N = 30 has a mean absolute translational
// relation error of at most 0.02 m, while the log's raw odometry is at least ten times worse. The
// report, which evaluates the run directory again, must find the run's own numbers.

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "eval/metric.h"
#include "eval/trajectory_io.h"
#include "report/run_data.h"
#include "testing/paths.h"
#include "testing/temporary_directory.h"

namespace dgmap {
namespace {

void Shell(const std::string& command) { ASSERT_EQ(std::system(command.c_str()), 0) << command; }

TEST(OfficeAccuracyTest, SlamIsWithinTwoCentimetresAndTenTimesBetterThanOdometry) {
  const testing::TemporaryDirectory scratch("dgmap_office_accuracy");
  const std::filesystem::path& work = scratch.path();
  const std::string dgmap = (testing::BinaryDir() / "dgmap").string();
  const std::filesystem::path sim = work / "sim", run = work / "run";
  Shell(dgmap + " simulate --world office --seed 1 --out '" + sim.string() + "' >/dev/null");
  Shell(dgmap + " run '" + (sim / "log.clf").string() + "' --out '" + run.string() +
        "' --particles 30 --relations '" + (sim / "relations").string() + "' --quiet");

  const nlohmann::json stats = nlohmann::json::parse(std::ifstream(run / "stats.json"));
  const double slam = stats.at("evaluation").at("trans_abs").at("mean").get<double>();
  // The odometry baseline: the pose slot of the log's FLASER lines, which holds the odometry.
  const auto relations = eval::ReadRelations(sim / "relations");
  const eval::Report odometry =
      eval::Evaluate(eval::ReadTrajectory(sim / "log.clf"), relations, {});
  EXPECT_EQ(stats.at("evaluation").at("used").get<std::size_t>(), relations.size());
  EXPECT_EQ(odometry.used, relations.size());
  EXPECT_LE(slam, 0.02);
  EXPECT_GE(odometry.translational_abs.mean, 10.0 * slam);
  std::printf("office, N = 30: SLAM %.4f m, odometry %.4f m (%.0f times worse)\n", slam,
              odometry.translational_abs.mean, odometry.translational_abs.mean / slam);

  const report::RunOutput output = report::LoadRun(run);
  ASSERT_TRUE(output.relation_errors.has_value());
  EXPECT_NEAR(output.relation_errors->translational_abs.mean, slam, 1e-6);
}

}  // namespace
}  // namespace dgmap
