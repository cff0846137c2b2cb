#include "io/beam_layout.h"

#include <charconv>
#include <cmath>
#include <numbers>

namespace dgmap::io {

BeamAngles HalfCircleLayout(std::size_t beams) {
  if (beams < 2) return {0.0, 0.0};
  const double n = static_cast<double>(beams);
  if (beams % 2 == 1) return {-std::numbers::pi / 2.0, std::numbers::pi / (n - 1.0)};
  const double step = std::numbers::pi / n;
  return {-std::numbers::pi / 2.0 + step / 2.0, step};
}

BeamAngles FieldOfViewLayout(std::size_t beams, double fov) {
  if (beams < 2) return {0.0, 0.0};
  return {-fov / 2.0, fov / static_cast<double>(beams - 1)};
}

bool IsConvertersHalfCircleGuess(const geometry::LaserScan& scan) {
  const std::size_t beams = scan.beam_count();
  if (beams < 2 || beams % 2 != 0) return false;
  // LaserScan carries float32 angles: π/179 as a float is off by 1e-9 rad, times 179 steps; one
  // beam's step of difference (179° against 180°) is 0.017 rad.
  constexpr double kTolerance = 1e-5;
  const double span = std::abs(scan.angle_increment) * static_cast<double>(beams - 1);
  return std::abs(span - std::numbers::pi) < kTolerance;
}

void ApplyBeamLayout(geometry::LaserScan& scan, const BeamLayoutOverride& layout) {
  const std::size_t beams = scan.beam_count();
  if (beams < 2 || layout.kind == BeamLayoutOverride::Kind::kRecorded) return;
  const double centre =
      scan.angle_min + 0.5 * static_cast<double>(beams - 1) * scan.angle_increment;
  const BeamAngles angles = layout.kind == BeamLayoutOverride::Kind::kHalfCircle
                                ? HalfCircleLayout(beams)
                                : FieldOfViewLayout(beams, layout.fov);
  const double increment =
      scan.angle_increment < 0.0 ? -angles.angle_increment : angles.angle_increment;
  scan.angle_increment = increment;
  scan.angle_min = centre - 0.5 * static_cast<double>(beams - 1) * increment;
}

std::optional<BeamLayoutOverride> ParseBeamLayout(const std::string& text) {
  if (text == "half-circle") return BeamLayoutOverride{BeamLayoutOverride::Kind::kHalfCircle, 0.0};
  if (text == "recorded") return BeamLayoutOverride{BeamLayoutOverride::Kind::kRecorded, 0.0};
  double degrees = 0.0;
  const char* end = text.data() + text.size();
  const auto [rest, error] = std::from_chars(text.data(), end, degrees);
  if (error != std::errc() || rest != end || !(degrees > 0.0 && degrees <= 360.0))
    return std::nullopt;
  return BeamLayoutOverride{BeamLayoutOverride::Kind::kFieldOfView,
                            degrees * std::numbers::pi / 180.0};
}

}  // namespace dgmap::io
