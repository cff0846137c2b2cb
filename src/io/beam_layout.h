#pragma once
// Beam layouts of scans whose log does not say (CARMEN FLASER lines), and the override a user gives
// when a log says wrong (bags converted from CARMEN carry the converter's guess).

#include <cstddef>
#include <optional>
#include <string>

#include "geometry/laser_scan.h"

namespace dgmap::io {

struct BeamAngles {
  double angle_min = 0.0;
  double angle_increment = 0.0;
};

// A 180° scanner (SICK LMS at 1° or 0.5°) with n beams: odd n spreads them from −90° to +90°
// inclusive, step π/(n−1); even n is the same scanner with its last reading dropped, step π/n,
// centred (−90° + step/2 … +90° − step/2). One beam looks straight ahead.
BeamAngles HalfCircleLayout(std::size_t beams);

// n beams spread evenly over `fov` radians, both ends included, centred on the laser's x axis.
BeamAngles FieldOfViewLayout(std::size_t beams, double fov);

// What `dgmap run --beam-layout` replaces a scan's layout with.
struct BeamLayoutOverride {
  enum class Kind {
    kHalfCircle,   // HalfCircleLayout by the scan's beam count
    kFieldOfView,  // FieldOfViewLayout over `fov`
    kRecorded,     // the angles the log declares, even a converter's guess (no rule, no change)
  };
  Kind kind = Kind::kHalfCircle;
  double fov = 0.0;  // radians, for kFieldOfView

  friend bool operator==(const BeamLayoutOverride&, const BeamLayoutOverride&) = default;
};

// Lays the scan's beams out anew, keeping the direction it turns in (the sign of its increment)
// and the angle its middle beam looks at (a rear-facing laser stays rear-facing).
void ApplyBeamLayout(geometry::LaserScan& scan, const BeamLayoutOverride& layout);

// Whether a scan's declared layout is the guess of a converter rather than a scanner's: an even
// number of beams whose first and last lie exactly 180° apart (step π/(n−1), within float
// precision). A 180° scanner (SICK LMS 2xx at 1°, 0.5° or 0.25°) reads an odd number of beams from
// −90° to +90°, one of them straight ahead (181, 361, 721); 180 of its beams 1° apart span 179°.
// No scanner mode steps by π/179 or π/359: converters of CARMEN FLASER logs (which carry no angles)
// spread the beams over 180° because the logs say nothing. The FLASER rule, HalfCircleLayout, is
// then the scanner's layout (bags converted from CARMEN logs; docs/ACCURACY-ANALYSIS.md).
bool IsConvertersHalfCircleGuess(const geometry::LaserScan& scan);

// Parses "half-circle", "recorded" or a field of view in degrees in (0, 360]; nullopt for anything
// else.
std::optional<BeamLayoutOverride> ParseBeamLayout(const std::string& text);

}  // namespace dgmap::io
