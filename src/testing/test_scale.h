#pragma once
// How much of a long run a test makes. The tests whose runs take minutes in a sanitizer tree (the
// code runs several times slower there, and scripts/test-sanitize runs them in two such trees)
// make DGMAP_TEST_SCALE of their scans instead: a number in (0, 1], 1 when unset. Everything they
// check is still checked, on the shorter run (its events, a fault or a worker killed, at the same
// fraction of it); a scaled test says so on its output, so that its figures are not taken for
// the full run's. scripts/test-sanitize sets the scale; `make test` never does.

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>

namespace dgmap::testing {

inline double TestScale() {
  static const double scale = [] {
    const char* value = std::getenv("DGMAP_TEST_SCALE");
    if (value == nullptr || *value == '\0') return 1.0;
    char* end = nullptr;
    const double parsed = std::strtod(value, &end);
    if (end == value || *end != '\0' || !(parsed > 0.0 && parsed <= 1.0))
      throw std::invalid_argument(std::string("DGMAP_TEST_SCALE must be in (0, 1], not '") + value +
                                  "'");
    return parsed;
  }();
  return scale;
}

// `count` (scans, frames) at the test scale, at least `at_least`; says so when it is scaled.
inline std::size_t Scaled(std::size_t count, std::size_t at_least = 1) {
  if (TestScale() == 1.0) return count;
  const auto scaled = std::max(
      at_least, static_cast<std::size_t>(std::lround(static_cast<double>(count) * TestScale())));
  std::printf("[ scaled   ] %zu of %zu (DGMAP_TEST_SCALE=%g)\n", scaled, count, TestScale());
  return scaled;
}

}  // namespace dgmap::testing
