#include "eval/report_files.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <sstream>
#include <string>
#include <vector>

#include "eval/map_image.h"
#include "eval/test_files.h"

namespace dgmap::eval {
namespace {

using testing::ScratchDirectory;

std::size_t Count(const std::string& text, const std::string& what) {
  std::size_t count = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) {
    ++count;
  }
  return count;
}

// Well-formed enough for a viewer: one root <svg>, every element closed in order, quotes paired.
::testing::AssertionResult IsWellFormedSvg(const std::string& svg) {
  if (!svg.starts_with("<?xml")) return ::testing::AssertionFailure() << "no XML declaration";
  std::vector<std::string> open;
  std::size_t roots = 0;
  for (std::size_t at = svg.find('<'); at != std::string::npos; at = svg.find('<', at + 1)) {
    const std::size_t end = svg.find('>', at);
    if (end == std::string::npos) return ::testing::AssertionFailure() << "unclosed tag at " << at;
    const std::string tag = svg.substr(at + 1, end - at - 1);
    if (Count(tag, "\"") % 2 != 0) return ::testing::AssertionFailure() << "quotes in <" << tag;
    if (tag.starts_with('?')) continue;
    if (tag.starts_with('/')) {
      if (open.empty() || open.back() != tag.substr(1)) {
        return ::testing::AssertionFailure() << "</" << tag.substr(1) << "> closes nothing open";
      }
      open.pop_back();
      continue;
    }
    const std::string name = tag.substr(0, tag.find_first_of(" \n/"));
    if (open.empty()) ++roots;
    if (!tag.ends_with('/')) open.push_back(name);
  }
  if (!open.empty()) return ::testing::AssertionFailure() << "<" << open.back() << "> not closed";
  if (roots != 1) return ::testing::AssertionFailure() << roots << " root elements";
  return ::testing::AssertionSuccess();
}

// Six relations along a square, errors growing with the index; relation 6 is unmatched.
struct Example {
  std::vector<io::StampedPose> trajectory;
  std::vector<Relation> relations;
  Report report;

  Example() {
    for (int i = 0; i < 8; ++i)
      trajectory.push_back({double(i), {double(i % 4), double(i / 4), 0}});
    for (int i = 0; i < 6; ++i) {
      const geometry::Pose2 estimated =
          geometry::Relative(trajectory[i].pose, trajectory[i + 1].pose);
      relations.push_back({double(i), double(i + 1), {estimated.x + 0.01 * i, estimated.y, 0}});
    }
    relations.push_back({50.0, 51.0, {}});
    report = Evaluate(trajectory, relations, {});
  }
};

TEST(ErrorPlotSvg, DrawsOneMarkPerUsedRelation) {
  const Example example;
  ASSERT_EQ(example.report.used, 6u);
  const ErrorPlotSeries series[] = {{"", &example.report}};
  const std::string svg = ErrorPlotSvg(series);
  EXPECT_TRUE(IsWellFormedSvg(svg)) << svg;
  EXPECT_EQ(Count(svg, "<circle class=\"relation\""), 6u);
  EXPECT_EQ(Count(svg, "class=\"legend\""), 0u);
  // Relation 0 has zero error: it sits at the left end of the lowest decade, the plot's bottom.
  EXPECT_NE(svg.find("<circle class=\"relation\" cx=\"75.00\" cy=\"330.00\""), std::string::npos)
      << svg;
  EXPECT_NE(svg.find(">0.1</text>"), std::string::npos);
}

TEST(ErrorPlotSvg, DrawsSeveralLabelledSeries) {
  const Example example;
  const Report empty = Evaluate({}, example.relations, {});
  const ErrorPlotSeries series[] = {
      {"classical <N=30>", &example.report}, {"stateful", &example.report}, {"nothing", &empty}};
  const ScratchDirectory directory;
  const auto path = directory.File("plot.svg");
  WriteErrorPlotSvg(path, series);
  const std::string svg = testing::ReadText(path);
  EXPECT_TRUE(IsWellFormedSvg(svg));
  EXPECT_EQ(Count(svg, "<circle class=\"relation\""), 12u);
  EXPECT_EQ(Count(svg, "class=\"legend\""), 3u);
  EXPECT_NE(svg.find("classical &lt;N=30&gt;"), std::string::npos);
}

TEST(ErrorPlotSvg, SaysSoWhenNothingWasUsed) {
  const Example example;
  const Report empty = Evaluate({}, example.relations, {});
  const ErrorPlotSeries series[] = {{"", &empty}};
  const std::string svg = ErrorPlotSvg(series);
  EXPECT_TRUE(IsWellFormedSvg(svg));
  EXPECT_EQ(Count(svg, "<circle"), 0u);
  EXPECT_NE(svg.find("no relation used"), std::string::npos);
}

TEST(WritePerRelation, WritesOneLinePerRelationInOrder) {
  const Example example;
  const ScratchDirectory directory;
  const auto path = directory.File("errors.txt");
  WritePerRelation(path, example.report);
  std::istringstream text(testing::ReadText(path));
  std::string line;
  std::vector<std::string> lines;
  while (std::getline(text, line)) lines.push_back(line);
  ASSERT_EQ(lines.size(), 1u + example.relations.size());
  EXPECT_EQ(lines[0], "# t1 t2 dx dy dtheta trans_err rot_err_deg");
  EXPECT_EQ(lines[3], "2.000000 3.000000 -0.02 0 0 0.02 0");
  EXPECT_EQ(lines[7], "50.000000 51.000000 nan nan nan nan nan");
}

TEST(OverviewSvg, MarksTheWorstRelationsOverTheTrajectory) {
  const Example example;
  OverviewOptions options;
  options.marked_relations = 3;
  const std::string svg = OverviewSvg(example.trajectory, example.report, nullptr, options);
  EXPECT_TRUE(IsWellFormedSvg(svg)) << svg;
  EXPECT_EQ(Count(svg, "class=\"trajectory\""), 1u);
  EXPECT_EQ(Count(svg, "class=\"worst-relation\""), 3u);
  // The worst is relation 5 (0.05 m), then 4 and 3.
  EXPECT_NE(svg.find("<title>#1 relation 5:"), std::string::npos);
  EXPECT_NE(svg.find("<title>#3 relation 3:"), std::string::npos);
  EXPECT_EQ(svg.find("<image"), std::string::npos);
}

std::vector<std::uint8_t> PgmBytes(int width, int height) {
  std::string header =
      "P5\n# a comment\n" + std::to_string(width) + " " + std::to_string(height) + "\n255\n";
  std::vector<std::uint8_t> bytes(header.begin(), header.end());
  for (int i = 0; i < width * height; ++i) bytes.push_back(static_cast<std::uint8_t>(i * 7));
  return bytes;
}

TEST(OverviewSvg, EmbedsTheMapOfAMapServerYaml) {
  const ScratchDirectory directory;
  const std::vector<std::uint8_t> pgm = PgmBytes(40, 30);
  directory.Write("map.pgm", std::string(pgm.begin(), pgm.end()));
  const auto yaml = directory.Write("map.yaml",
                                    "image: map.pgm\nresolution: 0.25\norigin: [-2.0, -3.0, 0.0]\n"
                                    "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n");
  const MapImage map = ReadMapYaml(yaml);
  EXPECT_EQ(map.width, 40);
  EXPECT_EQ(map.height, 30);
  EXPECT_DOUBLE_EQ(map.resolution, 0.25);
  EXPECT_EQ(map.origin, (geometry::Pose2{-2.0, -3.0, 0.0}));
  ASSERT_GE(map.png.size(), 8u);
  EXPECT_EQ(map.png[1], 'P');

  // A PNG is embedded as it is: write the converted one and load it back.
  directory.Write("map.png", std::string(map.png.begin(), map.png.end()));
  const MapImage png = LoadMapImage(directory.File("map.png"), 0.25, map.origin);
  EXPECT_EQ(png.png, map.png);
  EXPECT_EQ(png.width, 40);
  EXPECT_EQ(png.height, 30);

  const Example example;
  const auto path = directory.File("overview.svg");
  WriteOverviewSvg(path, example.trajectory, example.report, &map);
  const std::string svg = testing::ReadText(path);
  EXPECT_TRUE(IsWellFormedSvg(svg));
  EXPECT_NE(svg.find("xlink:href=\"data:image/png;base64,iVBORw0KGgo"), std::string::npos);
  EXPECT_EQ(Count(svg, "class=\"worst-relation\""), 6u);  // fewer used relations than 10
  // World (0, 0) lies 2 m right of and 3 m above the lower-left corner: pixel (8, 30 − 12).
  EXPECT_NE(svg.find("points=\"8.00,18.00 "), std::string::npos);
  EXPECT_NE(svg.find("viewBox=\"0.00 0.00 40.00 30.00\""), std::string::npos);

  // A trajectory that leaves the map widens the picture instead of being clipped.
  const MapImage elsewhere = LoadMapImage(directory.File("map.png"), 0.25, {10.0, 10.0, 0.0});
  const std::string wide = OverviewSvg(example.trajectory, example.report, &elsewhere);
  EXPECT_TRUE(IsWellFormedSvg(wide));
  EXPECT_NE(wide.find("viewBox=\"-50.00 "), std::string::npos) << wide.substr(0, 400);
}

TEST(ReadMapYaml, RejectsUnknownKeysAndMissingImages) {
  const ScratchDirectory directory;
  const auto unknown = directory.Write("a.yaml", "image: m.pgm\nresolution: 0.05\nscale: 2\n");
  try {
    ReadMapYaml(unknown);
    FAIL() << "no error";
  } catch (const io::InputError& error) {
    EXPECT_EQ(std::string(error.what()), unknown.string() + ":3: unknown key 'scale'");
  }
  const auto missing = directory.Write("b.yaml", "image: m.pgm\nresolution: 0.05\n");
  EXPECT_THROW(ReadMapYaml(missing), io::InputError);
  const auto broken = directory.Write("c.yaml", "image: [\n");
  EXPECT_THROW(ReadMapYaml(broken), io::InputError);
}

TEST(Base64, EncodesTheRfc4648Examples) {
  const auto encode = [](std::string_view text) {
    const std::vector<std::uint8_t> bytes(text.begin(), text.end());
    return Base64(bytes);
  };
  EXPECT_EQ(encode(""), "");
  EXPECT_EQ(encode("f"), "Zg==");
  EXPECT_EQ(encode("fo"), "Zm8=");
  EXPECT_EQ(encode("foo"), "Zm9v");
  EXPECT_EQ(encode("foob"), "Zm9vYg==");
  EXPECT_EQ(encode("fooba"), "Zm9vYmE=");
  EXPECT_EQ(encode("foobar"), "Zm9vYmFy");
}

}  // namespace
}  // namespace dgmap::eval
