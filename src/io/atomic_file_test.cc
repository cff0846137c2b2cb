#include "io/atomic_file.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <stdexcept>

#include "io/io_test_util.h"
#include "io/line_reader.h"

namespace dgmap::io {
namespace {

using ::testing::HasSubstr;
using testing::ReadFile;
using testing::ScratchDirectory;
using testing::WriteFile;

std::size_t FileCount(const std::filesystem::path& directory) {
  std::size_t count = 0;
  for ([[maybe_unused]] const auto& entry : std::filesystem::directory_iterator(directory)) ++count;
  return count;
}

TEST(AtomicFile, ReplacesTheTargetOnlyOnCommit) {
  ScratchDirectory directory;
  const auto path = directory / "out.txt";
  WriteFile(path, "old");
  {
    AtomicFile file(path);
    file.Write("new content");
    EXPECT_EQ(ReadFile(path), "old");  // not yet
    file.Commit();
  }
  EXPECT_EQ(ReadFile(path), "new content");
  EXPECT_EQ(FileCount(directory.path()), 1u);
  EXPECT_EQ(std::filesystem::status(path).permissions() & std::filesystem::perms::others_read,
            std::filesystem::perms::others_read);
}

TEST(AtomicFile, AnAbandonedWriteLeavesTheOldFileAndNoTemporary) {
  ScratchDirectory directory;
  const auto path = directory / "out.txt";
  WriteFile(path, "old");
  {
    AtomicFile file(path);
    file.Write(std::string(1 << 20, 'x'));  // past the buffer: bytes reach the temporary file
  }
  EXPECT_EQ(ReadFile(path), "old");
  EXPECT_EQ(FileCount(directory.path()), 1u);
}

TEST(AtomicFile, GzipOutputReadsBack) {
  ScratchDirectory directory;
  const auto path = directory / "out.txt.gz";
  std::string text;
  for (int i = 0; i < 20000; ++i) text += "line " + std::to_string(i) + "\n";
  {
    AtomicFile file(path, CompressionFor(path));
    file.Write(text);
    file.Commit();
  }
  EXPECT_LT(std::filesystem::file_size(path), text.size() / 4);
  LineReader reader(path);
  std::size_t lines = 0;
  while (reader.Next()) ++lines;
  EXPECT_EQ(lines, 20000u);
}

TEST(AtomicFile, FailureNamesThePath) {
  ScratchDirectory directory;
  const auto path = directory / "missing" / "out.txt";
  try {
    AtomicFile file(path);
    ADD_FAILURE() << "no error";
  } catch (const std::runtime_error& error) {
    EXPECT_THAT(error.what(), HasSubstr("cannot write " + path.string()));
  }
}

}  // namespace
}  // namespace dgmap::io
