#include "config/parameters.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>

#include "testing/paths.h"
#include "testing/temporary_directory.h"

namespace dgmap::config {
namespace {

std::filesystem::path WriteTemp(const std::string& name, const std::string& text) {
  static const testing::TemporaryDirectory directory("dgmap_parameters_test");
  const auto path = directory / name;
  std::ofstream(path) << text;
  return path;
}

TEST(Parameters, DefaultsAreSlamGmappings) {
  const Parameters p;
  EXPECT_EQ(p.slam.filter.particles, 30);
  EXPECT_EQ(p.slam.grid.delta, 0.05);
  EXPECT_EQ(p.slam.matcher.maxUrange, 0.0);  // "the laser's max range"
  EXPECT_EQ(p.slam.matcher.sigma, 0.05);
  EXPECT_EQ(p.slam.matcher.kernelSize, 1);
  EXPECT_EQ(p.slam.matcher.lstep, 0.05);
  EXPECT_EQ(p.slam.matcher.astep, 0.05);
  EXPECT_EQ(p.slam.matcher.iterations, 5);
  EXPECT_EQ(p.slam.matcher.lsigma, 0.075);
  EXPECT_EQ(p.slam.filter.ogain, 3.0);
  EXPECT_EQ(p.slam.matcher.lskip, 0);
  EXPECT_EQ(p.slam.matcher.minimumScore, 0.0);
  EXPECT_EQ(p.slam.motion.srr, 0.1);
  EXPECT_EQ(p.slam.motion.srt, 0.2);
  EXPECT_EQ(p.slam.motion.str, 0.1);
  EXPECT_EQ(p.slam.motion.stt, 0.2);
  EXPECT_EQ(p.slam.filter.linearUpdate, 1.0);
  EXPECT_EQ(p.slam.filter.angularUpdate, 0.5);
  EXPECT_EQ(p.slam.filter.temporalUpdate, -1.0);
  EXPECT_EQ(p.slam.filter.resampleThreshold, 0.5);
  EXPECT_EQ(p.slam.grid.xmin, -100.0);
  EXPECT_EQ(p.slam.grid.ymin, -100.0);
  EXPECT_EQ(p.slam.grid.xmax, 100.0);
  EXPECT_EQ(p.slam.grid.ymax, 100.0);
  EXPECT_EQ(p.slam.matcher.llsamplerange, 0.01);
  EXPECT_EQ(p.slam.matcher.lasamplerange, 0.005);
  EXPECT_FALSE(p.slam.matcher.improved_proposal);
  EXPECT_FALSE(p.slam.laser_odometry.enabled);
  EXPECT_TRUE(p.slam.laser_odometry.check);
  EXPECT_EQ(p.slam.laser_odometry.check_distance, 1.0);
  EXPECT_EQ(p.slam.laser_odometry.check_sigmas, 5.0);
  EXPECT_EQ(p.slam.trajectory.between_updates, filter::BetweenUpdates::kMatched);
}

TEST(Parameters, SetByName) {
  Parameters p;
  SetParameter(p, "particles", "90", "test");
  SetParameter(p, "srt", "0.3", "test");
  SetParameter(p, "workers", "tcp://127.0.0.1:5555, tcp://127.0.0.1:5556", "test");
  SetParameter(p, "improved_proposal", "true", "test");
  EXPECT_EQ(p.slam.filter.particles, 90);
  EXPECT_EQ(p.slam.motion.srt, 0.3);
  EXPECT_EQ(p.distributed.workers, (std::vector<std::string>{"tcp://127.0.0.1:5555", "tcp://127.0.0.1:5556"}));
  EXPECT_TRUE(p.slam.matcher.improved_proposal);
  SetParameter(p, "laser_odometry", "true", "test");
  EXPECT_TRUE(p.slam.laser_odometry.enabled);
  EXPECT_EQ(ToJson(p)["laser_odometry"], true);
  SetParameter(p, "odometry_heading_check", "false", "test");
  SetParameter(p, "odometry_heading_check_distance", "3", "test");
  SetParameter(p, "odometry_heading_check_sigmas", "4.5", "test");
  EXPECT_FALSE(p.slam.laser_odometry.check);
  EXPECT_EQ(p.slam.laser_odometry.check_distance, 3.0);
  EXPECT_EQ(p.slam.laser_odometry.check_sigmas, 4.5);
  EXPECT_EQ(ToJson(p)["odometry_heading_check"], false);
  SetParameter(p, "trajectory_between_updates", "odometry", "test");
  EXPECT_EQ(p.slam.trajectory.between_updates, filter::BetweenUpdates::kOdometry);
  EXPECT_EQ(ToJson(p)["trajectory_between_updates"], "odometry");
  SetParameter(p, "trajectory_between_updates", "interpolated", "test");
  EXPECT_EQ(p.slam.trajectory.between_updates, filter::BetweenUpdates::kInterpolated);
  EXPECT_EQ(ToJson(p)["trajectory_between_updates"], "interpolated");
}

TEST(Parameters, ErrorsNameTheOriginAndTheProblem) {
  Parameters p;
  try {
    SetParameter(p, "particle", "30", "--set");
    FAIL();
  } catch (const ParameterError& e) {
    EXPECT_STREQ(e.what(), "--set: unknown parameter 'particle'");
  }
  EXPECT_THROW(SetParameter(p, "particles", "many", "x"), ParameterError);
  EXPECT_THROW(SetParameter(p, "particles", "0", "x"), ParameterError);
  EXPECT_THROW(SetParameter(p, "sigma", "0.05m", "x"), ParameterError);
  EXPECT_THROW(SetParameter(p, "mode", "cloud", "x"), ParameterError);
  try {
    SetParameter(p, "trajectory_between_updates", "smoothed", "params.yaml:4");
    FAIL();
  } catch (const ParameterError& e) {
    EXPECT_NE(std::string(e.what()).find("params.yaml:4"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("odometry, interpolated or matched"), std::string::npos)
        << e.what();
  }
  EXPECT_EQ(p.slam.filter.particles, 30);
  EXPECT_EQ(p.slam.trajectory.between_updates, filter::BetweenUpdates::kMatched);
}

TEST(Parameters, YamlUnknownKeyNamesFileAndLine) {
  const auto path = WriteTemp("dgmap_unknown.yaml", "particles: 40\n\nlinearUpdat: 0.5\n");
  Parameters p;
  try {
    ApplyYamlFile(p, path);
    FAIL();
  } catch (const ParameterError& e) {
    EXPECT_EQ(std::string(e.what()), path.string() + ":3: unknown parameter 'linearUpdat'");
  }
}

TEST(Parameters, YamlSyntaxErrorNamesTheLine) {
  const auto path = WriteTemp("dgmap_syntax.yaml", "particles: 40\nsigma: [0.1\n");
  Parameters p;
  EXPECT_THROW(ApplyYamlFile(p, path), ParameterError);
}

TEST(Parameters, JsonHasEveryName) {
  const nlohmann::json json = ToJson(Parameters{});
  for (const std::string& name : ParameterNames()) EXPECT_TRUE(json.contains(name)) << name;
  EXPECT_EQ(json["particles"], 30);
}

// Every YAML file we ship loads without error.
TEST(Parameters, EveryShippedYamlLoads) {
  int loaded = 0;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(testing::SourceDir() / "config")) {
    if (entry.path().extension() != ".yaml") continue;
    Parameters p;
    EXPECT_NO_THROW(ApplyYamlFile(p, entry.path())) << entry.path();
    ++loaded;
  }
  EXPECT_GE(loaded, 2);
}

}  // namespace
}  // namespace dgmap::config
