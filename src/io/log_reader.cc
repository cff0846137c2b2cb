#include "io/log_reader.h"

#include <algorithm>
#include <cctype>
#include <string>

namespace dgmap::io {

bool IsBagPath(const std::filesystem::path& path) {
  std::string extension = path.extension().string();
  std::transform(extension.begin(), extension.end(), extension.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return extension == ".bag";
}

Log ReadLog(const std::filesystem::path& path, const LogReadOptions& options, ReadReport* report) {
  if (IsBagPath(path)) return ReadBag(path, options.bag, report);
  return ReadCarmenLog(path, options.carmen, report);
}

}  // namespace dgmap::io
