#pragma once
// The generated seed inputs (fuzz/seeds.cc): which target's corpus, the file's name, its bytes.

#include <string>
#include <vector>

namespace dgmap::fuzz {

struct Seed {
  std::string target, name, bytes;
};

std::vector<Seed> Seeds();

}  // namespace dgmap::fuzz
