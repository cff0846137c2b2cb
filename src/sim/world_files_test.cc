#include "sim/world_files.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>
#include <vector>

#include "io/log.h"
#include "io/map_writer.h"
#include "testing/temporary_directory.h"

namespace dgmap::sim {
namespace {

constexpr double kPi = std::numbers::pi;

geometry::Point2 Direction(double angle) { return {std::cos(angle), std::sin(angle)}; }

class WorldFilesTest : public ::testing::Test {
 protected:
  WorldFilesTest()
      : directory_(::dgmap::testing::MakeTemporaryDirectory("dgmap_world_files_test")) {}
  ~WorldFilesTest() override { std::filesystem::remove_all(directory_); }

  std::filesystem::path Write(const std::string& name, const std::string& contents) {
    const std::filesystem::path path = directory_ / name;
    std::ofstream(path, std::ios::binary) << contents;
    return path;
  }

  // The message of the InputError that reading `path` throws.
  template <typename Read>
  static std::string ErrorOf(Read&& read) {
    try {
      read();
    } catch (const io::InputError& error) {
      return error.what();
    }
    return "no error";
  }

  std::filesystem::path directory_;
};

TEST_F(WorldFilesTest, PolygonFileShapesBecomeSegments) {
  const auto path = Write("room.txt",
                          "# a 4 x 4 m room with a post\n"
                          "polygon 0 0  4 0  4 4  0 4\n"
                          "\n"
                          "box 1.5 1.5 2 2   # the post\n"
                          "polyline 3 3 3.5 3.5 3.5 3.9\n");
  const std::vector<Segment> segments = ReadPolygonFile(path);
  EXPECT_EQ(segments.size(), 4u + 4u + 2u);
  const SegmentWorld world(segments);
  EXPECT_NEAR(*world.CastRay({0.5, 1.75}, Direction(0.0), 10.0), 1.0, 1e-12);  // the post
  EXPECT_NEAR(*world.CastRay({0.5, 1.0}, Direction(0.0), 10.0), 3.5, 1e-12);   // the wall
}

TEST_F(WorldFilesTest, PolygonFileErrorsNameFileLineAndField) {
  const auto bad_number = Write("bad_number.txt", "polygon 0 0 4 0 4 4\nbox 1 1 x 2\n");
  EXPECT_NE(ErrorOf([&] {
              ReadPolygonFile(bad_number);
            }).find("bad_number.txt:2: x: 'x' is not a number"),
            std::string::npos)
      << ErrorOf([&] { ReadPolygonFile(bad_number); });
  const auto odd = Write("odd.txt", "polyline 0 0 1\n");
  EXPECT_NE(ErrorOf([&] { ReadPolygonFile(odd); }).find("odd.txt:1: polyline: odd number"),
            std::string::npos);
  const auto unknown = Write("unknown.txt", "circle 0 0 1\n");
  EXPECT_NE(
      ErrorOf([&] { ReadPolygonFile(unknown); }).find("unknown.txt:1: unknown shape 'circle'"),
      std::string::npos);
  const auto few = Write("few.txt", "polygon 0 0 1 1\n");
  EXPECT_NE(ErrorOf([&] { ReadPolygonFile(few); }).find("needs at least 3 points"),
            std::string::npos);
  const auto empty = Write("empty.txt", "# nothing\n");
  EXPECT_NE(ErrorOf([&] { ReadPolygonFile(empty); }).find("no shapes"), std::string::npos);
  EXPECT_NE(ErrorOf([&] { ReadPolygonFile(directory_ / "missing.txt"); }).find("cannot open"),
            std::string::npos);
}

// A 6 × 4 pixel image, top row first: a dark frame round a white inside, one dark pixel at
// column 3 of the second row from the bottom.
const std::vector<std::uint8_t> kFramedImage{
    0, 0,   0,   0,   0,   0,  //
    0, 255, 255, 255, 255, 0,  //
    0, 255, 255, 40,  255, 0,  //
    0, 0,   0,   0,   0,   0,  //
};

void ExpectFramedWorld(const GridWorld& grid) {
  ASSERT_EQ(grid.width(), 6);
  ASSERT_EQ(grid.height(), 4);
  // Row 0 of the grid is the image's bottom row.
  EXPECT_TRUE(grid.occupied(0, 0));
  EXPECT_FALSE(grid.occupied(1, 2));
  EXPECT_TRUE(grid.occupied(3, 1));
  EXPECT_FALSE(grid.occupied(3, 2));
  // 0.5 m pixels: from (0.75, 1.25) along +x the post at column 3 begins at x = 1.5.
  EXPECT_NEAR(*grid.CastRay({0.75, 0.75}, Direction(0.0), 10.0), 0.75, 1e-12);
  EXPECT_NEAR(*grid.CastRay({0.75, 1.25}, Direction(0.0), 10.0), 1.75, 1e-12);
  EXPECT_NEAR(*grid.CastRay({0.75, 1.25}, Direction(kPi / 2), 10.0), 0.25, 1e-12);
}

TEST_F(WorldFilesTest, BinaryAndTextPgmImagesBecomeGrids) {
  std::string binary = "P5\n# made by a test\n6 4\n255\n";
  binary.append(kFramedImage.begin(), kFramedImage.end());
  ExpectFramedWorld(ReadOccupancyImage(Write("framed.pgm", binary), 0.5));
  std::string text = "P2\n6 4 255\n";
  for (const std::uint8_t pixel : kFramedImage) text += std::to_string(pixel) + " ";
  ExpectFramedWorld(ReadOccupancyImage(Write("framed_text.pgm", text), 0.5));
  // 16-bit: big-endian samples.
  std::string wide = "P5 6 4 65535\n";
  for (const std::uint8_t pixel : kFramedImage) {
    wide += static_cast<char>(pixel);
    wide += static_cast<char>(pixel);
  }
  ExpectFramedWorld(ReadOccupancyImage(Write("framed16.pgm", wide), 0.5));
}

TEST_F(WorldFilesTest, PngImagesBecomeGrids) {
  const std::filesystem::path path = directory_ / "framed.png";
  io::WritePngGray(path, 6, 4, kFramedImage);
  ExpectFramedWorld(ReadOccupancyImage(path, 0.5));
  const std::unique_ptr<World> world = ReadWorldFile(path, 0.5);
  EXPECT_NEAR(*world->CastRay({0.75, 0.75}, Direction(0.0), 10.0), 0.75, 1e-12);
}

TEST_F(WorldFilesTest, BadImagesAreReportedWithTheirFile) {
  const auto truncated = Write("truncated.pgm", "P5 6 4 255\nabc");
  EXPECT_NE(ErrorOf([&] { ReadOccupancyImage(truncated, 0.05); }).find("truncated"),
            std::string::npos);
  const auto not_pgm = Write("not.pgm", "P6 6 4 255\n");
  EXPECT_NE(ErrorOf([&] { ReadOccupancyImage(not_pgm, 0.05); }).find("not a PGM image"),
            std::string::npos);
  const auto not_png = Write("not.png", "hello");
  EXPECT_NE(ErrorOf([&] { ReadOccupancyImage(not_png, 0.05); }).find("not.png: not a readable PNG"),
            std::string::npos);
  const auto blank = Write("blank.pgm", "P2 2 1 255 255 255");
  EXPECT_NE(ErrorOf([&] { ReadOccupancyImage(blank, 0.05); }).find("no occupied"),
            std::string::npos);
}

TEST_F(WorldFilesTest, WaypointsAreXYLines) {
  const auto path = Write("tour.txt", "# start\n1 2\n3.5 2 # corner\n\n3.5 -1e-1\n");
  const std::vector<geometry::Point2> tour = ReadWaypoints(path);
  ASSERT_EQ(tour.size(), 3u);
  EXPECT_EQ(tour[2], (geometry::Point2{3.5, -0.1}));
  const auto bad = Write("bad_tour.txt", "1 2\n3 4 5\n");
  EXPECT_NE(ErrorOf([&] { ReadWaypoints(bad); }).find("bad_tour.txt:2: expected \"x y\""),
            std::string::npos);
  const auto lonely = Write("lonely.txt", "1 2\n");
  EXPECT_NE(ErrorOf([&] { ReadWaypoints(lonely); }).find("at least two waypoints"),
            std::string::npos);
}

}  // namespace
}  // namespace dgmap::sim
