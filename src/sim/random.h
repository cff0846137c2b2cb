#pragma once
// Counter-based randomness: every random number is a pure function of (seed, stream, counters), so
// changing one part of the simulation (say, the beam count) never shifts the noise of another
// (the odometry), and the bits do not depend on the standard library's distributions.

#include <cmath>
#include <cstdint>
#include <numbers>

namespace dgmap::sim {

// The independent noise sources of the simulator.
enum class RandomStream : std::uint64_t {
  kOdometry = 1,
  kLaserRange = 2,
  kLaserMiss = 3,
};

// SplitMix64's finaliser: a bijective 64-bit mixer with good avalanche.
constexpr std::uint64_t Mix64(std::uint64_t x) {
  x ^= x >> 30;
  x *= 0xbf58476d1ce4e5b9ULL;
  x ^= x >> 27;
  x *= 0x94d049bb133111ebULL;
  x ^= x >> 31;
  return x;
}

constexpr std::uint64_t HashCounters(std::uint64_t seed, RandomStream stream, std::uint64_t a,
                                     std::uint64_t b) {
  std::uint64_t h = Mix64(seed + 0x9e3779b97f4a7c15ULL);
  h = Mix64(h ^ static_cast<std::uint64_t>(stream));
  h = Mix64(h ^ a);
  return Mix64(h ^ (b + 0x632be59bd9b4e019ULL));
}

// Uniform in the open interval (0, 1), from the top 53 bits (so log() below never sees 0).
constexpr double ToOpenUnit(std::uint64_t bits) {
  return (static_cast<double>(bits >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

inline double UniformOpen(std::uint64_t seed, RandomStream stream, std::uint64_t a,
                          std::uint64_t b) {
  return ToOpenUnit(HashCounters(seed, stream, a, b));
}

// A standard normal sample by Box-Muller from two hashed uniforms: our own transform, so logs are
// byte-identical on every standard library (std::normal_distribution's algorithm is unspecified).
inline double StandardNormal(std::uint64_t seed, RandomStream stream, std::uint64_t a,
                             std::uint64_t b) {
  const double u1 = ToOpenUnit(HashCounters(seed, stream, a, 2 * b));
  const double u2 = ToOpenUnit(HashCounters(seed, stream, a, 2 * b + 1));
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
}

}  // namespace dgmap::sim
