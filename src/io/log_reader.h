#pragma once
// Reads a log of any supported format, chosen by the file name.

#include <filesystem>

#include "io/bag_reader.h"
#include "io/carmen_reader.h"
#include "io/log.h"
#include "io/read_report.h"

namespace dgmap::io {

struct LogReadOptions {
  CarmenOptions carmen;
  BagOptions bag;
};

// ".bag" (any case) → ReadBag; anything else (.clf, .log, .gz, .txt, …) → ReadCarmenLog.
Log ReadLog(const std::filesystem::path& path, const LogReadOptions& options = {},
            ReadReport* report = nullptr);

bool IsBagPath(const std::filesystem::path& path);

}  // namespace dgmap::io
