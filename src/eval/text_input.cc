#include "eval/text_input.h"

#include <zlib.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>

#include "io/log.h"

namespace dgmap::eval {

LineReader::LineReader(const std::filesystem::path& path) : path_(path) {
  gzFile file = gzopen(path.c_str(), "rb");
  if (file == nullptr) {
    throw io::InputError(path.string() + ": cannot open: " + std::strerror(errno));
  }
  // Logs run to tens of MB; a large buffer makes gzgets several times faster.
  gzbuffer(file, 1 << 18);
  file_ = file;
}

LineReader::~LineReader() {
  if (file_ != nullptr) gzclose(static_cast<gzFile>(file_));
}

bool LineReader::Next(std::string& line) {
  line.clear();
  char buffer[1 << 14];
  auto* file = static_cast<gzFile>(file_);
  // A line may be longer than the buffer (dense lasers): append pieces until the newline.
  while (gzgets(file, buffer, sizeof buffer) != nullptr) {
    line.append(buffer);
    if (!line.empty() && line.back() == '\n') break;
  }
  // A cut gzip stream shows as Z_BUF_ERROR: a truncated log must not pass as a shorter one. zlib
  // may notice the cut while filling its buffer, before the lines it holds are read, so the
  // message names the file rather than a line.
  int error_code = Z_OK;
  const char* error = gzerror(file, &error_code);
  if (error_code != Z_OK) {
    throw io::InputError(path_.string() + ": cannot read (after line " +
                         std::to_string(line_number_) +
                         "): " + (error_code == Z_BUF_ERROR ? "unexpected end of file" : error));
  }
  if (line.empty()) return false;
  ++line_number_;
  while (!line.empty() && (line.back() == '\n' || line.back() == '\r')) line.pop_back();
  return true;
}

std::string LineReader::Where() const {
  return path_.string() + ":" + std::to_string(line_number_);
}

std::vector<std::string_view> SplitFields(std::string_view line) {
  std::vector<std::string_view> fields;
  std::size_t position = 0;
  constexpr std::string_view kWhitespace = " \t\r\n\v\f";
  while (true) {
    const std::size_t begin = line.find_first_not_of(kWhitespace, position);
    if (begin == std::string_view::npos) break;
    const std::size_t end = std::min(line.find_first_of(kWhitespace, begin), line.size());
    fields.push_back(line.substr(begin, end - begin));
    position = end;
  }
  return fields;
}

bool IsCommentOrBlank(std::string_view line) {
  const std::size_t first = line.find_first_not_of(" \t\r\n\v\f");
  return first == std::string_view::npos || line[first] == '#';
}

double ParseNumber(std::string_view field, const LineReader& reader, std::string_view what) {
  double value = 0.0;
  // from_chars does not take the leading '+' some writers print.
  const std::string_view digits = field.starts_with('+') ? field.substr(1) : field;
  const auto [end, error] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
  if (error != std::errc() || end != digits.data() + digits.size() || !std::isfinite(value)) {
    throw io::InputError(reader.Where() + ": " + std::string(what) + ": '" + std::string(field) +
                         "' is not a number");
  }
  return value;
}

}  // namespace dgmap::eval
