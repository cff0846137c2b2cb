#pragma once
// A map picture with its placement in the world, as map_server's YAML describes it, for drawing
// trajectories over it.

#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include "geometry/pose.h"

namespace dgmap::eval {

struct MapImage {
  std::vector<std::uint8_t> png;  // the picture as PNG bytes, ready to embed
  int width = 0;                  // pixels
  int height = 0;
  double resolution = 0.05;  // metres per pixel
  geometry::Pose2 origin;    // world pose of the picture's lower-left corner (map_server origin)
};

// Loads a PNG (kept byte for byte) or a PGM (P5 or P2, converted to PNG). Throws io::InputError.
MapImage LoadMapImage(const std::filesystem::path& image, double resolution,
                      const geometry::Pose2& origin);

// Reads a map_server YAML file (image, resolution, origin; negate, occupied_thresh, free_thresh
// and mode are accepted and ignored) and the image it names, relative to the YAML's folder. An
// unknown key is an error.
MapImage ReadMapYaml(const std::filesystem::path& yaml);

std::string Base64(std::span<const std::uint8_t> bytes);

}  // namespace dgmap::eval
