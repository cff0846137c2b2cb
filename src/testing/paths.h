#pragma once
// Where tests find the benchmark datasets (../shared/datasets, or $DGMAP_DATASETS), the source
// tree and the build tree. The datasets are required: a test that needs them fails without them.

#include <cstdlib>
#include <filesystem>

namespace dgmap::testing {

inline std::filesystem::path DatasetsDir() {
  if (const char* value = std::getenv("DGMAP_DATASETS"); value != nullptr && *value != '\0') return value;
  return DGMAP_DEFAULT_DATASETS;
}

inline std::filesystem::path SourceDir() { return DGMAP_SOURCE_DIR; }
inline std::filesystem::path BinaryDir() { return DGMAP_BINARY_DIR; }

}  // namespace dgmap::testing
