#pragma once
// Writes occupancy grids as map_server maps (PGM + YAML, plus a PNG), and RGB images as PNG.

#include <cstdint>
#include <filesystem>
#include <span>
#include <vector>

#include "geometry/pose.h"
#include "grid/occupancy_grid.h"

namespace dgmap::io {

struct MapWriteOptions {
  // A visited cell is occupied when hits / visits > occ_thresh, free otherwise; a cell never
  // visited is unknown (slam_gmapping's occ_thresh and classification).
  double occ_thresh = 0.25;
  // Unknown cells kept around the visited ones when cropping.
  int margin_cells = 5;
  // Written into the YAML for map_server, which classifies the pixels back with them (its
  // defaults; the PGM values below are chosen to land on the right side of them).
  double occupied_thresh = 0.65;
  double free_thresh = 0.196;
  bool write_png = true;
};

// A grid classified into occupied / free / unknown, cropped to its visited cells plus the margin.
struct ClassifiedMap {
  static constexpr std::int8_t kUnknown = -1;
  static constexpr std::int8_t kFree = 0;
  static constexpr std::int8_t kOccupied = 100;

  int width = 0;
  int height = 0;
  double resolution = 0.0;
  // World position of the lower-left corner of cell (0, 0) (nav_msgs/MapMetaData origin).
  geometry::Point2 origin;
  // Row-major, row 0 = min y, values kUnknown / kFree / kOccupied, as nav_msgs/OccupancyGrid data.
  std::vector<std::int8_t> occupancy;

  std::int8_t at(int x, int y) const { return occupancy[static_cast<std::size_t>(y) * width + x]; }
};

// An empty grid gives a small all-unknown map around the origin, so that consumers always get a
// valid image.
ClassifiedMap ClassifyMap(const grid::OccupancyGrid& map, const MapWriteOptions& options = {});

struct MapFiles {
  std::filesystem::path pgm;
  std::filesystem::path yaml;
  std::filesystem::path png;  // empty when not written
};

// `stem_dir_or_prefix`: an existing directory or a path ending in '/' gets DIR/map.pgm, map.yaml
// and map.png; anything else is a prefix: "out/run1" gets out/run1.pgm, .yaml, .png (a trailing
// .pgm/.yaml/.png is dropped first). PGM: binary P5, occupied 0, free 254, unknown 205, row 0 =
// max y (map_server's layout); PNG: the same grey pixels; YAML: image, resolution, origin, negate
// 0, occupied_thresh, free_thresh. Each file is written atomically (temporary file + rename).
// Throws std::runtime_error naming the path on failure.
MapFiles WriteMapFiles(const grid::OccupancyGrid& map,
                       const std::filesystem::path& stem_dir_or_prefix,
                       const MapWriteOptions& options = {});
MapFiles WriteMapFiles(const ClassifiedMap& map, const std::filesystem::path& stem_dir_or_prefix,
                       const MapWriteOptions& options = {});

// The map's pixels as map_server greys, row 0 = max y.
std::vector<std::uint8_t> MapServerPixels(const ClassifiedMap& map);

// An 8-bit RGB PNG; `rgb` holds width × height × 3 bytes, row 0 = top row of the image.
// Written atomically; throws std::runtime_error naming the path on failure.
void WritePngRgb(const std::filesystem::path& path, int width, int height,
                 std::span<const std::uint8_t> rgb);
// An 8-bit greyscale PNG, likewise.
void WritePngGray(const std::filesystem::path& path, int width, int height,
                  std::span<const std::uint8_t> gray);

}  // namespace dgmap::io
