#pragma once
// One fuzz target per file: `DGMAP_FUZZ_TARGET(name) { ... }` defines the body that libFuzzer calls
// with each input (data, size). The same file builds two ways:
// - with Clang and -DDGMAP_FUZZ=ON (DGMAP_FUZZING defined): the body becomes the program's
//   LLVMFuzzerTestOneInput, in its own executable fuzz_<name>;
// - in the ordinary build: the body registers itself under `name`, and fuzz_replay_test runs it on
//   every file of fuzz/corpus/<name>/ (so CI replays each corpus, crashes found included).
// A target returns 0 for an input it handled: rejected with the documented error is handled. It
// aborts (FUZZ_CHECK, an uncaught exception, a sanitizer report) for a bug.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>

namespace dgmap::fuzz {

using TargetFunction = int (*)(const std::uint8_t* data, std::size_t size);

// The targets of the replay build, by name.
inline std::map<std::string, TargetFunction>& Targets() {
  static std::map<std::string, TargetFunction> targets;
  return targets;
}

struct Registration {
  Registration(const char* name, TargetFunction function) { Targets()[name] = function; }
};

}  // namespace dgmap::fuzz

// A violated property of a handled input: prints what and aborts (libFuzzer saves the input).
#define FUZZ_CHECK(condition)                                                             \
  do {                                                                                    \
    if (!(condition)) {                                                                   \
      std::fprintf(stderr, "%s:%d: FUZZ_CHECK failed: %s\n", __FILE__, __LINE__, #condition); \
      std::abort();                                                                       \
    }                                                                                     \
  } while (false)

#ifdef DGMAP_FUZZING
#define DGMAP_FUZZ_ENTRY(name)                                                               \
  extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {        \
    return DgmapFuzz_##name(data, size);                                                     \
  }
#else
#define DGMAP_FUZZ_ENTRY(name) \
  static const ::dgmap::fuzz::Registration dgmap_fuzz_registration_##name(#name, DgmapFuzz_##name);
#endif

#define DGMAP_FUZZ_TARGET(name)                                                        \
  static int DgmapFuzz_##name(const std::uint8_t* data, std::size_t size);             \
  DGMAP_FUZZ_ENTRY(name)                                                               \
  static int DgmapFuzz_##name(const std::uint8_t* data, std::size_t size)
