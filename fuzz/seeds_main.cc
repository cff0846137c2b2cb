// fuzz_seeds CORPUS_DIR: writes the generated seeds (fuzz/seeds.cc) into CORPUS_DIR/TARGET/.

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "fuzz/seeds.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: fuzz_seeds CORPUS_DIR   (e.g. fuzz/corpus)\n");
    return 2;
  }
  for (const dgmap::fuzz::Seed& seed : dgmap::fuzz::Seeds()) {
    const std::filesystem::path directory = std::filesystem::path(argv[1]) / seed.target;
    std::filesystem::create_directories(directory);
    std::ofstream out(directory / seed.name, std::ios::binary);
    out << seed.bytes;
    if (!out.flush()) {
      std::fprintf(stderr, "fuzz_seeds: cannot write %s\n", (directory / seed.name).c_str());
      return 1;
    }
    std::printf("%s\n", (directory / seed.name).c_str());
  }
  return 0;
}
