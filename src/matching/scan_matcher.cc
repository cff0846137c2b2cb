#include "matching/scan_matcher.h"

#include <algorithm>
#include <bit>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <span>

#include "matching/beam_kernel.h"

namespace dgmap::matching {
namespace {

using geometry::Point2;
using geometry::Pose2;
using grid::Cell;
using grid::CellIndex;
using grid::OccupancyGrid;

using detail::ExpNegative;

// The beam origin (the laser centre) in the world for a robot at `pose`.
Point2 LaserOrigin(const Pose2& pose, const PreparedScan& scan) {
  return geometry::Transform(pose, scan.mount.translation());
}

// Finds, among the (2k+1)² cells around an endpoint, the occupied cell whose mean hit point is
// nearest to the endpoint and whose neighbour one step back along the beam is free. Returns the
// squared distance, or a negative value when no cell qualifies.
//
// The original GMapping computes the "one step back" offset by passing a relative vector through
// world2map, which lands about a map-half away on an unknown cell, so its free-cell test never
// rejects anything. Here the offset is the neighbour cell one step back along the beam, as
// intended: a hit behind another hit does not match.
class KernelSearch {
 public:
  KernelSearch(const OccupancyGrid& map, int kernel_size, bool free_cell_check)
      : map_(map), kernel_(kernel_size), free_cell_check_(free_cell_check) {}

  // (ex, ey): the endpoint in cell units (world / delta), inside cell `hit`. Returns the squared
  // distance in cell units.
  double NearestSquared(double ex, double ey, CellIndex hit, int free_dx, int free_dy) const {
    const int margin = kernel_ + 1;  // the free-cell neighbour is at most one cell further out
    const int local_x = hit.x & grid::kPatchMask;
    const int local_y = hit.y & grid::kPatchMask;
    // The endpoint relative to the corner of its cell.
    const double fx = ex - hit.x, fy = ey - hit.y;
    if (local_x >= margin && local_x < grid::kPatchSize - margin && local_y >= margin &&
        local_y < grid::kPatchSize - margin) {
      // Fast path: the whole neighbourhood lies in one patch.
      const grid::Patch* patch = map_.FindPatch(hit.x >> grid::kPatchBits, hit.y >> grid::kPatchBits);
      if (!patch) return -1.0;
      return Search(fx, fy, [&](int dx, int dy) -> const Cell* {
        return &patch->at(local_x + dx, local_y + dy);
      }, free_dx, free_dy);
    }
    return Search(fx, fy, [&](int dx, int dy) { return map_.Find({hit.x + dx, hit.y + dy}); },
                  free_dx, free_dy);
  }

 private:
  template <typename Lookup>
  double Search(double fx, double fy, const Lookup& lookup, int free_dx, int free_dy) const {
    constexpr double kScale = 1.0 / Cell::kOffsetScale;
    double best = -1.0;
    for (int dx = -kernel_; dx <= kernel_; ++dx) {
      const double relative_x = fx - dx;
      for (int dy = -kernel_; dy <= kernel_; ++dy) {
        const Cell* cell = lookup(dx, dy);
        // Most cells around an endpoint are unknown (visits 0), which this test rejects too.
        if (cell == nullptr || 10 * static_cast<int>(cell->hits) <= static_cast<int>(cell->visits)) continue;
        if (free_cell_check_) {
          const Cell* behind = lookup(dx + free_dx, dy + free_dy);
          if (behind != nullptr && !behind->free()) continue;
        }
        const double mx = relative_x - cell->offset_x * kScale;
        const double my = fy - dy - cell->offset_y * kScale;
        const double d2 = mx * mx + my * my;
        if (best < 0.0 || d2 < best) best = d2;
      }
    }
    return best;
  }

  const OccupancyGrid& map_;
  int kernel_;
  bool free_cell_check_;
};

// Calls visit(squared_distance_in_metres_or_negative) for every matched beam at `pose`, one beam
// at a time (the free-cell check and windows wider than the vector kernel's).
template <typename Visit>
void ForEachMatchedBeamScalar(const OccupancyGrid& map, const Pose2& pose, const PreparedScan& scan,
                        const MatcherOptions& options, Visit&& visit) {
  const double c = std::cos(pose.theta);
  const double s = std::sin(pose.theta);
  const Point2 origin = LaserOrigin(pose, scan);
  // Work in cell units, so that cell indexes are floors and offsets need no scaling.
  const double inverse_resolution = 1.0 / map.resolution();
  const double squared_resolution = map.resolution() * map.resolution();
  const double ox = origin.x * inverse_resolution, oy = origin.y * inverse_resolution;
  const KernelSearch search(map, options.kernelSize, options.freeCellCheck);
  for (const PreparedScan::Beam& beam : scan.beams) {
    if (!beam.matched) continue;
    const double dx = c * beam.cos_angle - s * beam.sin_angle;
    const double dy = s * beam.cos_angle + c * beam.sin_angle;
    const double range = beam.range * inverse_resolution;
    const double ex = ox + range * dx;
    const double ey = oy + range * dy;
    const CellIndex hit{grid::CellFloor(ex), grid::CellFloor(ey)};
    // The neighbour cell one step back towards the laser: each component of √2·direction rounded,
    // so (−1, 0) for a beam along +x and (−1, −1) along the diagonal.
    int free_dx = 0, free_dy = 0;
    if (options.freeCellCheck) {
      free_dx = -static_cast<int>(std::lround(std::numbers::sqrt2 * dx));
      free_dy = -static_cast<int>(std::lround(std::numbers::sqrt2 * dy));
    }
    const double d2 = search.NearestSquared(ex, ey, hit, free_dx, free_dy);
    visit(d2 < 0.0 ? d2 : d2 * squared_resolution);
  }
}

// The beam loop of one scan match: everything that does not change between the poses the hill
// climber tries is kept. Per heading, the beam endpoints relative to the laser (the four
// translations of a step share their heading, and a heading the climber moves to was a candidate
// before); per pose, the nearest-cell search runs several beams per instruction
// (detail::NearestSquaredBatch, one patch lookup per beam), and the beams whose window leaves the
// endpoint's patch go through detail::NearestSquaredAnywhere (a lookup per cell). The arithmetic
// is the scalar loop's, in the same order: the same bits.
class BeamEvaluator {
 public:
  BeamEvaluator(const OccupancyGrid& map, const PreparedScan& scan, const MatcherOptions& options)
      : map_(map), scan_(scan), options_(options),
        vector_(!options.freeCellCheck && options.kernelSize >= 0 &&
                options.kernelSize <= detail::kMaxVectorKernel &&
                OccupancyGrid::PatchTableReadable()) {
    if (!vector_) return;
    for (const PreparedScan::Beam& beam : scan.beams)
      if (beam.matched) matched_.push_back(&beam);
    const std::size_t padding = detail::kBeamPadding;
    padded_ = (matched_.size() + padding - 1) / padding * padding;
    squared_.resize(padded_);
    weights_.resize(padded_);
    far_x_.resize(padded_);
    far_y_.resize(padded_);
    far_squared_.resize(padded_);
    far_index_.resize(padded_);
  }

  // Calls visit(squared_distance_in_metres_or_negative) for every matched beam at `pose`.
  template <typename Visit>
  void ForEachMatchedBeam(const Pose2& pose, Visit&& visit) {
    if (!vector_) return ForEachMatchedBeamScalar(map_, pose, scan_, options_, visit);
    const double squared_resolution = map_.resolution() * map_.resolution();
    for (const double d2 : SquaredDistances(pose).first(matched_.size()))
      visit(d2 < 0.0 ? d2 : d2 * squared_resolution);
  }

  // GMapping's score at `pose`: the sum over matched beams of exp(−d²/sigma).
  double Score(const Pose2& pose) {
    double score = 0.0;
    const double inverse_sigma = 1.0 / options_.sigma;
    if (!vector_) {
      ForEachMatchedBeamScalar(map_, pose, scan_, options_, [&](double d2) {
        if (d2 >= 0.0) score += ExpNegative(d2 * inverse_sigma);
      });
      return score;
    }
    const std::span<const double> squared = SquaredDistances(pose);
    detail::ScoreWeights(squared.data(), squared.size(), map_.resolution() * map_.resolution(),
                         inverse_sigma, weights_.data());
    // Summed in beam order, as the scalar loop does (an unmatched beam adds 0).
    for (std::size_t i = 0; i < matched_.size(); ++i) score += weights_[i];
    return score;
  }

 private:
  // Squared distances in cell units per matched beam (negative: no cell), padded to whole vectors.
  std::span<const double> SquaredDistances(const Pose2& pose) {
    const Point2 origin = LaserOrigin(pose, scan_);
    const double inverse_resolution = 1.0 / map_.resolution();
    const double ox = origin.x * inverse_resolution, oy = origin.y * inverse_resolution;
    const Heading& heading = EndpointsAt(pose.theta);
    const detail::EndpointBatch batch{heading.x.data(), heading.y.data(), padded_, ox, oy};
    detail::NearestSquaredBatch(map_, options_.kernelSize, batch, squared_.data());
    // The beams whose window leaves the endpoint's patch, gathered for the kernel that looks up
    // each cell's patch.
    std::size_t far = 0;
    for (std::size_t i = 0; i < matched_.size(); ++i) {
      if (squared_[i] != detail::kWindowLeavesPatch) continue;
      far_x_[far] = ox + heading.x[i];
      far_y_[far] = oy + heading.y[i];
      far_index_[far++] = i;
    }
    if (far == 0) return squared_;
    const std::size_t padded_far = (far + detail::kBeamPadding - 1) / detail::kBeamPadding * detail::kBeamPadding;
    std::fill(far_x_.begin() + far, far_x_.begin() + padded_far, 0.0);
    std::fill(far_y_.begin() + far, far_y_.begin() + padded_far, 0.0);
    detail::NearestSquaredAnywhere(map_, options_.kernelSize, far_x_.data(), far_y_.data(), padded_far,
                                   far_squared_.data());
    for (std::size_t k = 0; k < far; ++k) squared_[far_index_[k]] = far_squared_[k];
    return squared_;
  }

  struct Heading {
    std::uint64_t theta_bits = 0;
    std::vector<double> x, y;  // range · direction in cell units, per matched beam
  };

  // The endpoints at heading theta, from the last few headings seen or computed now.
  const Heading& EndpointsAt(double theta) {
    const std::uint64_t bits = std::bit_cast<std::uint64_t>(theta);
    for (int k = 0; k < filled_; ++k)
      if (headings_[k].theta_bits == bits) return headings_[k];
    Heading& heading = headings_[next_];
    next_ = (next_ + 1) % static_cast<int>(headings_.size());
    filled_ = std::min(filled_ + 1, static_cast<int>(headings_.size()));
    heading.theta_bits = bits;
    heading.x.resize(padded_);  // the padding stays 0: endpoints at the laser, never read
    heading.y.resize(padded_);
    const double c = std::cos(theta);
    const double s = std::sin(theta);
    const double inverse_resolution = 1.0 / map_.resolution();
    for (std::size_t i = 0; i < matched_.size(); ++i) {
      const PreparedScan::Beam& beam = *matched_[i];
      const double dx = c * beam.cos_angle - s * beam.sin_angle;
      const double dy = s * beam.cos_angle + c * beam.sin_angle;
      const double range = beam.range * inverse_resolution;
      heading.x[i] = range * dx;
      heading.y[i] = range * dy;
    }
    return heading;
  }

  const OccupancyGrid& map_;
  const PreparedScan& scan_;
  const MatcherOptions& options_;
  bool vector_;
  std::vector<const PreparedScan::Beam*> matched_;
  std::size_t padded_ = 0;  // matched beams rounded up to detail::kBeamPadding
  // A step's own heading and its two rotations.
  std::array<Heading, 3> headings_;
  int filled_ = 0;
  int next_ = 0;
  std::vector<double> squared_;
  std::vector<double> weights_;
  // Beams whose window leaves the endpoint's patch: endpoints (cell units), distances, indexes.
  std::vector<double> far_x_, far_y_, far_squared_;
  std::vector<std::size_t> far_index_;
};

double ScoreWith(BeamEvaluator& evaluator, const Pose2& pose, const MatcherOptions&) {
  return evaluator.Score(pose);
}

LikelihoodAndScore LikelihoodWith(BeamEvaluator& evaluator, const Pose2& pose,
                                  const MatcherOptions& options) {
  LikelihoodAndScore result;
  const double inverse_sigma = 1.0 / options.sigma;
  const double inverse_lsigma = 1.0 / options.lsigma;
  const double miss = -0.5 * inverse_lsigma;  // GMapping's null likelihood for an unmatched beam
  evaluator.ForEachMatchedBeam(pose, [&](double d2) {
    if (d2 >= 0.0) {
      result.score += ExpNegative(d2 * inverse_sigma);
      result.log_likelihood -= d2 * inverse_lsigma;
      ++result.matched_beams;
    } else {
      result.log_likelihood += miss;
    }
  });
  return result;
}

}  // namespace

PreparedScan PrepareScan(const geometry::LaserScan& scan, const MatcherOptions& options) {
  PreparedScan prepared;
  prepared.mount = scan.mount;
  const double range_max = options.maxRange > 0.0 ? std::min(options.maxRange, scan.range_max) : scan.range_max;
  prepared.usable_range = options.maxUrange > 0.0 ? std::min(options.maxUrange, range_max) : range_max;
  prepared.beams.reserve(scan.beam_count());
  const int stride = options.lskip + 1;
  for (std::size_t i = 0; i < scan.beam_count(); ++i) {
    const double angle = scan.mount.theta + scan.beam_angle(i);
    const bool valid = scan.is_valid(i) && scan.ranges[i] < range_max;
    const float range = valid ? scan.ranges[i] : 0.0f;
    PreparedScan::Beam beam;
    beam.range = range;
    beam.cos_angle = static_cast<float>(std::cos(angle));
    beam.sin_angle = static_cast<float>(std::sin(angle));
    beam.matched = valid && range <= prepared.usable_range && (static_cast<int>(i) + 1) % stride == 0;
    beam.registered = valid && range < prepared.usable_range;
    prepared.beams.push_back(beam);
  }
  return prepared;
}

double Score(const OccupancyGrid& map, const Pose2& pose, const PreparedScan& scan,
             const MatcherOptions& options) {
  BeamEvaluator evaluator(map, scan, options);
  return ScoreWith(evaluator, pose, options);
}

LikelihoodAndScore Likelihood(const OccupancyGrid& map, const Pose2& pose, const PreparedScan& scan,
                              const MatcherOptions& options) {
  BeamEvaluator evaluator(map, scan, options);
  return LikelihoodWith(evaluator, pose, options);
}

namespace {

// The scores of the poses the hill climber tried at its current step sizes: a climb that turns
// (+x, then +y, then −x) comes back to a pose it tried before, and where the pose is the same bit
// for bit its score is known. (It starts again at each refinement: poses of other step sizes
// rarely recur.)
class ScoreMemo {
 public:
  void Clear() { size_ = 0; }
  const double* Find(const Pose2& pose) const {
    const Key key = KeyOf(pose);
    for (std::size_t i = 0; i < size_; ++i)
      if (entries_[i].key == key) return &entries_[i].score;
    return nullptr;
  }
  void Add(const Pose2& pose, double score) {
    if (size_ < entries_.size()) entries_[size_++] = {KeyOf(pose), score};
  }

 private:
  using Key = std::array<std::uint64_t, 3>;
  static Key KeyOf(const Pose2& pose) {
    return {std::bit_cast<std::uint64_t>(pose.x), std::bit_cast<std::uint64_t>(pose.y),
            std::bit_cast<std::uint64_t>(pose.theta)};
  }
  struct Entry {
    Key key;
    double score;
  };
  std::array<Entry, 64> entries_{};
  std::size_t size_ = 0;
};

MatchResult HillClimbWith(BeamEvaluator& evaluator, const Pose2& start, const MatcherOptions& options) {
  MatchResult result;
  Pose2 current = start;
  double current_score = ScoreWith(evaluator, current, options);
  int evaluations = 1;
  double linear_step = options.lstep;
  double angular_step = options.astep;
  int refinements = 0;
  double best_score = -1.0;
  // The move that led to the current pose, if the steps have not changed since: its opposite
  // leads back to the previous pose, whose score is known to be lower, so it is not evaluated.
  int came_by = -1;
  ScoreMemo memo;
  memo.Add(current, current_score);
  do {
    if (best_score >= current_score) {
      // No move improved: refine the steps.
      ++refinements;
      linear_step *= 0.5;
      angular_step *= 0.5;
      came_by = -1;
      memo.Clear();
      memo.Add(current, current_score);
    }
    best_score = current_score;
    Pose2 best_local = current;
    int best_move = -1;
    const Pose2 moves[6] = {
        {current.x + linear_step, current.y, current.theta},
        {current.x - linear_step, current.y, current.theta},
        {current.x, current.y - linear_step, current.theta},
        {current.x, current.y + linear_step, current.theta},
        {current.x, current.y, current.theta + angular_step},
        {current.x, current.y, current.theta - angular_step},
    };
    for (int move = 0; move < 6; ++move) {
      if (came_by >= 0 && move == (came_by ^ 1)) continue;  // moves come in opposite pairs
      double candidate_score;
      if (const double* known = memo.Find(moves[move])) {
        candidate_score = *known;
      } else {
        candidate_score = ScoreWith(evaluator, moves[move], options);
        memo.Add(moves[move], candidate_score);
        ++evaluations;
      }
      if (candidate_score > current_score) {
        current_score = candidate_score;
        best_local = moves[move];
        best_move = move;
      }
    }
    came_by = best_move;
    current = best_local;
  } while (current_score > best_score || refinements < options.iterations);
  result.pose = {current.x, current.y, geometry::NormalizeAngle(current.theta)};
  result.score = best_score;
  result.evaluations = evaluations;
  return result;
}

// The paper's Algorithm 1: evaluate the observation likelihood on a grid of poses around the
// optimum, fit a Gaussian, sample the new pose from it; the weight is the normaliser η.
void ImprovedProposal(BeamEvaluator& evaluator, const MatcherOptions& options,
                      const ProposalNoise& noise, MatchResult& result) {
  const Pose2 optimum = result.pose;
  const int linear_count =
      options.llsamplestep > 0
          ? grid::CellFloor(options.llsamplerange / options.llsamplestep + 1e-9)
          : 0;
  const int angular_count =
      options.lasamplestep > 0
          ? grid::CellFloor(options.lasamplerange / options.lasamplestep + 1e-9)
          : 0;
  struct Sample {
    double dx, dy, dtheta, log_likelihood;
  };
  std::vector<Sample> samples;
  double max_log = -std::numeric_limits<double>::infinity();
  for (int i = -linear_count; i <= linear_count; ++i) {
    for (int j = -linear_count; j <= linear_count; ++j) {
      for (int k = -angular_count; k <= angular_count; ++k) {
        const Sample sample{i * options.llsamplestep, j * options.llsamplestep, k * options.lasamplestep, 0.0};
        const Pose2 pose{optimum.x + sample.dx, optimum.y + sample.dy, optimum.theta + sample.dtheta};
        const LikelihoodAndScore l = LikelihoodWith(evaluator, pose, options);
        samples.push_back({sample.dx, sample.dy, sample.dtheta, l.log_likelihood});
        max_log = std::max(max_log, l.log_likelihood);
        if (i == 0 && j == 0 && k == 0) result.matched_beams = l.matched_beams;
      }
    }
  }
  result.evaluations += static_cast<int>(samples.size());
  double eta = 0.0;
  double mean[3] = {0, 0, 0};
  for (Sample& s : samples) {
    s.log_likelihood = std::exp(s.log_likelihood - max_log);  // now the relative weight τ_j
    eta += s.log_likelihood;
    mean[0] += s.dx * s.log_likelihood;
    mean[1] += s.dy * s.log_likelihood;
    mean[2] += s.dtheta * s.log_likelihood;
  }
  for (double& m : mean) m /= eta;
  double cov[3][3] = {};
  for (const Sample& s : samples) {
    const double d[3] = {s.dx - mean[0], s.dy - mean[1], s.dtheta - mean[2]};
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) cov[a][b] += d[a] * d[b] * s.log_likelihood;
  }
  for (auto& row : cov)
    for (double& v : row) v /= eta;
  // Cholesky factor L of the covariance (with a tiny jitter so a degenerate fit stays defined).
  double l[3][3] = {};
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b <= a; ++b) {
      double sum = cov[a][b] + (a == b ? 1e-12 : 0.0);
      for (int k = 0; k < b; ++k) sum -= l[a][k] * l[b][k];
      l[a][b] = a == b ? std::sqrt(std::max(sum, 0.0)) : (l[b][b] > 0 ? sum / l[b][b] : 0.0);
    }
  }
  double offset[3];
  for (int a = 0; a < 3; ++a) {
    offset[a] = mean[a];
    for (int k = 0; k <= a; ++k) offset[a] += l[a][k] * noise[k];
  }
  result.pose = {optimum.x + offset[0], optimum.y + offset[1],
                 geometry::NormalizeAngle(optimum.theta + offset[2])};
  result.log_likelihood = max_log + std::log(eta);
}

}  // namespace

MatchResult HillClimb(const OccupancyGrid& map, const Pose2& start, const PreparedScan& scan,
                      const MatcherOptions& options) {
  BeamEvaluator evaluator(map, scan, options);
  return HillClimbWith(evaluator, start, options);
}

MatchResult MatchParticle(const OccupancyGrid& map, const Pose2& start, const PreparedScan& scan,
                          const MatcherOptions& options, const ProposalNoise& noise) {
  BeamEvaluator evaluator(map, scan, options);
  MatchResult result = HillClimbWith(evaluator, start, options);
  if (!(result.score > options.minimumScore)) result.pose = start;
  if (options.improved_proposal) {
    ImprovedProposal(evaluator, options, noise, result);
    return result;
  }
  const LikelihoodAndScore l = LikelihoodWith(evaluator, result.pose, options);
  result.log_likelihood = l.log_likelihood;
  result.matched_beams = l.matched_beams;
  ++result.evaluations;
  return result;
}

void IntegrateScan(OccupancyGrid& map, const Pose2& pose, const PreparedScan& scan) {
  const double c = std::cos(pose.theta);
  const double s = std::sin(pose.theta);
  const Point2 origin = LaserOrigin(pose, scan);
  for (const PreparedScan::Beam& beam : scan.beams) {
    if (!beam.registered) continue;
    const Point2 hit{origin.x + beam.range * (c * beam.cos_angle - s * beam.sin_angle),
                     origin.y + beam.range * (s * beam.cos_angle + c * beam.sin_angle)};
    map.AddHit(hit);
  }
}

void IntegrateScanWithFreeSpace(OccupancyGrid& map, const Pose2& pose, const PreparedScan& scan) {
  const double c = std::cos(pose.theta);
  const double s = std::sin(pose.theta);
  const Point2 origin = LaserOrigin(pose, scan);
  const CellIndex start = map.WorldToCell(origin);
  // Rays stop after kMaxTraceCells, without an endpoint: at fine cells a long ray would take
  // that many steps per beam, and the cells beyond lie off the largest grid's square anyway.
  const double trace_limit = kMaxTraceCells * map.resolution();
  for (const PreparedScan::Beam& beam : scan.beams) {
    if (beam.range <= 0.0f) continue;  // invalid reading: no information
    const double range =
        std::min({static_cast<double>(beam.range), scan.usable_range, trace_limit});
    const Point2 hit{origin.x + range * (c * beam.cos_angle - s * beam.sin_angle),
                     origin.y + range * (s * beam.cos_angle + c * beam.sin_angle)};
    const CellIndex end = map.WorldToCell(hit);
    // Bresenham from the laser to the endpoint; every cell before the endpoint was seen free.
    int x = start.x, y = start.y;
    const int step_x = end.x > x ? 1 : -1, step_y = end.y > y ? 1 : -1;
    const int dx = std::abs(end.x - x), dy = -std::abs(end.y - y);
    int error = dx + dy;
    while (x != end.x || y != end.y) {
      map.AddMiss({x, y});
      const int e2 = 2 * error;
      if (e2 >= dy) {
        error += dy;
        x += step_x;
      }
      if (e2 <= dx) {
        error += dx;
        y += step_y;
      }
    }
    if (beam.registered && beam.range < trace_limit) map.AddHit(hit);
  }
}

}  // namespace dgmap::matching
