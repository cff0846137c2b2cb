#include "io/map_writer.h"

#include <png.h>

#include <algorithm>
#include <charconv>
#include <limits>
#include <stdexcept>
#include <string>
#include <system_error>

#include "io/atomic_file.h"

namespace dgmap::io {
namespace {

// map_server's trinary reading of a pixel v with negate 0 is p = (255 - v) / 255: occupied if
// p > occupied_thresh, free if p < free_thresh, unknown otherwise. 205 gives p = 0.196 08, just
// above free_thresh 0.196: the value map_saver writes for unknown.
constexpr std::uint8_t kOccupiedGrey = 0;
constexpr std::uint8_t kFreeGrey = 254;
constexpr std::uint8_t kUnknownGrey = 205;

std::int8_t Classify(const grid::Cell* cell, double occ_thresh) {
  if (cell == nullptr || cell->visits == 0) return ClassifiedMap::kUnknown;
  return cell->value() > occ_thresh ? ClassifiedMap::kOccupied : ClassifiedMap::kFree;
}

// The shortest text that reads back as the same double, always with a decimal point so that YAML
// readers see a float.
std::string YamlNumber(double value) {
  char text[64];
  const auto result = std::to_chars(text, text + sizeof(text), value);
  std::string number(text, result.ptr);
  if (number.find_first_of(".eEni") == std::string::npos) number += ".0";
  return number;
}

void WritePng(const std::filesystem::path& path, int width, int height,
              std::span<const std::uint8_t> pixels, bool rgb) {
  const std::size_t channels = rgb ? 3 : 1;
  if (width <= 0 || height <= 0 ||
      pixels.size() !=
          static_cast<std::size_t>(width) * static_cast<std::size_t>(height) * channels) {
    throw std::invalid_argument("cannot write " + path.string() + ": " + std::to_string(width) +
                                " × " + std::to_string(height) + " image with " +
                                std::to_string(pixels.size()) + " bytes of pixels");
  }
  // libpng's simplified API reports errors by return value, not longjmp, and writes to memory, so
  // the bytes go through AtomicFile like every other output.
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  image.width = static_cast<png_uint_32>(width);
  image.height = static_cast<png_uint_32>(height);
  image.format = rgb ? PNG_FORMAT_RGB : PNG_FORMAT_GRAY;
  png_alloc_size_t bytes = 0;
  if (!png_image_write_to_memory(&image, nullptr, &bytes, 0, pixels.data(), 0, nullptr)) {
    const std::string message = image.message;
    png_image_free(&image);
    throw std::runtime_error("cannot write " + path.string() + ": libpng: " + message);
  }
  std::string encoded(bytes, '\0');
  if (!png_image_write_to_memory(&image, encoded.data(), &bytes, 0, pixels.data(), 0, nullptr)) {
    const std::string message = image.message;
    png_image_free(&image);
    throw std::runtime_error("cannot write " + path.string() + ": libpng: " + message);
  }
  png_image_free(&image);
  encoded.resize(bytes);
  AtomicFile file(path);
  file.Write(encoded);
  file.Commit();
}

}  // namespace

ClassifiedMap ClassifyMap(const grid::OccupancyGrid& map, const MapWriteOptions& options) {
  // Tight bounds of the visited cells, found by scanning only the allocated patches.
  int min_x = std::numeric_limits<int>::max(), min_y = std::numeric_limits<int>::max();
  int max_x = std::numeric_limits<int>::min(), max_y = std::numeric_limits<int>::min();
  for (int py = map.origin_y(); py < map.origin_y() + map.height(); ++py) {
    for (int px = map.origin_x(); px < map.origin_x() + map.width(); ++px) {
      const grid::Patch* patch = map.FindPatch(px, py);
      if (patch == nullptr) continue;
      for (int ly = 0; ly < grid::kPatchSize; ++ly) {
        for (int lx = 0; lx < grid::kPatchSize; ++lx) {
          if (patch->at(lx, ly).visits == 0) continue;
          const int x = px * grid::kPatchSize + lx;
          const int y = py * grid::kPatchSize + ly;
          min_x = std::min(min_x, x);
          max_x = std::max(max_x, x);
          min_y = std::min(min_y, y);
          max_y = std::max(max_y, y);
        }
      }
    }
  }
  const int margin = std::max(0, options.margin_cells);
  if (min_x > max_x) {
    // Nothing visited yet: an all-unknown square around the origin.
    min_x = min_y = 0;
    max_x = max_y = -1;
  }
  ClassifiedMap result;
  result.resolution = map.resolution();
  const int first_x = min_x - margin;
  const int first_y = min_y - margin;
  result.width = std::max(1, max_x - min_x + 1 + 2 * margin);
  result.height = std::max(1, max_y - min_y + 1 + 2 * margin);
  result.origin = {first_x * map.resolution(), first_y * map.resolution()};
  result.occupancy.resize(static_cast<std::size_t>(result.width) * result.height);
  for (int y = 0; y < result.height; ++y) {
    for (int x = 0; x < result.width; ++x) {
      result.occupancy[static_cast<std::size_t>(y) * result.width + x] =
          Classify(map.Find({first_x + x, first_y + y}), options.occ_thresh);
    }
  }
  return result;
}

std::vector<std::uint8_t> MapServerPixels(const ClassifiedMap& map) {
  std::vector<std::uint8_t> pixels(map.occupancy.size());
  for (int y = 0; y < map.height; ++y) {
    const int row = map.height - 1 - y;  // image row 0 is the top: max y
    for (int x = 0; x < map.width; ++x) {
      const std::int8_t value = map.at(x, y);
      pixels[static_cast<std::size_t>(row) * map.width + x] =
          value == ClassifiedMap::kOccupied ? kOccupiedGrey
          : value == ClassifiedMap::kFree   ? kFreeGrey
                                            : kUnknownGrey;
    }
  }
  return pixels;
}

MapFiles WriteMapFiles(const grid::OccupancyGrid& map,
                       const std::filesystem::path& stem_dir_or_prefix,
                       const MapWriteOptions& options) {
  return WriteMapFiles(ClassifyMap(map, options), stem_dir_or_prefix, options);
}

MapFiles WriteMapFiles(const ClassifiedMap& map, const std::filesystem::path& stem_dir_or_prefix,
                       const MapWriteOptions& options) {
  std::filesystem::path directory;
  std::string stem;
  std::error_code error;
  if (stem_dir_or_prefix.filename().empty() ||
      std::filesystem::is_directory(stem_dir_or_prefix, error)) {
    directory = stem_dir_or_prefix;
    stem = "map";
  } else {
    std::filesystem::path prefix = stem_dir_or_prefix;
    const std::string extension = prefix.extension().string();
    if (extension == ".pgm" || extension == ".yaml" || extension == ".png")
      prefix.replace_extension();
    directory = prefix.parent_path();
    stem = prefix.filename().string();
  }
  if (!directory.empty() && !std::filesystem::create_directories(directory, error) && error) {
    throw std::runtime_error("cannot write map files to " + directory.string() + ": " +
                             error.message());
  }
  MapFiles files;
  files.pgm = directory / (stem + ".pgm");
  files.yaml = directory / (stem + ".yaml");

  const std::vector<std::uint8_t> pixels = MapServerPixels(map);
  {
    AtomicFile pgm(files.pgm);
    pgm.Write("P5\n# dgmap map, resolution " + YamlNumber(map.resolution) + " m/cell\n" +
              std::to_string(map.width) + " " + std::to_string(map.height) + "\n255\n");
    pgm.Write({reinterpret_cast<const char*>(pixels.data()), pixels.size()});
    pgm.Commit();
  }
  if (options.write_png) {
    files.png = directory / (stem + ".png");
    WritePngGray(files.png, map.width, map.height, pixels);
  }
  // The YAML last: whoever sees it finds the image it names complete.
  AtomicFile yaml(files.yaml);
  yaml.Write("image: " + files.pgm.filename().string() + "\n" +
             "resolution: " + YamlNumber(map.resolution) + "\n" + "origin: [" +
             YamlNumber(map.origin.x) + ", " + YamlNumber(map.origin.y) + ", 0.0]\n" +
             "negate: 0\n" + "occupied_thresh: " + YamlNumber(options.occupied_thresh) + "\n" +
             "free_thresh: " + YamlNumber(options.free_thresh) + "\n");
  yaml.Commit();
  return files;
}

void WritePngRgb(const std::filesystem::path& path, int width, int height,
                 std::span<const std::uint8_t> rgb) {
  WritePng(path, width, height, rgb, true);
}

void WritePngGray(const std::filesystem::path& path, int width, int height,
                  std::span<const std::uint8_t> gray) {
  WritePng(path, width, height, gray, false);
}

}  // namespace dgmap::io
