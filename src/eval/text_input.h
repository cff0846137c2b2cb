#pragma once
// Line-by-line reading of plain or gzip-compressed text files, with errors that name file and line.
// Internal to the eval layer's readers.

#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace dgmap::eval {

class LineReader {
 public:
  // Throws io::InputError when the file cannot be opened. Reads gzip files and plain files alike.
  explicit LineReader(const std::filesystem::path& path);
  ~LineReader();
  LineReader(const LineReader&) = delete;
  LineReader& operator=(const LineReader&) = delete;

  // The next line without its end-of-line characters; false at the end of the file.
  bool Next(std::string& line);

  // "FILE:LINE" of the line last returned, for error messages.
  std::string Where() const;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  void* file_ = nullptr;  // gzFile; kept opaque so that users need not include zlib.h
  std::size_t line_number_ = 0;
};

// Whitespace-separated fields of a line.
std::vector<std::string_view> SplitFields(std::string_view line);

// True for lines that carry no data: blank, or starting with '#' after leading whitespace.
bool IsCommentOrBlank(std::string_view line);

// The finite number in `field`; throws io::InputError "FILE:LINE: <what>: '<field>' is not a
// number" otherwise.
double ParseNumber(std::string_view field, const LineReader& reader, std::string_view what);

}  // namespace dgmap::eval
