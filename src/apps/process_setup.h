#pragma once
// How a dgmap process sets itself up, the main robot's and the worker's alike.

#include <spdlog/spdlog.h>

namespace dgmap::apps {

// The back ends and the worker copy and drop thousands of 8 KB patches per scan: keep freed memory
// in the process instead of returning it to the kernel and faulting it back a moment later.
void KeepFreedMemory();

// Sends spdlog's default logger to standard error (standard output is the worker's endpoint line).
void LogToStandardError(spdlog::level::level_enum level = spdlog::level::info);

}  // namespace dgmap::apps
