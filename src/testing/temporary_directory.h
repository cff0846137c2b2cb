#pragma once
// A directory of its own for a test. mkdtemp(3) makes it under the system's temporary directory
// ($TMPDIR, else /tmp) with a name nobody else has, so that test suites run at the same time (from
// other worktrees, by other users, ctest -j) never share or delete each other's files, and a
// directory left over by a crashed run is never reused.

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>

namespace dgmap::testing {

// Creates a fresh, empty directory named PREFIX.XXXXXX (X: chosen by mkdtemp); throws when it
// cannot.
inline std::filesystem::path MakeTemporaryDirectory(std::string_view prefix) {
  std::string name = (std::filesystem::temp_directory_path() / prefix).string() + ".XXXXXX";
  if (::mkdtemp(name.data()) == nullptr)
    throw std::system_error(errno, std::generic_category(), "mkdtemp " + name);
  return name;
}

// MakeTemporaryDirectory's directory, removed with everything in it at destruction.
class TemporaryDirectory {
 public:
  explicit TemporaryDirectory(std::string_view prefix = "dgmap_test")
      : path_(MakeTemporaryDirectory(prefix)) {}
  ~TemporaryDirectory() {
    std::error_code ignored;
    std::filesystem::remove_all(path_, ignored);
  }
  TemporaryDirectory(const TemporaryDirectory&) = delete;
  TemporaryDirectory& operator=(const TemporaryDirectory&) = delete;

  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(std::string_view name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

}  // namespace dgmap::testing
