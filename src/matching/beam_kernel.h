#pragma once
// The inner loop of the beam score, several beams per instruction: for a batch of beam endpoints,
// the squared distance from each endpoint to the mean hit point of the nearest occupied cell in
// the (2k+1)² window around it. Written once with Highway and dispatched at run time to the best
// instruction set of the machine (AVX2 or AVX-512 on x86-64, NEON or SVE on ARM, plain scalar
// code elsewhere). It computes in double with the scalar search's operations in the same order,
// so every instruction set gives the scalar search's bits.

#include <cstddef>
#include <limits>

#include "grid/occupancy_grid.h"

namespace dgmap::matching::detail {

// Larger windows take the scalar search (the kernel reads its zero cells within this reach).
inline constexpr int kMaxVectorKernel = 3;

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
// or kWindowLeavesPatch. kernel ≤ kMaxVectorKernel.
void NearestSquaredBatch(const grid::OccupancyGrid& map, int kernel, const EndpointBatch& batch,
                         double* squared_distance);

// The instruction set the dispatcher chose on this machine ("AVX2", "NEON", …).
const char* VectorTarget();

}  // namespace dgmap::matching::detail
