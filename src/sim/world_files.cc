#include "sim/world_files.h"

#include <png.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <string_view>

#include "io/log.h"

namespace dgmap::sim {
namespace {

using geometry::Point2;

std::string Where(const std::filesystem::path& path, std::size_t line) {
  return path.string() + ":" + std::to_string(line);
}

std::ifstream OpenText(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw io::InputError(path.string() + ": cannot open");
  return in;
}

// The whitespace-separated fields of a line, with any '#' comment removed.
std::vector<std::string_view> Fields(std::string_view line) {
  line = line.substr(0, line.find('#'));
  std::vector<std::string_view> fields;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    const std::size_t start = i;
    while (i < line.size() && !std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    if (i > start) fields.push_back(line.substr(start, i - start));
  }
  return fields;
}

double ParseCoordinate(std::string_view field, const std::string& where, std::string_view what) {
  double value = 0.0;
  const auto [end, error] = std::from_chars(field.data(), field.data() + field.size(), value);
  if (error != std::errc() || end != field.data() + field.size() || !std::isfinite(value)) {
    throw io::InputError(where + ": " + std::string(what) + ": '" + std::string(field) +
                         "' is not a number");
  }
  return value;
}

// Points from fields [first, end) taken as x y pairs.
std::vector<Point2> ParsePoints(const std::vector<std::string_view>& fields, std::size_t first,
                                const std::string& where) {
  if ((fields.size() - first) % 2 != 0) {
    throw io::InputError(where + ": " + std::string(fields[0]) + ": odd number of coordinates (" +
                         std::to_string(fields.size() - first) + "), expected x y pairs");
  }
  std::vector<Point2> points;
  for (std::size_t i = first; i + 1 < fields.size(); i += 2) {
    points.push_back(
        {ParseCoordinate(fields[i], where, "x"), ParseCoordinate(fields[i + 1], where, "y")});
  }
  return points;
}

std::vector<std::uint8_t> FlipRows(const std::vector<std::uint8_t>& top_down, int width,
                                   int height) {
  // Images store the top row first; the grid keeps row 0 at the bottom (smallest y).
  std::vector<std::uint8_t> bottom_up(top_down.size());
  for (int row = 0; row < height; ++row) {
    std::copy_n(top_down.begin() + static_cast<std::ptrdiff_t>(row) * width, width,
                bottom_up.begin() + static_cast<std::ptrdiff_t>(height - 1 - row) * width);
  }
  return bottom_up;
}

// Occupied (1) / free (0) per pixel, top row first.
std::vector<std::uint8_t> ReadPng(const std::filesystem::path& path, int& width, int& height) {
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&image, path.c_str())) {
    throw io::InputError(path.string() + ": not a readable PNG (" + image.message + ")");
  }
  image.format = PNG_FORMAT_GRAY;
  std::vector<std::uint8_t> gray(PNG_IMAGE_SIZE(image));
  // Transparent pixels are composed onto white: free space.
  const png_color white{255, 255, 255};
  if (!png_image_finish_read(&image, &white, gray.data(), 0, nullptr)) {
    const std::string message = image.message;
    png_image_free(&image);
    throw io::InputError(path.string() + ": PNG decoding failed (" + message + ")");
  }
  width = static_cast<int>(image.width);
  height = static_cast<int>(image.height);
  for (std::uint8_t& pixel : gray) pixel = pixel < 128 ? 1 : 0;
  return gray;
}

std::vector<std::uint8_t> ReadPgm(const std::filesystem::path& path, int& width, int& height) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw io::InputError(path.string() + ": cannot open");
  const std::string bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  std::size_t at = 0;
  // Header tokens are separated by whitespace and may be interleaved with '#' comments.
  const auto token = [&]() {
    while (at < bytes.size()) {
      if (bytes[at] == '#') {
        while (at < bytes.size() && bytes[at] != '\n') ++at;
      } else if (std::isspace(static_cast<unsigned char>(bytes[at]))) {
        ++at;
      } else {
        break;
      }
    }
    const std::size_t start = at;
    while (at < bytes.size() && !std::isspace(static_cast<unsigned char>(bytes[at]))) ++at;
    return std::string_view(bytes).substr(start, at - start);
  };
  const auto number = [&](std::string_view what) {
    const std::string_view field = token();
    long value = 0;
    const auto [end, error] = std::from_chars(field.data(), field.data() + field.size(), value);
    if (error != std::errc() || end != field.data() + field.size() || value <= 0 || value > 65535) {
      throw io::InputError(path.string() + ": PGM header: " + std::string(what) + " '" +
                           std::string(field) + "' is not a positive integer up to 65535");
    }
    return static_cast<int>(value);
  };
  const std::string_view magic = token();
  if (magic != "P5" && magic != "P2") {
    throw io::InputError(path.string() + ": not a PGM image (magic '" + std::string(magic) +
                         "', expected P5 or P2)");
  }
  width = number("width");
  height = number("height");
  const int max_value = number("maxval");
  const std::size_t pixels = static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  std::vector<std::uint8_t> occupied(pixels);
  const auto classify = [&](int value) {
    return static_cast<std::uint8_t>(2 * value < max_value ? 1 : 0);
  };
  if (magic == "P2") {
    for (std::size_t i = 0; i < pixels; ++i) {
      const std::string_view field = token();
      int value = 0;
      const auto [end, error] = std::from_chars(field.data(), field.data() + field.size(), value);
      if (error != std::errc() || end != field.data() + field.size() || value < 0 ||
          value > max_value) {
        throw io::InputError(path.string() + ": pixel " + std::to_string(i) + ": '" +
                             std::string(field) + "' is not a grey value up to " +
                             std::to_string(max_value));
      }
      occupied[i] = classify(value);
    }
    return occupied;
  }
  ++at;  // the single whitespace byte that ends a binary PGM header
  const std::size_t bytes_per_pixel = max_value > 255 ? 2 : 1;
  if (bytes.size() < at + pixels * bytes_per_pixel) {
    throw io::InputError(path.string() + ": PGM data truncated: " +
                         std::to_string(bytes.size() - std::min(at, bytes.size())) + " bytes for " +
                         std::to_string(pixels) + " pixels");
  }
  for (std::size_t i = 0; i < pixels; ++i) {
    const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(bytes[at + k]); };
    const int value = bytes_per_pixel == 2 ? (byte(2 * i) << 8) | byte(2 * i + 1) : byte(i);
    occupied[i] = classify(value);
  }
  return occupied;
}

std::string Lowercase(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return text;
}

}  // namespace

std::vector<Segment> ReadPolygonFile(const std::filesystem::path& path) {
  std::ifstream in = OpenText(path);
  std::vector<Segment> segments;
  std::string line;
  for (std::size_t number = 1; std::getline(in, line); ++number) {
    const std::vector<std::string_view> fields = Fields(line);
    if (fields.empty()) continue;
    const std::string where = Where(path, number);
    if (fields[0] != "polygon" && fields[0] != "polyline" && fields[0] != "box") {
      throw io::InputError(where + ": unknown shape '" + std::string(fields[0]) +
                           "' (expected polygon, polyline or box)");
    }
    const std::vector<Point2> points = ParsePoints(fields, 1, where);
    if (fields[0] == "polygon" || fields[0] == "polyline") {
      const bool closed = fields[0] == "polygon";
      const std::size_t needed = closed ? 3 : 2;
      if (points.size() < needed) {
        throw io::InputError(where + ": " + std::string(fields[0]) + " needs at least " +
                             std::to_string(needed) + " points, has " +
                             std::to_string(points.size()));
      }
      for (std::size_t i = 0; i + 1 < points.size(); ++i)
        segments.push_back({points[i], points[i + 1]});
      if (closed) segments.push_back({points.back(), points.front()});
    } else {  // box
      if (points.size() != 2) {
        throw io::InputError(where + ": box needs xmin ymin xmax ymax, has " +
                             std::to_string(fields.size() - 1) + " numbers");
      }
      const Point2 low = points[0];
      const Point2 high = points[1];
      if (!(low.x < high.x && low.y < high.y)) {
        throw io::InputError(where + ": box: xmin < xmax and ymin < ymax required");
      }
      segments.push_back({{low.x, low.y}, {high.x, low.y}});
      segments.push_back({{high.x, low.y}, {high.x, high.y}});
      segments.push_back({{high.x, high.y}, {low.x, high.y}});
      segments.push_back({{low.x, high.y}, {low.x, low.y}});
    }
  }
  if (segments.empty()) throw io::InputError(path.string() + ": no shapes");
  return segments;
}

GridWorld ReadOccupancyImage(const std::filesystem::path& path, double resolution) {
  if (!(resolution > 0.0)) {
    throw io::InputError(path.string() + ": resolution must be positive, got " +
                         std::to_string(resolution));
  }
  int width = 0;
  int height = 0;
  const std::string extension = Lowercase(path.extension().string());
  std::vector<std::uint8_t> top_down =
      extension == ".png" ? ReadPng(path, width, height) : ReadPgm(path, width, height);
  if (std::find(top_down.begin(), top_down.end(), 1) == top_down.end()) {
    throw io::InputError(path.string() + ": no occupied (dark) pixel");
  }
  return GridWorld(FlipRows(top_down, width, height), width, height, resolution);
}

std::unique_ptr<World> ReadWorldFile(const std::filesystem::path& path, double resolution) {
  const std::string extension = Lowercase(path.extension().string());
  if (extension == ".png" || extension == ".pgm") {
    return std::make_unique<GridWorld>(ReadOccupancyImage(path, resolution));
  }
  return std::make_unique<SegmentWorld>(ReadPolygonFile(path));
}

std::vector<Point2> ReadWaypoints(const std::filesystem::path& path) {
  std::ifstream in = OpenText(path);
  std::vector<Point2> waypoints;
  std::string line;
  for (std::size_t number = 1; std::getline(in, line); ++number) {
    const std::vector<std::string_view> fields = Fields(line);
    if (fields.empty()) continue;
    const std::string where = Where(path, number);
    if (fields.size() != 2) {
      throw io::InputError(where + ": expected \"x y\", found " + std::to_string(fields.size()) +
                           " fields");
    }
    waypoints.push_back(
        {ParseCoordinate(fields[0], where, "x"), ParseCoordinate(fields[1], where, "y")});
  }
  if (waypoints.size() < 2) {
    throw io::InputError(path.string() + ": a tour needs at least two waypoints, found " +
                         std::to_string(waypoints.size()));
  }
  return waypoints;
}

}  // namespace dgmap::sim
