#pragma once
// A file written under a temporary name in its target's directory and renamed over the target on
// Commit(), so an interrupted run never leaves a half-written file: either the old file (or none)
// or the complete new one exists.

#include <filesystem>
#include <string>
#include <string_view>

namespace dgmap::io {

class AtomicFile {
 public:
  enum class Compression { kNone, kGzip };

  // Creates the temporary file; throws std::runtime_error naming the target path on failure.
  explicit AtomicFile(std::filesystem::path target, Compression compression = Compression::kNone);
  // Without Commit() the temporary file is removed and the target left as it was.
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  // Buffered; throws std::runtime_error naming the target path on failure.
  void Write(std::string_view bytes);
  // Flushes, syncs to disk and renames the temporary file over the target.
  void Commit();

  const std::filesystem::path& target() const { return target_; }

 private:
  void Flush();
  [[noreturn]] void Fail(const std::string& what, int error_number) const;

  std::filesystem::path target_;
  std::filesystem::path temporary_;
  int descriptor_ = -1;
  void* gzip_ = nullptr;  // gzFile, kept opaque so that users need not include zlib.h
  std::string buffer_;
  bool committed_ = false;
};

// "… .gz" paths are gzip-compressed.
AtomicFile::Compression CompressionFor(const std::filesystem::path& path);

}  // namespace dgmap::io
