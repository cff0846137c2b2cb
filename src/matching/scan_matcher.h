#pragma once
// GMapping's scan matcher as one pure function of (map, pose, scan, options): hill climbing on the
// beam-endpoint score, the observation likelihood at the optimum, optionally the improved proposal
// of the paper's Algorithm 1, and the registration of the scan into the particle's map.

#include <array>
#include <vector>

#include "geometry/laser_scan.h"
#include "geometry/pose.h"
#include "grid/occupancy_grid.h"

namespace dgmap::matching {

struct MatcherOptions {
  double maxRange = 0.0;     // readings at or beyond are "no return"; 0 means the scan's range_max
  double maxUrange = 0.0;    // usable range in metres; 0 means maxRange
  double sigma = 0.05;       // score kernel: exp(-d²/sigma), sigma acts as a variance (m²)
  int kernelSize = 1;        // search (2k+1)² cells around each endpoint
  double lstep = 0.05;       // initial linear hill-climbing step (m)
  double astep = 0.05;       // initial angular step (rad)
  int iterations = 5;        // step halvings without improvement before stopping
  double lsigma = 0.075;     // likelihood: each matched beam adds -d²/lsigma, a miss -0.5/lsigma
  int lskip = 0;             // use every (lskip+1)-th beam
  double minimumScore = 0.0; // a best score at or below keeps the motion-model pose
  // GMapping's free-cell test (a matching cell's neighbour towards the laser must be free), done
  // right; the original's is a no-op. Off by default: in particle maps that hold only endpoints,
  // wall cells seen at a grazing angle lie one behind the other along the beam and reject each
  // other, and on Intel (N = 30, three seeds) the mean relation error rose from 0.058 m to
  // 0.085–0.146 m with it. See docs/ACCURACY.md.
  bool freeCellCheck = false;
  // The paper's Algorithm 1 (off by default, as in slam_gmapping where these are dead).
  bool improved_proposal = false;
  double llsamplerange = 0.01;
  double llsamplestep = 0.01;
  double lasamplerange = 0.005;
  double lasamplestep = 0.005;

  friend bool operator==(const MatcherOptions&, const MatcherOptions&) = default;
};

// A scan with everything that does not depend on the pose precomputed once: beam directions in the
// robot frame (no trigonometry per beam and pose), which beams take part in matching and which are
// registered into the map.
struct PreparedScan {
  struct Beam {
    float range;     // metres, clamped to the usable range for registration
    float cos_angle; // beam direction in the robot's base frame
    float sin_angle;
    bool matched;    // used by score and likelihood (lskip, range > 0, ≤ usable range)
    bool registered; // endpoint registered into the particle map (valid and < usable range)
  };
  geometry::Pose2 mount;  // laser in the base frame
  double usable_range = 0.0;
  std::vector<Beam> beams;
};

PreparedScan PrepareScan(const geometry::LaserScan& scan, const MatcherOptions& options);

struct MatchResult {
  geometry::Pose2 pose;        // corrected pose (or the start pose when matching failed)
  double score = 0.0;          // best hill-climbing score
  double log_likelihood = 0.0; // added to the particle's log-weight
  int matched_beams = 0;       // beams with a matching cell at the final pose
  int evaluations = 0;         // score evaluations spent
  friend bool operator==(const MatchResult&, const MatchResult&) = default;
};

// Sum over matched beams of exp(-d²/sigma) at `pose`, d the distance from the endpoint to the mean
// hit point of the nearest suitable occupied cell.
double Score(const grid::OccupancyGrid& map, const geometry::Pose2& pose, const PreparedScan& scan,
             const MatcherOptions& options);

struct LikelihoodAndScore {
  double log_likelihood = 0.0;
  double score = 0.0;
  int matched_beams = 0;
};
LikelihoodAndScore Likelihood(const grid::OccupancyGrid& map, const geometry::Pose2& pose,
                              const PreparedScan& scan, const MatcherOptions& options);

// GMapping's hill climbing from `start`. Returns the best pose and its score.
MatchResult HillClimb(const grid::OccupancyGrid& map, const geometry::Pose2& start,
                      const PreparedScan& scan, const MatcherOptions& options);

// Standard-normal draws given by the caller (the main robot's counter-based generator), used only
// by the improved proposal to sample from the Gaussian around the optimum. Matching itself draws
// nothing, so it gives the same bits wherever it runs.
using ProposalNoise = std::array<double, 3>;

// The per-particle scan match: hill climbing, minimumScore check, likelihood or improved proposal.
MatchResult MatchParticle(const grid::OccupancyGrid& map, const geometry::Pose2& start,
                          const PreparedScan& scan, const MatcherOptions& options,
                          const ProposalNoise& noise = {});

// Registers the endpoints of the scan seen from `pose` into the particle map (as GMapping does for
// particle maps: hits only, no free-space rays).
void IntegrateScan(grid::OccupancyGrid& map, const geometry::Pose2& pose, const PreparedScan& scan);

// Registers the scan with free space along each beam (for the published map). A ray is traced for
// at most kMaxTraceCells cells (819 m at 5 cm, 164 m at 1 cm: the side of the largest grid's
// square); a reading beyond leaves no endpoint.
inline constexpr int kMaxTraceCells = 1 << 14;
void IntegrateScanWithFreeSpace(grid::OccupancyGrid& map, const geometry::Pose2& pose,
                                const PreparedScan& scan);

}  // namespace dgmap::matching
