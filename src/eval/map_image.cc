#include "eval/map_image.h"

#include <png.h>
#include <yaml-cpp/yaml.h>

#include <cctype>
#include <fstream>
#include <iterator>
#include <set>

#include "io/log.h"

namespace dgmap::eval {
namespace {

std::vector<std::uint8_t> ReadFileBytes(const std::filesystem::path& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw io::InputError(path.string() + ": cannot open");
  return {std::istreambuf_iterator<char>(file), std::istreambuf_iterator<char>()};
}

bool IsPng(std::span<const std::uint8_t> bytes) {
  static constexpr std::uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  return bytes.size() >= 8 && std::equal(kSignature, kSignature + 8, bytes.begin());
}

std::uint32_t BigEndian32(std::span<const std::uint8_t> bytes, std::size_t at) {
  return (std::uint32_t{bytes[at]} << 24) | (std::uint32_t{bytes[at + 1]} << 16) |
         (std::uint32_t{bytes[at + 2]} << 8) | std::uint32_t{bytes[at + 3]};
}

// The size from the IHDR chunk, which the PNG format puts first; no need to decode the pixels.
void ReadPngSize(const std::filesystem::path& path, MapImage& map) {
  const std::span<const std::uint8_t> bytes = map.png;
  const bool has_header = bytes.size() >= 24 && bytes[12] == 'I' && bytes[13] == 'H' &&
                          bytes[14] == 'D' && bytes[15] == 'R';
  if (!has_header) throw io::InputError(path.string() + ": PNG without an IHDR header");
  map.width = static_cast<int>(BigEndian32(bytes, 16));
  map.height = static_cast<int>(BigEndian32(bytes, 20));
  if (map.width <= 0 || map.height <= 0) {
    throw io::InputError(path.string() + ": PNG with an empty or oversized picture");
  }
}

// Reads the PGM header's numbers and comments; `position` ends one past the last one.
class PgmHeader {
 public:
  PgmHeader(const std::filesystem::path& path, std::span<const std::uint8_t> bytes)
      : path_(path), bytes_(bytes) {}

  long Number(const char* what) {
    SkipWhitespaceAndComments();
    long value = 0;
    std::size_t digits = 0;
    while (position_ < bytes_.size() && std::isdigit(bytes_[position_]) && digits < 9) {
      value = value * 10 + (bytes_[position_++] - '0');
      ++digits;
    }
    if (digits == 0) throw io::InputError(path_.string() + ": PGM header: bad " + what);
    return value;
  }
  std::size_t position() const { return position_; }
  void Skip(std::size_t count) { position_ += count; }

 private:
  void SkipWhitespaceAndComments() {
    while (position_ < bytes_.size()) {
      if (bytes_[position_] == '#') {
        while (position_ < bytes_.size() && bytes_[position_] != '\n') ++position_;
      } else if (std::isspace(bytes_[position_])) {
        ++position_;
      } else {
        break;
      }
    }
  }

  const std::filesystem::path& path_;
  std::span<const std::uint8_t> bytes_;
  std::size_t position_ = 0;
};

std::vector<std::uint8_t> EncodeGrayPng(const std::filesystem::path& path,
                                        const std::vector<std::uint8_t>& pixels, int width,
                                        int height) {
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  image.width = static_cast<png_uint_32>(width);
  image.height = static_cast<png_uint_32>(height);
  image.format = PNG_FORMAT_GRAY;
  png_alloc_size_t size = 0;
  if (!png_image_write_to_memory(&image, nullptr, &size, 0, pixels.data(), 0, nullptr)) {
    throw io::InputError(path.string() + ": cannot convert to PNG: " + image.message);
  }
  std::vector<std::uint8_t> png(size);
  if (!png_image_write_to_memory(&image, png.data(), &size, 0, pixels.data(), 0, nullptr)) {
    throw io::InputError(path.string() + ": cannot convert to PNG: " + image.message);
  }
  png.resize(size);
  return png;
}

// PGM as map_server and GMapping's map_saver write it (P5), or its ASCII variant (P2).
void ReadPgm(const std::filesystem::path& path, std::span<const std::uint8_t> bytes,
             MapImage& map) {
  const bool binary = bytes[1] == '5';
  PgmHeader header(path, bytes);
  header.Skip(2);
  const long width = header.Number("width");
  const long height = header.Number("height");
  const long max_value = header.Number("maximum value");
  if (width <= 0 || height <= 0 || max_value <= 0 || max_value > 65535 ||
      width * height > (1L << 30)) {
    throw io::InputError(path.string() + ": PGM header: bad size or maximum value");
  }
  const std::size_t count = static_cast<std::size_t>(width * height);
  std::vector<std::uint8_t> pixels(count);
  const auto to_8_bit = [max_value](long value) {
    return static_cast<std::uint8_t>(std::min(value, max_value) * 255 / max_value);
  };
  if (binary) {
    header.Skip(1);  // exactly one whitespace byte separates the header from the pixels
    const std::size_t bytes_per_pixel = max_value > 255 ? 2 : 1;
    if (bytes.size() < header.position() + count * bytes_per_pixel) {
      throw io::InputError(path.string() + ": PGM shorter than its header says");
    }
    const std::uint8_t* data = bytes.data() + header.position();
    for (std::size_t i = 0; i < count; ++i) {
      const long value = bytes_per_pixel == 1 ? data[i] : (data[2 * i] << 8) | data[2 * i + 1];
      pixels[i] = to_8_bit(value);
    }
  } else {
    for (std::size_t i = 0; i < count; ++i) pixels[i] = to_8_bit(header.Number("pixel"));
  }
  map.width = static_cast<int>(width);
  map.height = static_cast<int>(height);
  map.png = EncodeGrayPng(path, pixels, map.width, map.height);
}

}  // namespace

MapImage LoadMapImage(const std::filesystem::path& image, double resolution,
                      const geometry::Pose2& origin) {
  if (!(resolution > 0.0)) {
    throw io::InputError(image.string() + ": map resolution must be positive");
  }
  MapImage map;
  map.resolution = resolution;
  map.origin = origin;
  std::vector<std::uint8_t> bytes = ReadFileBytes(image);
  if (IsPng(bytes)) {
    map.png = std::move(bytes);
    ReadPngSize(image, map);
  } else if (bytes.size() >= 2 && bytes[0] == 'P' && (bytes[1] == '5' || bytes[1] == '2')) {
    ReadPgm(image, bytes, map);
  } else {
    throw io::InputError(image.string() + ": neither a PNG nor a PGM picture");
  }
  return map;
}

MapImage ReadMapYaml(const std::filesystem::path& yaml) {
  static const std::set<std::string> kIgnoredKeys = {"negate", "occupied_thresh", "free_thresh",
                                                     "mode"};
  std::filesystem::path image;
  double resolution = 0.0;
  geometry::Pose2 origin;
  try {
    const YAML::Node root = YAML::LoadFile(yaml.string());
    if (!root.IsMap()) throw io::InputError(yaml.string() + ": not a YAML mapping");
    for (const auto& entry : root) {
      const std::string key = entry.first.as<std::string>();
      const std::string where = yaml.string() + ":" + std::to_string(entry.first.Mark().line + 1);
      if (key == "image") {
        image = entry.second.as<std::string>();
      } else if (key == "resolution") {
        resolution = entry.second.as<double>();
      } else if (key == "origin") {
        if (!entry.second.IsSequence() || entry.second.size() != 3) {
          throw io::InputError(where + ": origin: needs [x, y, yaw]");
        }
        origin = {entry.second[0].as<double>(), entry.second[1].as<double>(),
                  entry.second[2].as<double>()};
      } else if (!kIgnoredKeys.contains(key)) {
        throw io::InputError(where + ": unknown key '" + key + "'");
      }
    }
  } catch (const YAML::Exception& error) {
    throw io::InputError(yaml.string() + ":" + std::to_string(error.mark.line + 1) + ": " +
                         error.msg);
  }
  if (image.empty()) throw io::InputError(yaml.string() + ": no 'image' key");
  if (image.is_relative()) image = yaml.parent_path() / image;
  return LoadMapImage(image, resolution, origin);
}

std::string Base64(std::span<const std::uint8_t> bytes) {
  static constexpr char kAlphabet[] =
      "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string text;
  text.reserve((bytes.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const std::uint32_t group = (bytes[i] << 16) | (bytes[i + 1] << 8) | bytes[i + 2];
    text += kAlphabet[(group >> 18) & 63];
    text += kAlphabet[(group >> 12) & 63];
    text += kAlphabet[(group >> 6) & 63];
    text += kAlphabet[group & 63];
  }
  if (i + 1 == bytes.size()) {
    const std::uint32_t group = bytes[i] << 16;
    text += kAlphabet[(group >> 18) & 63];
    text += kAlphabet[(group >> 12) & 63];
    text += "==";
  } else if (i + 2 == bytes.size()) {
    const std::uint32_t group = (bytes[i] << 16) | (bytes[i + 1] << 8);
    text += kAlphabet[(group >> 18) & 63];
    text += kAlphabet[(group >> 12) & 63];
    text += kAlphabet[(group >> 6) & 63];
    text += '=';
  }
  return text;
}

}  // namespace dgmap::eval
