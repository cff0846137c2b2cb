#pragma once
// Counter-based randomness: every draw is a pure function of (seed, stream, scan index, particle
// slot, draw number). No generator state is carried from one draw to the next, so results do not
// depend on the order or thread in which particles are processed, nor on how the work is split.

#include <cmath>
#include <cstdint>
#include <numbers>

namespace dgmap::filter {

enum class RandomStream : std::uint64_t { kMotion = 1, kProposal = 2, kResampling = 3 };

class CounterRandom {
 public:
  explicit CounterRandom(std::uint64_t seed) : seed_(seed) {}

  // A uniform draw in (0, 1), never exactly 0 or 1.
  double Uniform(RandomStream stream, std::uint64_t scan, std::uint64_t slot, std::uint64_t draw) const {
    std::uint64_t h = Mix(seed_ ^ 0x6a09e667f3bcc908ULL);
    h = Mix(h ^ static_cast<std::uint64_t>(stream));
    h = Mix(h ^ scan);
    h = Mix(h ^ slot);
    h = Mix(h ^ draw);
    // 53 random bits, shifted by half a step off zero.
    return (static_cast<double>(h >> 11) + 0.5) * 0x1.0p-53;
  }

  // A standard normal draw (Box–Muller on two uniforms of the same key).
  double Gaussian(RandomStream stream, std::uint64_t scan, std::uint64_t slot, std::uint64_t draw) const {
    const double u1 = Uniform(stream, scan, slot, 2 * draw);
    const double u2 = Uniform(stream, scan, slot, 2 * draw + 1);
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
  }

  std::uint64_t seed() const { return seed_; }

 private:
  // SplitMix64's finaliser: a bijective avalanche mix of 64 bits.
  static std::uint64_t Mix(std::uint64_t z) {
    z += 0x9e3779b97f4a7c15ULL;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }

  std::uint64_t seed_;
};

}  // namespace dgmap::filter
