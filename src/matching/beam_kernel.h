#pragma once
// The inner loop of the beam score, several beams per instruction: for a batch of beam endpoints,
// the squared distance from each endpoint to the mean hit point of the nearest occupied cell in
// the (2k+1)² window around it. Written once with Highway and dispatched at run time to the best
// instruction set of the machine (AVX2 or AVX-512 on x86-64, NEON or SVE on ARM, plain scalar
// code elsewhere). It computes in double with the scalar search's operations in the same order,
// so every instruction set gives the scalar search's bits.

#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "grid/occupancy_grid.h"

namespace dgmap::matching::detail {

// exp(-a) for a ≥ 0. Score arguments are small (d² / sigma with d under two cells: at most 0.4 with
// the defaults), where a table with linear interpolation is within 2e-9 of exp and much cheaper
// than a libm call in this latency-bound loop; larger arguments take std::exp.
inline constexpr int kExpTableSize = 4096;
inline constexpr double kExpTableRange = 0.5;

constexpr double TaylorExpNegative(double a) {
  double term = 1.0, sum = 1.0;
  for (int k = 1; k < 25; ++k) {
    term *= -a / k;
    sum += term;
  }
  return sum;
}

constexpr std::array<double, kExpTableSize + 2> MakeExpTable() {
  std::array<double, kExpTableSize + 2> table{};
  for (int i = 0; i < kExpTableSize + 2; ++i)
    table[i] = TaylorExpNegative(kExpTableRange * i / kExpTableSize);
  return table;
}

inline constexpr std::array<double, kExpTableSize + 2> kExpTable = MakeExpTable();

inline double ExpNegative(double a) {
  if (a >= kExpTableRange) return std::exp(-a);
  const double position = a * (kExpTableSize / kExpTableRange);
  const int index = static_cast<int>(position);
  const double fraction = position - index;
  return kExpTable[index] + fraction * (kExpTable[index + 1] - kExpTable[index]);
}

// Larger windows take the scalar search (the kernel reads its zero cells within this reach).
inline constexpr int kMaxVectorKernel = 3;

// Callers round batches up to a multiple of this many beams (any finite values beyond the real
// ones), so that the kernels run whole vectors only (up to 1024-bit vectors of doubles).
inline constexpr std::size_t kBeamPadding = 16;

struct EndpointBatch {
  // Beam endpoints relative to the laser, in cell units (range · direction / delta), per beam.
  const double* offset_x = nullptr;
  const double* offset_y = nullptr;
  std::size_t count = 0;
  // The laser in cell units (world / delta).
  double origin_x = 0.0;
  double origin_y = 0.0;
};

// What the kernel returns for a beam whose window reaches into another patch than its endpoint's
// (about one beam in eight with k = 1): the caller searches those beams itself.
inline constexpr double kWindowLeavesPatch = std::numeric_limits<double>::lowest();

// For every beam i of the batch, squared_distance[i] is the squared distance in cell units to the
// nearest occupied cell's mean hit point in the window, −1 when no cell in the window is occupied,
// or kWindowLeavesPatch. kernel ≤ kMaxVectorKernel, and grid::OccupancyGrid::PatchTableReadable()
// (the kernels gather patch addresses from the grid's table).
void NearestSquaredBatch(const grid::OccupancyGrid& map, int kernel, const EndpointBatch& batch,
                         double* squared_distance);

// The same for endpoints given in cell units (world / delta) whose windows may reach into other
// patches: a patch lookup per cell. count is padded as above.
void NearestSquaredAnywhere(const grid::OccupancyGrid& map, int kernel, const double* endpoint_x,
                            const double* endpoint_y, std::size_t count, double* squared_distance);

// weight[i] = ExpNegative(squared_distance[i] · squared_resolution · inverse_sigma) for
// squared_distance[i] ≥ 0 (the score of a matched beam), 0 for a negative one.
void ScoreWeights(const double* squared_distance, std::size_t count, double squared_resolution,
                  double inverse_sigma, double* weight);

// The instruction set the dispatcher chose on this machine ("AVX2", "NEON", …).
const char* VectorTarget();
// The compiled instruction sets this machine can run, best first, and a way to choose one (for
// tests and benchmarks; not thread-safe: call before matching starts).
std::vector<std::string> RunnableVectorTargets();
bool UseVectorTarget(const std::string& name);

}  // namespace dgmap::matching::detail
