#include "apps/progress.h"

#include <unistd.h>

#include <algorithm>
#include <string>

namespace dgmap::apps {

Progress::Style Progress::DetectStyle(std::FILE* stream, bool quiet) {
  if (quiet) return Style::kQuiet;
  return isatty(fileno(stream)) ? Style::kBar : Style::kPlain;
}

Progress::Progress(Style style, std::uint64_t total, std::FILE* stream)
    : style_(style), total_(std::max<std::uint64_t>(total, 1)), stream_(stream),
      start_(std::chrono::steady_clock::now()), last_print_(start_) {}

void Progress::Update(std::uint64_t done, std::uint64_t processed) {
  if (style_ == Style::kQuiet) return;
  const auto now = std::chrono::steady_clock::now();
  if (style_ == Style::kBar) {
    if (now - last_print_ < std::chrono::milliseconds(200)) return;
  } else {
    const int decile = static_cast<int>(10 * done / total_);
    if (decile == last_decile_) return;
    last_decile_ = decile;
  }
  last_print_ = now;
  Print(done, processed, false);
}

void Progress::Finish(std::uint64_t done, std::uint64_t processed) {
  if (style_ == Style::kQuiet) return;
  Print(done, processed, true);
}

void Progress::Print(std::uint64_t done, std::uint64_t processed, bool final) {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double rate = elapsed > 0 ? static_cast<double>(done) / elapsed : 0.0;
  const double eta = rate > 0 ? static_cast<double>(total_ - std::min(done, total_)) / rate : 0.0;
  const double fraction = static_cast<double>(done) / static_cast<double>(total_);
  if (style_ == Style::kBar) {
    constexpr int kWidth = 30;
    const int filled = static_cast<int>(fraction * kWidth);
    std::string bar(static_cast<std::size_t>(filled), '#');
    bar.resize(kWidth, '.');
    std::fprintf(stream_, "\r[%s] %5.1f%%  %llu/%llu scans (%llu processed)  %.0f scans/s  ETA %.0f s ",
                 bar.c_str(), 100.0 * fraction, static_cast<unsigned long long>(done),
                 static_cast<unsigned long long>(total_), static_cast<unsigned long long>(processed), rate, eta);
    if (final) std::fputc('\n', stream_);
  } else {
    std::fprintf(stream_, "progress: %llu/%llu scans (%.0f%%), %llu processed, %.0f scans/s, ETA %.0f s\n",
                 static_cast<unsigned long long>(done), static_cast<unsigned long long>(total_), 100.0 * fraction,
                 static_cast<unsigned long long>(processed), rate, eta);
  }
  std::fflush(stream_);
}

}  // namespace dgmap::apps
