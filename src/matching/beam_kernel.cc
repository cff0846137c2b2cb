// Compiled once per instruction set by Highway's foreach_target (this file includes itself).
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "matching/beam_kernel.cc"
#include <hwy/foreach_target.h>  // before highway.h
#include <hwy/highway.h>

#include <bit>
#include <cstdint>
#include <limits>

#include "matching/beam_kernel.h"

#ifndef DGMAP_MATCHING_BEAM_KERNEL_ONCE
#define DGMAP_MATCHING_BEAM_KERNEL_ONCE
namespace dgmap::matching::detail {

static_assert(std::endian::native == std::endian::little, "cells are read as little-endian words");
static_assert(sizeof(grid::Cell) == 8 && sizeof(std::uintptr_t) == 8);

// Lanes without a patch read zero cells (never occupied) from here, so that every gather reads
// valid memory; the window offsets of kMaxVectorKernel stay inside.
inline constexpr int kZeroReach = kMaxVectorKernel * (grid::kPatchSize + 1);
alignas(64) inline const std::uint64_t kZeroCells[2 * kZeroReach + 1] = {};

}  // namespace dgmap::matching::detail
#endif

HWY_BEFORE_NAMESPACE();
namespace dgmap::matching::detail {
namespace HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

// One vector of beams starting at index i (lanes of D).
template <int kernel, class D>
HWY_INLINE void NearestSquaredLanes(D d, const grid::OccupancyGrid& map,
                                    const EndpointBatch& batch, std::size_t i,
                                    double* HWY_RESTRICT squared_distance) {
  const hn::RebindToSigned<D> di;
  const hn::RebindToUnsigned<D> du;
  using VI = hn::Vec<decltype(di)>;
  using VU = hn::Vec<decltype(du)>;

  // Endpoints in cell units, their cells (grid::CellFloor: clamped, then floor) and the position
  // inside the cell; the same operations as the scalar search.
  const auto ex = hn::Add(hn::Set(d, batch.origin_x), hn::LoadU(d, batch.offset_x + i));
  const auto ey = hn::Add(hn::Set(d, batch.origin_y), hn::LoadU(d, batch.offset_y + i));
  const auto limit = hn::Set(d, grid::kMaxCellIndex);
  const auto cell_x = hn::Floor(hn::Min(hn::Max(ex, hn::Neg(limit)), limit));
  const auto cell_y = hn::Floor(hn::Min(hn::Max(ey, hn::Neg(limit)), limit));
  const auto fx = hn::Sub(ex, cell_x);
  const auto fy = hn::Sub(ey, cell_y);

  // Table arithmetic on integral doubles (exact below 2^53): cells relative to the table's corner,
  // the patch entry and the cell inside the patch.
  constexpr double kSize = grid::kPatchSize;
  const auto table_x = hn::Sub(cell_x, hn::Set(d, kSize * map.origin_x()));
  const auto table_y = hn::Sub(cell_y, hn::Set(d, kSize * map.origin_y()));
  const auto zero = hn::Zero(d);
  const auto inside = hn::And(hn::And(hn::Ge(table_x, zero), hn::Lt(table_x, hn::Set(d, kSize * map.width()))),
                              hn::And(hn::Ge(table_y, zero), hn::Lt(table_y, hn::Set(d, kSize * map.height()))));
  const auto size = hn::Set(d, kSize);
  const auto column = hn::Floor(hn::Mul(table_x, hn::Set(d, 1.0 / kSize)));
  const auto row = hn::Floor(hn::Mul(table_y, hn::Set(d, 1.0 / kSize)));
  const auto local_x = hn::Sub(table_x, hn::Mul(column, size));
  const auto local_y = hn::Sub(table_y, hn::Mul(row, size));
  // The window lies in the endpoint's patch when the local cell is at least `kernel` from its edges.
  const auto low = hn::Set(d, kernel);
  const auto high = hn::Set(d, kSize - 1 - kernel);
  const auto within = hn::And(hn::And(hn::Ge(local_x, low), hn::Le(local_x, high)),
                              hn::And(hn::Ge(local_y, low), hn::Le(local_y, high)));
  // Integral doubles of magnitude < 2^51 to integers: add 1.5·2^52 and take the low bits.
  const auto magic = hn::Set(d, 6755399441055744.0);
  const VU magic_bits = hn::BitCast(du, magic);
  const auto entry = hn::IfThenElseZero(inside, hn::Add(hn::Mul(row, hn::Set(d, map.width())), column));
  const VU entry_index = hn::Sub(hn::BitCast(du, hn::Add(entry, magic)), magic_bits);
  const VU address =
      hn::GatherIndex(du, reinterpret_cast<const std::uint64_t*>(map.patch_addresses()),
                      hn::BitCast(di, entry_index));
  // Lanes outside the table or without a patch read the zero cells: a window there holds no cell,
  // as in the scalar search's fast path.
  const auto read = hn::And(hn::RebindMask(du, hn::And(inside, within)), hn::Ne(address, hn::Zero(du)));
  const auto cell_bytes = hn::Mul(hn::Add(hn::Mul(local_y, size), local_x), hn::Set(d, sizeof(grid::Cell)));
  const VU cell_offset = hn::Sub(hn::BitCast(du, hn::Add(cell_bytes, magic)), magic_bits);

  // Byte offset of the window's centre cell from the zero cells.
  const std::uint64_t base = reinterpret_cast<std::uintptr_t>(&kZeroCells[kZeroReach]);
  const VU centre = hn::Add(hn::Sub(address, hn::Set(du, base)), cell_offset);
  const VI offset = hn::BitCast(di, hn::IfThenElseZero(read, centre));
  const std::uint64_t* cells = &kZeroCells[kZeroReach];

  const VU low16 = hn::Set(du, 0xFFFF);
  // A 16-bit offset o to o / 65536 exactly: o in the mantissa of 2^36, minus 2^36.
  const VU exponent = hn::Set(du, 0x4230000000000000ULL);
  const auto two36 = hn::Set(d, 68719476736.0);
  static_assert(grid::Cell::kOffsetScale == 65536.0);
  const auto infinity = hn::Set(d, std::numeric_limits<double>::infinity());
  auto best = infinity;
  for (int dy = -kernel; dy <= kernel; ++dy) {
    const auto relative_y = hn::Sub(fy, hn::Set(d, static_cast<double>(dy)));
    for (int dx = -kernel; dx <= kernel; ++dx) {
      const auto relative_x = hn::Sub(fx, hn::Set(d, static_cast<double>(dx)));
      const VU cell = hn::GatherOffset(
          du, cells, hn::Add(offset, hn::Set(di, std::int64_t{8} * (dy * grid::kPatchSize + dx))));
      // Cell fields in memory order: offset_x, offset_y, hits, visits (16 bits each).
      const VU hits = hn::And(hn::ShiftRight<32>(cell), low16);
      const VU visits = hn::ShiftRight<48>(cell);
      const auto occupied = hn::Gt(hn::BitCast(di, hn::Add(hn::ShiftLeft<3>(hits), hn::ShiftLeft<1>(hits))),
                                   hn::BitCast(di, visits));
      const auto mean_x = hn::Sub(hn::BitCast(d, hn::Or(hn::And(cell, low16), exponent)), two36);
      const auto mean_y =
          hn::Sub(hn::BitCast(d, hn::Or(hn::And(hn::ShiftRight<16>(cell), low16), exponent)), two36);
      const auto mx = hn::Sub(relative_x, mean_x);
      const auto my = hn::Sub(relative_y, mean_y);
      const auto d2 = hn::Add(hn::Mul(mx, mx), hn::Mul(my, my));
      best = hn::IfThenElse(hn::RebindMask(d, occupied), hn::Min(best, d2), best);
    }
  }
  const auto none = hn::Eq(best, infinity);
  auto result = hn::IfThenElse(none, hn::Set(d, -1.0), best);
  result = hn::IfThenElse(hn::Not(within), hn::Set(d, kWindowLeavesPatch), result);
  hn::StoreU(result, d, squared_distance + i);
}

template <int kernel>
void NearestSquaredLoop(const grid::OccupancyGrid& map, const EndpointBatch& batch,
                        double* HWY_RESTRICT squared_distance) {
  const hn::ScalableTag<double> d;
  const std::size_t lanes = hn::Lanes(d);
  std::size_t i = 0;
  for (; i + lanes <= batch.count; i += lanes) NearestSquaredLanes<kernel>(d, map, batch, i, squared_distance);
  const hn::CappedTag<double, 1> d1;
  for (; i < batch.count; ++i) NearestSquaredLanes<kernel>(d1, map, batch, i, squared_distance);
}

void NearestSquaredBatch(const grid::OccupancyGrid& map, int kernel, const EndpointBatch& batch,
                         double* HWY_RESTRICT squared_distance) {
  static_assert(kMaxVectorKernel == 3);
  switch (kernel) {
    case 0: return NearestSquaredLoop<0>(map, batch, squared_distance);
    case 1: return NearestSquaredLoop<1>(map, batch, squared_distance);
    case 2: return NearestSquaredLoop<2>(map, batch, squared_distance);
    default: return NearestSquaredLoop<3>(map, batch, squared_distance);
  }
}

// ExpNegative's table interpolation for every lane; arguments beyond the table take std::exp.
template <class D>
HWY_INLINE void ScoreWeightLanes(D d, const double* HWY_RESTRICT squared_distance, std::size_t i,
                                 double squared_resolution, double inverse_sigma,
                                 double* HWY_RESTRICT weight) {
  const hn::RebindToSigned<D> di;
  const auto d2 = hn::LoadU(d, squared_distance + i);
  const auto matched = hn::Ge(d2, hn::Zero(d));
  const auto argument = hn::Mul(hn::Mul(d2, hn::Set(d, squared_resolution)), hn::Set(d, inverse_sigma));
  const auto in_table = hn::And(matched, hn::Lt(argument, hn::Set(d, kExpTableRange)));
  const auto position =
      hn::IfThenElseZero(in_table, hn::Mul(argument, hn::Set(d, kExpTableSize / kExpTableRange)));
  const auto truncated = hn::Floor(position);  // position ≥ 0: static_cast<int>
  const auto magic = hn::Set(d, 6755399441055744.0);
  const auto index = hn::Sub(hn::BitCast(di, hn::Add(truncated, magic)), hn::BitCast(di, magic));
  const auto fraction = hn::Sub(position, truncated);
  const auto at = hn::GatherIndex(d, kExpTable.data(), index);
  const auto next = hn::GatherIndex(d, kExpTable.data() + 1, index);
  const auto value = hn::Add(at, hn::Mul(fraction, hn::Sub(next, at)));
  hn::StoreU(hn::IfThenElseZero(in_table, value), d, weight + i);
  if (HWY_UNLIKELY(!hn::AllTrue(d, hn::Or(in_table, hn::Not(matched))))) {
    for (std::size_t k = i; k < i + hn::Lanes(d); ++k)
      if (squared_distance[k] >= 0.0) weight[k] = ExpNegative(squared_distance[k] * squared_resolution * inverse_sigma);
  }
}

void ScoreWeights(const double* HWY_RESTRICT squared_distance, std::size_t count,
                  double squared_resolution, double inverse_sigma, double* HWY_RESTRICT weight) {
  const hn::ScalableTag<double> d;
  const std::size_t lanes = hn::Lanes(d);
  std::size_t i = 0;
  for (; i + lanes <= count; i += lanes)
    ScoreWeightLanes(d, squared_distance, i, squared_resolution, inverse_sigma, weight);
  const hn::CappedTag<double, 1> d1;
  for (; i < count; ++i) ScoreWeightLanes(d1, squared_distance, i, squared_resolution, inverse_sigma, weight);
}

}  // namespace HWY_NAMESPACE
}  // namespace dgmap::matching::detail
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace dgmap::matching::detail {
namespace {

// The run-time choice among the compiled instruction sets (Highway's own dispatcher lives in
// libhwy.so, whose static initialiser executes RDTSCP, which valgrind cannot run; the choice is
// a few feature tests).
using BatchFunction = void (*)(const grid::OccupancyGrid&, int, const EndpointBatch&, double*);
using WeightFunction = void (*)(const double*, std::size_t, double, double, double*);
struct Choice {
  BatchFunction batch;
  WeightFunction weights;
  const char* name;
};

Choice Choose() {
#if HWY_ARCH_X86
  __builtin_cpu_init();
  const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
                    __builtin_cpu_supports("bmi") && __builtin_cpu_supports("bmi2") &&
                    __builtin_cpu_supports("f16c") && __builtin_cpu_supports("aes") &&
                    __builtin_cpu_supports("pclmul");
#if HWY_TARGETS & HWY_AVX3
  if (avx2 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
      __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512bw"))
    return {&N_AVX3::NearestSquaredBatch, &N_AVX3::ScoreWeights, hwy::TargetName(HWY_AVX3)};
#endif
#if HWY_TARGETS & HWY_AVX2
  if (avx2) return {&N_AVX2::NearestSquaredBatch, &N_AVX2::ScoreWeights, hwy::TargetName(HWY_AVX2)};
#endif
#if HWY_TARGETS & HWY_SSE4
  if (__builtin_cpu_supports("sse4.2") && __builtin_cpu_supports("aes") &&
      __builtin_cpu_supports("pclmul"))
    return {&N_SSE4::NearestSquaredBatch, &N_SSE4::ScoreWeights, hwy::TargetName(HWY_SSE4)};
#endif
#endif
  // Elsewhere the instruction set the compiler targets (NEON on 64-bit ARM).
  return {&HWY_STATIC_DISPATCH(NearestSquaredBatch), &HWY_STATIC_DISPATCH(ScoreWeights),
          hwy::TargetName(HWY_STATIC_TARGET)};
}

const Choice& Chosen() {
  static const Choice choice = Choose();
  return choice;
}

}  // namespace

void NearestSquaredBatch(const grid::OccupancyGrid& map, int kernel, const EndpointBatch& batch,
                         double* squared_distance) {
  if (batch.count == 0) return;
  if (map.width() == 0) {  // an empty map: no cell anywhere
    for (std::size_t i = 0; i < batch.count; ++i) squared_distance[i] = -1.0;
    return;
  }
  Chosen().batch(map, kernel, batch, squared_distance);
}

void ScoreWeights(const double* squared_distance, std::size_t count, double squared_resolution,
                  double inverse_sigma, double* weight) {
  Chosen().weights(squared_distance, count, squared_resolution, inverse_sigma, weight);
}

const char* VectorTarget() { return Chosen().name; }

}  // namespace dgmap::matching::detail
#endif
