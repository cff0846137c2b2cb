// Replays every file of fuzz/corpus/NAME/ through fuzz target NAME in the ordinary build, so the
// seeds and every crash the fuzzers found (kept there as regression inputs) are checked by CI. A
// target that breaks a property aborts this program; the last "replay:" line names the input.

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <string>
#include <vector>

#include "fuzz/fuzz_target.h"
#include "fuzz/seeds.h"

namespace dgmap::fuzz {
namespace {

const std::filesystem::path kCorpora = DGMAP_FUZZ_CORPUS_DIR;

std::vector<std::string> TargetNames() {
  std::vector<std::string> names;
  for (const auto& [name, function] : Targets()) names.push_back(name);
  return names;
}

class Replay : public ::testing::TestWithParam<std::string> {};

TEST_P(Replay, EveryCorpusFileIsHandled) {
  const std::filesystem::path directory = kCorpora / GetParam();
  ASSERT_TRUE(std::filesystem::is_directory(directory)) << directory << ": no corpus";
  std::vector<std::filesystem::path> files;
  for (const auto& entry : std::filesystem::directory_iterator(directory)) {
    if (entry.is_regular_file()) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  ASSERT_GE(files.size(), 3u) << directory << ": a corpus needs seeds";
  const TargetFunction target = Targets().at(GetParam());
  for (const std::filesystem::path& file : files) {
    std::ifstream in(file, std::ios::binary);
    const std::string bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
    std::fprintf(stderr, "replay: %s\n", file.c_str());
    EXPECT_EQ(target(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()), 0)
        << file;
  }
}

INSTANTIATE_TEST_SUITE_P(Corpora, Replay, ::testing::ValuesIn(TargetNames()),
                         [](const auto& info) { return info.param; });

// Every corpus directory belongs to a target (a renamed target must take its corpus along).
TEST(Replay, EveryCorpusHasATarget) {
  const std::vector<std::string> names = TargetNames();
  const std::set<std::string> targets(names.begin(), names.end());
  EXPECT_GE(targets.size(), 2u);
  for (const auto& entry : std::filesystem::directory_iterator(kCorpora)) {
    if (entry.is_directory()) {
      EXPECT_TRUE(targets.contains(entry.path().filename().string())) << entry.path();
    }
  }
}

// The generated seeds in the corpora are what fuzz/seeds.cc makes of the wire format now (after a
// change of the format: build/fuzz/fuzz_seeds fuzz/corpus).
TEST(Seeds, AreCurrent) {
  const std::vector<Seed> seeds = Seeds();
  EXPECT_GE(seeds.size(), 6u);
  for (const Seed& seed : seeds) {
    const std::filesystem::path file = kCorpora / seed.target / seed.name;
    std::ifstream in(file, std::ios::binary);
    const std::string bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
    EXPECT_TRUE(bytes == seed.bytes) << file << ": not what fuzz_seeds writes";
  }
}

}  // namespace
}  // namespace dgmap::fuzz
