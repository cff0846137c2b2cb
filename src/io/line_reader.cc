#include "io/line_reader.h"

#include <cerrno>
#include <cstring>

#include "io/log.h"

namespace dgmap::io {
namespace {

constexpr unsigned kBlockBytes = 1u << 18;

}  // namespace

LineReader::LineReader(const std::filesystem::path& path) : path_text_(path.string()) {
  errno = 0;
  file_ = gzopen(path_text_.c_str(), "rb");
  if (file_ == nullptr) {
    const int error = errno;
    throw InputError(path_text_ +
                     ": cannot open: " + (error != 0 ? std::strerror(error) : "out of memory"));
  }
  gzbuffer(file_, kBlockBytes);
}

LineReader::~LineReader() {
  if (file_ != nullptr) gzclose(file_);
}

bool LineReader::ReadBlock() {
  const std::size_t old_size = buffer_.size();
  buffer_.resize(old_size + kBlockBytes);
  const int count = gzread(file_, buffer_.data() + old_size, kBlockBytes);
  int error = Z_OK;
  const char* message = gzerror(file_, &error);
  buffer_.resize(old_size + (count > 0 ? static_cast<std::size_t>(count) : 0));
  const std::string where = path_text_ + ":" + std::to_string(line_number_ + 1);
  if (count < 0 || (error != Z_OK && error != Z_BUF_ERROR)) {
    throw InputError(where + ": read error (corrupt compressed data?): " + message);
  }
  // zlib reports a gzip stream cut short as Z_BUF_ERROR ("unexpected end of file") and then returns
  // 0 bytes as at a clean end, so the error state must be checked, not only the count.
  if (error == Z_BUF_ERROR) {
    throw InputError(where + ": compressed stream ends early (truncated .gz file): " + message);
  }
  return count > 0;
}

std::optional<std::string_view> LineReader::Next() {
  while (true) {
    const std::size_t newline = buffer_.find('\n', position_ + scanned_);
    if (newline != std::string::npos) {
      std::size_t end = newline;
      if (end > position_ && buffer_[end - 1] == '\r') --end;  // CRLF files
      const std::string_view line(buffer_.data() + position_, end - position_);
      position_ = newline + 1;
      scanned_ = 0;
      ++line_number_;
      return line;
    }
    scanned_ = buffer_.size() - position_;
    if (end_of_input_) break;
    // Drop the consumed bytes before growing, so the buffer holds at most one line plus a block.
    buffer_.erase(0, position_);
    position_ = 0;
    if (!ReadBlock()) end_of_input_ = true;
  }
  const std::string_view rest(buffer_.data() + position_, buffer_.size() - position_);
  if (rest.find_first_not_of(" \t\r\f\v") != std::string_view::npos) {
    // Every CARMEN writer ends each line with '\n'; a last line without one was cut mid-write, and
    // its last number may be silently short ("0.12" of "0.1234").
    throw InputError(path_text_ + ":" + std::to_string(line_number_ + 1) +
                     ": file ends inside a line (truncated file?): no newline after '" +
                     std::string(rest.substr(0, 40)) + (rest.size() > 40 ? "...'" : "'"));
  }
  position_ = buffer_.size();
  return std::nullopt;
}

}  // namespace dgmap::io
