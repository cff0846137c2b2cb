#include "io/map_writer.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <png.h>

#include <sstream>
#include <string>
#include <vector>

#include "io/io_test_util.h"

namespace dgmap::io {
namespace {

using ::testing::HasSubstr;
using testing::ReadFile;
using testing::ScratchDirectory;

// Sets a cell's counts by adding hits and misses, as the filter does.
void SetCell(grid::OccupancyGrid& grid, grid::CellIndex index, int hits, int misses) {
  for (int i = 0; i < hits; ++i) grid.AddHit(grid.CellCenter(index));
  for (int i = 0; i < misses; ++i) grid.AddMiss(index);
}

// A 3 × 2 block of cells at x -1..1, y 4..5 (resolution 0.1):
//   y=5:  free (0/3)     unknown          free (1/5 = 0.2)
//   y=4:  occ (3/4)      free (1/4 = .25) occ (2/7 = 0.29)
grid::OccupancyGrid TinyGrid() {
  grid::GridOptions options;
  options.delta = 0.1;
  options.xmin = options.ymin = -1.0;
  options.xmax = options.ymax = 1.0;
  grid::OccupancyGrid grid(options);
  SetCell(grid, {-1, 4}, 3, 1);
  SetCell(grid, {0, 4}, 1, 3);
  SetCell(grid, {1, 4}, 2, 5);
  SetCell(grid, {-1, 5}, 0, 3);
  SetCell(grid, {1, 5}, 1, 4);
  return grid;
}

TEST(ClassifyMap, ThresholdsAndCropAsSlamGmapping) {
  MapWriteOptions options;
  options.margin_cells = 1;
  const ClassifiedMap map = ClassifyMap(TinyGrid(), options);
  ASSERT_EQ(map.width, 5);
  ASSERT_EQ(map.height, 4);
  EXPECT_DOUBLE_EQ(map.resolution, 0.1);
  EXPECT_NEAR(map.origin.x, -0.2, 1e-12);
  EXPECT_NEAR(map.origin.y, 0.3, 1e-12);
  // Row 0 = min y; the margin is unknown.
  EXPECT_EQ(map.at(0, 0), ClassifiedMap::kUnknown);
  EXPECT_EQ(map.at(1, 1), ClassifiedMap::kOccupied);  // 0.75
  EXPECT_EQ(map.at(2, 1), ClassifiedMap::kFree);      // 0.25 is not > 0.25
  EXPECT_EQ(map.at(3, 1), ClassifiedMap::kOccupied);  // 0.29
  EXPECT_EQ(map.at(1, 2), ClassifiedMap::kFree);      // 0.0
  EXPECT_EQ(map.at(2, 2), ClassifiedMap::kUnknown);   // never visited
  EXPECT_EQ(map.at(3, 2), ClassifiedMap::kFree);      // 0.2
  EXPECT_EQ(map.at(4, 3), ClassifiedMap::kUnknown);

  options.occ_thresh = 0.1;
  const ClassifiedMap strict = ClassifyMap(TinyGrid(), options);
  EXPECT_EQ(strict.at(2, 1), ClassifiedMap::kOccupied);
  EXPECT_EQ(strict.at(3, 2), ClassifiedMap::kOccupied);
  EXPECT_EQ(strict.at(1, 2), ClassifiedMap::kFree);
}

TEST(ClassifyMap, EmptyGridGivesAnUnknownSquare) {
  const ClassifiedMap map = ClassifyMap(grid::OccupancyGrid{}, MapWriteOptions{});
  EXPECT_EQ(map.width, 10);
  EXPECT_EQ(map.height, 10);
  for (const std::int8_t value : map.occupancy) EXPECT_EQ(value, ClassifiedMap::kUnknown);
}

// Reads an 8-bit PNG with libpng's simplified API; format PNG_FORMAT_GRAY or PNG_FORMAT_RGB.
std::vector<std::uint8_t> ReadPng(const std::filesystem::path& path, png_uint_32 format, int& width,
                                  int& height) {
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&image, path.c_str())) {
    ADD_FAILURE() << "libpng: " << image.message;
    return {};
  }
  image.format = format;
  std::vector<std::uint8_t> pixels(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, pixels.data(), 0, nullptr)) {
    ADD_FAILURE() << "libpng: " << image.message;
  }
  width = static_cast<int>(image.width);
  height = static_cast<int>(image.height);
  return pixels;
}

TEST(WriteMapFiles, WritesPgmYamlAndPngAsMapServerExpects) {
  ScratchDirectory directory;
  MapWriteOptions options;
  options.margin_cells = 1;
  const MapFiles files = WriteMapFiles(TinyGrid(), directory.path(), options);
  EXPECT_EQ(files.pgm, directory / "map.pgm");
  EXPECT_EQ(files.yaml, directory / "map.yaml");
  EXPECT_EQ(files.png, directory / "map.png");

  const std::string pgm = ReadFile(files.pgm);
  std::istringstream header(pgm);
  std::string magic, comment;
  int width = 0, height = 0, max_value = 0;
  std::getline(header, magic);
  std::getline(header, comment);
  header >> width >> height >> max_value;
  header.get();  // the single whitespace byte before the pixels
  EXPECT_EQ(magic, "P5");
  EXPECT_EQ(comment[0], '#');
  ASSERT_EQ(width, 5);
  ASSERT_EQ(height, 4);
  EXPECT_EQ(max_value, 255);
  const std::string pixels = pgm.substr(static_cast<std::size_t>(header.tellg()));
  ASSERT_EQ(pixels.size(), 20u);
  // Row 0 is the top (max y): the margin row, then y=5, then y=4, then the bottom margin.
  const std::vector<std::uint8_t> expected = {205, 205, 205, 205, 205,  //
                                              205, 254, 205, 254, 205,  //
                                              205, 0,   254, 0,   205,  //
                                              205, 205, 205, 205, 205};
  EXPECT_EQ(std::vector<std::uint8_t>(pixels.begin(), pixels.end()), expected);

  EXPECT_EQ(ReadFile(files.yaml),
            "image: map.pgm\n"
            "resolution: 0.1\n"
            "origin: [-0.2, 0.30000000000000004, 0.0]\n"
            "negate: 0\n"
            "occupied_thresh: 0.65\n"
            "free_thresh: 0.196\n");

  int png_width = 0, png_height = 0;
  EXPECT_EQ(ReadPng(files.png, PNG_FORMAT_GRAY, png_width, png_height), expected);
  EXPECT_EQ(png_width, 5);
  EXPECT_EQ(png_height, 4);
}

TEST(WriteMapFiles, PrefixNamesTheFiles) {
  ScratchDirectory directory;
  MapWriteOptions options;
  options.write_png = false;
  const MapFiles files = WriteMapFiles(TinyGrid(), directory / "maps" / "run1.yaml", options);
  EXPECT_EQ(files.pgm, directory / "maps" / "run1.pgm");
  EXPECT_TRUE(files.png.empty());
  EXPECT_TRUE(std::filesystem::exists(directory / "maps" / "run1.pgm"));
  EXPECT_FALSE(std::filesystem::exists(directory / "maps" / "run1.png"));
  EXPECT_THAT(ReadFile(directory / "maps" / "run1.yaml"), HasSubstr("image: run1.pgm\n"));
}

TEST(WritePngRgb, WritesAReadableImage) {
  ScratchDirectory directory;
  const std::vector<std::uint8_t> rgb = {255, 0,  0,  0,  255, 0,  0,  0,  255,  //
                                         10,  20, 30, 40, 50,  60, 70, 80, 90};
  WritePngRgb(directory / "overlay.png", 3, 2, rgb);
  int width = 0, height = 0;
  EXPECT_EQ(ReadPng(directory / "overlay.png", PNG_FORMAT_RGB, width, height), rgb);
  EXPECT_EQ(width, 3);
  EXPECT_EQ(height, 2);
  EXPECT_THROW(WritePngRgb(directory / "bad.png", 3, 3, rgb), std::invalid_argument);
  EXPECT_THROW(WritePngRgb(directory / "missing" / "x.png", 3, 2, rgb), std::runtime_error);
}

}  // namespace
}  // namespace dgmap::io
