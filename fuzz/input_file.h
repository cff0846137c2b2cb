#pragma once
// The readers take a path: a fuzz input becomes an in-memory file (memfd) reachable as
// /proc/self/fd/N, so each run costs no disk I/O and leaves nothing behind.

#include <sys/mman.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace dgmap::fuzz {

class InputFile {
 public:
  InputFile(const std::uint8_t* data, std::size_t size) : fd_(memfd_create("fuzz_input", 0)) {
    if (fd_ < 0) throw std::runtime_error("memfd_create failed");
    std::size_t written = 0;
    while (written < size) {
      const ssize_t count = write(fd_, data + written, size - written);
      if (count <= 0) throw std::runtime_error("memfd write failed");
      written += static_cast<std::size_t>(count);
    }
  }
  ~InputFile() { close(fd_); }
  InputFile(const InputFile&) = delete;
  InputFile& operator=(const InputFile&) = delete;

  std::string path() const { return "/proc/self/fd/" + std::to_string(fd_); }

 private:
  int fd_;
};

}  // namespace dgmap::fuzz
