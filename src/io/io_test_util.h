#pragma once
// Helpers shared by the io tests: a scratch directory, file writing, the dataset location.

#include <zlib.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <string_view>

#include "testing/temporary_directory.h"

namespace dgmap::io::testing {

// A fresh directory under the system temp directory (mkdtemp: no other test or suite shares it),
// removed with everything in it at the end.
class ScratchDirectory : public ::dgmap::testing::TemporaryDirectory {
 public:
  ScratchDirectory() : TemporaryDirectory("dgmap_io_test") {}
};

inline void WriteFile(const std::filesystem::path& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error("test: cannot write " + path.string());
}

inline std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("test: cannot read " + path.string());
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

inline void WriteGzipFile(const std::filesystem::path& path, std::string_view text) {
  gzFile file = gzopen(path.c_str(), "wb");
  if (file == nullptr) throw std::runtime_error("test: cannot write " + path.string());
  gzwrite(file, text.data(), static_cast<unsigned>(text.size()));
  gzclose(file);
}

// DGMAP_DATASETS (set by ctest) or the directory CMake knew at configure time.
inline std::filesystem::path DatasetsDirectory() {
  if (const char* value = std::getenv("DGMAP_DATASETS"); value != nullptr && *value != '\0') {
    return value;
  }
  return DGMAP_IO_DEFAULT_DATASETS;
}

}  // namespace dgmap::io::testing
