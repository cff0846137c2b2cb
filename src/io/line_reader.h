#pragma once
// Reads a text file line by line, plain or gzip-compressed (zlib tells them apart by the magic
// bytes), and refuses input that ends early: a corrupt or cut gzip stream, or a last line with
// no newline, which is how a truncated text file shows.

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

#include <zlib.h>

namespace dgmap::io {

class LineReader {
 public:
  // Throws InputError when the file cannot be opened.
  explicit LineReader(const std::filesystem::path& path);
  ~LineReader();
  LineReader(const LineReader&) = delete;
  LineReader& operator=(const LineReader&) = delete;

  // The next line without its line ending, or nullopt at the clean end of the file. The view is
  // valid until the next call. Throws InputError for a read error or a truncated file.
  std::optional<std::string_view> Next();

  // 1-based number of the line last returned (0 before the first).
  std::size_t line_number() const { return line_number_; }
  const std::string& path_text() const { return path_text_; }

 private:
  // Appends the next block of decompressed bytes to buffer_; false at the clean end of input.
  bool ReadBlock();

  std::string path_text_;
  gzFile file_ = nullptr;
  std::string buffer_;
  std::size_t position_ = 0;  // start of the first unreturned byte in buffer_
  std::size_t scanned_ = 0;   // bytes from position_ known to hold no '\n'
  bool end_of_input_ = false;
  std::size_t line_number_ = 0;
};

}  // namespace dgmap::io
