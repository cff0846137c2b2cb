#include "io/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <vector>

namespace dgmap::io {
namespace {

constexpr std::size_t kBufferBytes = 1u << 16;

gzFile AsGzip(void* handle) { return static_cast<gzFile>(handle); }

}  // namespace

AtomicFile::Compression CompressionFor(const std::filesystem::path& path) {
  return path.extension() == ".gz" ? AtomicFile::Compression::kGzip
                                   : AtomicFile::Compression::kNone;
}

AtomicFile::AtomicFile(std::filesystem::path target, Compression compression)
    : target_(std::move(target)) {
  if (target_.filename().empty()) Fail("not a file name", 0);
  // Same directory as the target, so that the final rename stays on one file system and is atomic.
  const std::filesystem::path directory =
      target_.has_parent_path() ? target_.parent_path() : std::filesystem::path(".");
  // Hidden and suffixed, so that a leftover from a killed process is recognisable. (Built by
  // appending: GCC 12 gives a false -Wrestrict on "." + string.)
  std::string hidden_name(1, '.');
  hidden_name.append(target_.filename().string()).append(".tmp-XXXXXX");
  const std::string pattern = (directory / hidden_name).string();
  std::vector<char> name(pattern.begin(), pattern.end());
  name.push_back('\0');
  descriptor_ = mkstemp(name.data());
  if (descriptor_ < 0) Fail("cannot create a temporary file in " + directory.string(), errno);
  temporary_ = name.data();
  // mkstemp creates 0600; a written map or log should be as readable as any other output.
  fchmod(descriptor_, 0644);
  if (compression == Compression::kGzip) {
    // zlib gets its own descriptor, so that ours stays open for fsync after gzclose.
    const int duplicate = dup(descriptor_);
    gzip_ = duplicate >= 0 ? gzdopen(duplicate, "wb") : nullptr;
    if (gzip_ == nullptr) {
      if (duplicate >= 0) close(duplicate);
      Fail("cannot start gzip compression", errno);
    }
  }
  buffer_.reserve(kBufferBytes);
}

AtomicFile::~AtomicFile() {
  if (committed_) return;
  if (gzip_ != nullptr) gzclose(AsGzip(gzip_));
  if (descriptor_ >= 0) close(descriptor_);
  if (!temporary_.empty()) unlink(temporary_.c_str());
}

void AtomicFile::Fail(const std::string& what, int error_number) const {
  throw std::runtime_error(
      "cannot write " + target_.string() + ": " + what +
      (error_number != 0 ? std::string(": ") + std::strerror(error_number) : std::string()));
}

void AtomicFile::Write(std::string_view bytes) {
  if (committed_) Fail("write after commit", 0);
  buffer_.append(bytes);
  if (buffer_.size() >= kBufferBytes) Flush();
}

void AtomicFile::Flush() {
  if (buffer_.empty()) return;
  if (gzip_ != nullptr) {
    if (gzwrite(AsGzip(gzip_), buffer_.data(), static_cast<unsigned>(buffer_.size())) !=
        static_cast<int>(buffer_.size())) {
      int error = Z_OK;
      const char* message = gzerror(AsGzip(gzip_), &error);
      Fail(std::string("gzip write failed: ") + message, error == Z_ERRNO ? errno : 0);
    }
  } else {
    const char* data = buffer_.data();
    std::size_t left = buffer_.size();
    while (left > 0) {
      const ssize_t written = write(descriptor_, data, left);
      if (written < 0 && errno == EINTR) continue;
      if (written < 0) Fail("write failed", errno);
      data += written;
      left -= static_cast<std::size_t>(written);
    }
  }
  buffer_.clear();
}

void AtomicFile::Commit() {
  if (committed_) return;
  Flush();
  if (gzip_ != nullptr) {
    const int result = gzclose(AsGzip(gzip_));
    gzip_ = nullptr;
    if (result != Z_OK) Fail("gzip close failed (zlib error " + std::to_string(result) + ")", 0);
  }
  // fsync before rename: after a crash the target is then either old or complete, never empty.
  if (fsync(descriptor_) != 0) Fail("fsync failed", errno);
  const int close_result = close(descriptor_);
  descriptor_ = -1;
  if (close_result != 0) Fail("close failed", errno);
  if (std::rename(temporary_.c_str(), target_.c_str()) != 0) {
    Fail("cannot rename " + temporary_.string() + " to it", errno);
  }
  committed_ = true;
}

}  // namespace dgmap::io
