#include "apps/process_setup.h"

#include <malloc.h>

#include <mutex>

#include <spdlog/sinks/stdout_color_sinks.h>

namespace dgmap::apps {

void KeepFreedMemory() {
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
  mallopt(M_TOP_PAD, 64 << 20);
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
}

void LogToStandardError(spdlog::level::level_enum level) {
  static std::once_flag once;
  std::call_once(once, [] { spdlog::set_default_logger(spdlog::stderr_color_mt("dgmap")); });
  spdlog::set_level(level);
}

}  // namespace dgmap::apps
