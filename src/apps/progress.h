#pragma once
// Progress reporting for long runs: a bar with scans/s and ETA on a terminal, plain lines every
// 10 % otherwise, nothing with --quiet.

#include <chrono>
#include <cstdint>
#include <cstdio>

namespace dgmap::apps {

class Progress {
 public:
  enum class Style { kQuiet, kPlain, kBar };
  // kBar when `stream` is a terminal, kPlain otherwise, kQuiet when quiet.
  static Style DetectStyle(std::FILE* stream, bool quiet);

  Progress(Style style, std::uint64_t total, std::FILE* stream = stderr);
  void Update(std::uint64_t done, std::uint64_t processed);
  void Finish(std::uint64_t done, std::uint64_t processed);

 private:
  void Print(std::uint64_t done, std::uint64_t processed, bool final);

  Style style_;
  std::uint64_t total_;
  std::FILE* stream_;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_print_;
  int last_decile_ = -1;
};

}  // namespace dgmap::apps
