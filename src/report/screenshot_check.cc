// report_screenshot_check SHOT.png: tells whether a browser's screenshot of a report shows the
// report with its pictures, not a blank or broken page. Reads the PNG with libpng and counts
// pixels of the colours only the pictures have: the map's unknown grey (map_server's 205) and the
// colours of the first run's trajectory and of the ground truth (report/pictures.h).
// Exit 0 when all are there, 1 with the counts otherwise.

#include <png.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

namespace {

struct Rgb {
  int r = 0, g = 0, b = 0;
};

Rgb Parse(const std::string& hex) {
  const long value = std::strtol(hex.c_str() + 1, nullptr, 16);
  return {int(value >> 16) & 0xFF, int(value >> 8) & 0xFF, int(value) & 0xFF};
}

bool Near(const Rgb& a, const Rgb& b, int tolerance) {
  return std::abs(a.r - b.r) <= tolerance && std::abs(a.g - b.g) <= tolerance &&
         std::abs(a.b - b.b) <= tolerance;
}

struct Image {
  int width = 0, height = 0;
  std::vector<Rgb> pixels;  // row-major
};

bool ReadPng(const char* path, Image& image) {
  png_image png{};
  png.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&png, path)) {
    std::fprintf(stderr, "%s: %s\n", path, png.message);
    return false;
  }
  png.format = PNG_FORMAT_RGB;
  std::vector<unsigned char> bytes(PNG_IMAGE_SIZE(png));
  if (!png_image_finish_read(&png, nullptr, bytes.data(), 0, nullptr)) {
    std::fprintf(stderr, "%s: %s\n", path, png.message);
    return false;
  }
  image.width = int(png.width);
  image.height = int(png.height);
  for (std::size_t i = 0; i + 2 < bytes.size(); i += 3) {
    image.pixels.push_back({bytes[i], bytes[i + 1], bytes[i + 2]});
  }
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: report_screenshot_check SHOT.png\n");
    return 2;
  }
  Image image;
  if (!ReadPng(argv[1], image)) return 1;

  std::map<int, std::size_t> histogram;
  std::size_t map_grey = 0, run_colour = 0, truth_colour = 0;
  const Rgb grey{205, 205, 205}, run = Parse("#1f77b4"), truth = Parse("#ff7f0e");
  for (const Rgb& p : image.pixels) {
    ++histogram[(p.r << 16) | (p.g << 8) | p.b];
    map_grey += Near(p, grey, 3) ? 1 : 0;
    run_colour += Near(p, run, 40) ? 1 : 0;
    truth_colour += Near(p, truth, 40) ? 1 : 0;
  }
  std::size_t most_common = 0;
  for (const auto& [colour, count] : histogram) most_common = std::max(most_common, count);
  const std::size_t total = image.pixels.size();

  // A blank page is one colour; a page whose pictures failed shows text on white but no grey map
  // and no coloured lines. The map pictures cover a good part of the first screen.
  const bool varied = histogram.size() >= 50 && most_common < total * 95 / 100;
  const bool has_map = map_grey >= total / 50;
  const bool has_lines = run_colour >= 200 && truth_colour >= 100;
  std::printf(
      "%s: %dx%d, %zu colours, most common %.1f%%, map grey %.1f%%, run colour %zu px, ground "
      "truth colour %zu px\n",
      argv[1], image.width, image.height, histogram.size(), 100.0 * most_common / total,
      100.0 * map_grey / total, run_colour, truth_colour);
  if (!varied) std::printf("FAIL: the screenshot is (nearly) uniform\n");
  if (!has_map) std::printf("FAIL: no map picture (too few pixels of the map's grey 205)\n");
  if (!has_lines) std::printf("FAIL: no trajectories (too few pixels of their colours)\n");
  return varied && has_map && has_lines ? 0 : 1;
}
