// Compiled once per instruction set by Highway's foreach_target (this file includes itself).
#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "matching/beam_kernel.cc"
#include <hwy/foreach_target.h>  // before highway.h
#include <hwy/highway.h>
#if HWY_ARCH_X86
#include <cpuid.h>
#endif

#include <bit>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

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

// Integral doubles of magnitude < 2^51 to 64-bit integers: add 1.5·2^52 and take the low bits.
template <class D>
HWY_INLINE hn::Vec<hn::RebindToUnsigned<D>> ToInteger(D d, hn::Vec<D> v) {
  const hn::RebindToUnsigned<D> du;
  const auto magic = hn::Set(d, 6755399441055744.0);
  return hn::Sub(hn::BitCast(du, hn::Add(v, magic)), hn::BitCast(du, magic));
}

// grid::CellFloor for every lane: clamped, then floor (as an integral double).
template <class D>
HWY_INLINE hn::Vec<D> CellFloor(D d, hn::Vec<D> v) {
  const auto limit = hn::Set(d, grid::kMaxCellIndex);
  return hn::Floor(hn::Min(hn::Max(v, hn::Neg(limit)), limit));
}

// An endpoint coordinate (cell units) to its position inside its cell (as the scalar search
// computes it) and its cell's coordinate relative to the table's corner (an integral double).
template <class D>
HWY_INLINE void SplitCoordinate(D d, hn::Vec<D> coordinate, int table_origin, hn::Vec<D>& fraction,
                                hn::Vec<D>& table) {
  const auto cell = CellFloor(d, coordinate);
  fraction = hn::Sub(coordinate, cell);
  table = hn::Sub(cell, hn::Set(d, double{grid::kPatchSize} * table_origin));
}

// The nearest squared distance found, or −1 when no cell was occupied.
template <class D>
HWY_INLINE hn::Vec<D> FoundOrMinusOne(D d, hn::Vec<D> best) {
  return hn::IfThenElse(hn::Eq(best, hn::Set(d, std::numeric_limits<double>::infinity())),
                        hn::Set(d, -1.0), best);
}

// A cell's coordinate inside its patch, from a table coordinate.
template <class D>
HWY_INLINE hn::Vec<D> Local(D d, hn::Vec<D> table) {
  constexpr double kSize = grid::kPatchSize;
  return hn::Sub(table,
                 hn::Mul(hn::Floor(hn::Mul(table, hn::Set(d, 1.0 / kSize))), hn::Set(d, kSize)));
}

// Byte offsets of the cells at table coordinates (table_x, table_y) from the zero cells; a cell
// outside the table or in a patch never written reads as a zero cell (offset 0).
template <class D>
HWY_INLINE hn::Vec<hn::RebindToSigned<D>> CellOffsets(D d, const grid::OccupancyGrid& map,
                                                      hn::Vec<D> table_x, hn::Vec<D> table_y) {
  const hn::RebindToSigned<D> di;
  const hn::RebindToUnsigned<D> du;
  constexpr double kSize = grid::kPatchSize;
  const auto zero = hn::Zero(d);
  const auto inside =
      hn::And(hn::And(hn::Ge(table_x, zero), hn::Lt(table_x, hn::Set(d, kSize * map.width()))),
              hn::And(hn::Ge(table_y, zero), hn::Lt(table_y, hn::Set(d, kSize * map.height()))));
  const auto size = hn::Set(d, kSize);
  const auto column = hn::Floor(hn::Mul(table_x, hn::Set(d, 1.0 / kSize)));
  const auto row = hn::Floor(hn::Mul(table_y, hn::Set(d, 1.0 / kSize)));
  const auto local_x = hn::Sub(table_x, hn::Mul(column, size));
  const auto local_y = hn::Sub(table_y, hn::Mul(row, size));
  // The word of the table entry (row · width + column) that holds its patch's address.
  constexpr double kStride = grid::OccupancyGrid::kPatchTableStride;
  const auto word = hn::IfThenElseZero(
      inside, hn::Mul(hn::Add(hn::Mul(row, hn::Set(d, map.width())), column), hn::Set(d, kStride)));
  const auto address =
      hn::GatherIndex(du, map.patch_table_words(), hn::BitCast(di, ToInteger(d, word)));
  const auto read = hn::And(hn::RebindMask(du, inside), hn::Ne(address, hn::Zero(du)));
  const auto cell_bytes =
      hn::Mul(hn::Add(hn::Mul(local_y, size), local_x), hn::Set(d, sizeof(grid::Cell)));
  const std::uint64_t base = reinterpret_cast<std::uintptr_t>(&kZeroCells[kZeroReach]);
  const auto offset = hn::Add(hn::Sub(address, hn::Set(du, base)), ToInteger(d, cell_bytes));
  return hn::BitCast(di, hn::IfThenElseZero(read, offset));
}

// The smaller of `best` and the squared distance from the endpoints (relative_x, relative_y from
// the cell's corner, in cells) to the cells' mean hit points, where the cells are occupied.
template <class D>
HWY_INLINE hn::Vec<D> Nearer(D d, hn::Vec<hn::RebindToUnsigned<D>> cell, hn::Vec<D> relative_x,
                             hn::Vec<D> relative_y, hn::Vec<D> best) {
  const hn::RebindToSigned<D> di;
  const hn::RebindToUnsigned<D> du;
  const auto low16 = hn::Set(du, 0xFFFF);
  // Cell fields in memory order: offset_x, offset_y, hits, visits (16 bits each).
  const auto hits = hn::And(hn::ShiftRight<32>(cell), low16);
  const auto visits = hn::ShiftRight<48>(cell);
  // GMapping's fullness test 10 · hits > visits (Cell::occupied).
  const auto occupied =
      hn::Gt(hn::BitCast(di, hn::Add(hn::ShiftLeft<3>(hits), hn::ShiftLeft<1>(hits))),
             hn::BitCast(di, visits));
  // A 16-bit offset o to o / 65536 exactly: o in the mantissa of 2^36, minus 2^36.
  static_assert(grid::Cell::kOffsetScale == 65536.0);
  const auto exponent = hn::Set(du, 0x4230000000000000ULL);
  const auto two36 = hn::Set(d, 68719476736.0);
  const auto mean_x = hn::Sub(hn::BitCast(d, hn::Or(hn::And(cell, low16), exponent)), two36);
  const auto mean_y =
      hn::Sub(hn::BitCast(d, hn::Or(hn::And(hn::ShiftRight<16>(cell), low16), exponent)), two36);
  const auto mx = hn::Sub(relative_x, mean_x);
  const auto my = hn::Sub(relative_y, mean_y);
  const auto d2 = hn::Add(hn::Mul(mx, mx), hn::Mul(my, my));
  return hn::IfThenElse(hn::RebindMask(d, occupied), hn::Min(best, d2), best);
}

// One vector of beams starting at index i (lanes of D), for windows inside the endpoint's patch:
// one patch lookup per beam, the window's cells at fixed offsets from its centre.
template <int kernel, class D>
HWY_INLINE void NearestSquaredLanes(D d, const grid::OccupancyGrid& map, const EndpointBatch& batch,
                                    std::size_t i, double* HWY_RESTRICT squared_distance) {
  const hn::RebindToSigned<D> di;
  const hn::RebindToUnsigned<D> du;
  // Endpoints in cell units (the scalar search's ox + range · direction).
  const auto ex = hn::Add(hn::Set(d, batch.origin_x), hn::LoadU(d, batch.offset_x + i));
  const auto ey = hn::Add(hn::Set(d, batch.origin_y), hn::LoadU(d, batch.offset_y + i));
  hn::Vec<D> fx, fy, table_x, table_y;
  SplitCoordinate(d, ex, map.origin_x(), fx, table_x);
  SplitCoordinate(d, ey, map.origin_y(), fy, table_y);
  // The window lies in the endpoint's patch when its cell is at least `kernel` from the edges.
  const auto local_x = Local(d, table_x);
  const auto local_y = Local(d, table_y);
  const auto low = hn::Set(d, kernel);
  const auto high = hn::Set(d, grid::kPatchSize - 1 - kernel);
  const auto within = hn::And(hn::And(hn::Ge(local_x, low), hn::Le(local_x, high)),
                              hn::And(hn::Ge(local_y, low), hn::Le(local_y, high)));
  const auto offset =
      hn::IfThenElseZero(hn::RebindMask(di, within), CellOffsets(d, map, table_x, table_y));
  const std::uint64_t* cells = &kZeroCells[kZeroReach];
  auto best = hn::Set(d, std::numeric_limits<double>::infinity());
  for (int dy = -kernel; dy <= kernel; ++dy) {
    const auto relative_y = hn::Sub(fy, hn::Set(d, static_cast<double>(dy)));
    for (int dx = -kernel; dx <= kernel; ++dx) {
      const auto relative_x = hn::Sub(fx, hn::Set(d, static_cast<double>(dx)));
      const auto cell = hn::GatherOffset(
          du, cells, hn::Add(offset, hn::Set(di, std::int64_t{8} * (dy * grid::kPatchSize + dx))));
      best = Nearer(d, cell, relative_x, relative_y, best);
    }
  }
  hn::StoreU(
      hn::IfThenElse(hn::Not(within), hn::Set(d, kWindowLeavesPatch), FoundOrMinusOne(d, best)), d,
      squared_distance + i);
}

// One vector of endpoints (cell units) whose windows may span patches: a lookup per cell.
template <int kernel, class D>
HWY_INLINE void NearestSquaredAnywhereLanes(D d, const grid::OccupancyGrid& map,
                                            const double* HWY_RESTRICT endpoint_x,
                                            const double* HWY_RESTRICT endpoint_y, std::size_t i,
                                            double* HWY_RESTRICT squared_distance) {
  const hn::RebindToUnsigned<D> du;
  hn::Vec<D> fx, fy, table_x, table_y;
  SplitCoordinate(d, hn::LoadU(d, endpoint_x + i), map.origin_x(), fx, table_x);
  SplitCoordinate(d, hn::LoadU(d, endpoint_y + i), map.origin_y(), fy, table_y);
  const std::uint64_t* cells = &kZeroCells[kZeroReach];
  auto best = hn::Set(d, std::numeric_limits<double>::infinity());
  for (int dy = -kernel; dy <= kernel; ++dy) {
    const auto relative_y = hn::Sub(fy, hn::Set(d, static_cast<double>(dy)));
    const auto row = hn::Add(table_y, hn::Set(d, static_cast<double>(dy)));
    for (int dx = -kernel; dx <= kernel; ++dx) {
      const auto relative_x = hn::Sub(fx, hn::Set(d, static_cast<double>(dx)));
      const auto offset =
          CellOffsets(d, map, hn::Add(table_x, hn::Set(d, static_cast<double>(dx))), row);
      best = Nearer(d, hn::GatherOffset(du, cells, offset), relative_x, relative_y, best);
    }
  }
  hn::StoreU(FoundOrMinusOne(d, best), d, squared_distance + i);
}

template <int kernel>
void NearestSquaredLoop(const grid::OccupancyGrid& map, const EndpointBatch& batch,
                        double* HWY_RESTRICT squared_distance) {
  const hn::ScalableTag<double> d;
  const std::size_t lanes = hn::Lanes(d);
  std::size_t i = 0;
  for (; i + lanes <= batch.count; i += lanes)
    NearestSquaredLanes<kernel>(d, map, batch, i, squared_distance);
  const hn::CappedTag<double, 1> d1;
  for (; i < batch.count; ++i) NearestSquaredLanes<kernel>(d1, map, batch, i, squared_distance);
}

void NearestSquaredBatch(const grid::OccupancyGrid& map, int kernel, const EndpointBatch& batch,
                         double* HWY_RESTRICT squared_distance) {
  static_assert(kMaxVectorKernel == 3);
  switch (kernel) {
    case 0:
      return NearestSquaredLoop<0>(map, batch, squared_distance);
    case 1:
      return NearestSquaredLoop<1>(map, batch, squared_distance);
    case 2:
      return NearestSquaredLoop<2>(map, batch, squared_distance);
    default:
      return NearestSquaredLoop<3>(map, batch, squared_distance);
  }
}

template <int kernel>
void NearestSquaredAnywhereLoop(const grid::OccupancyGrid& map,
                                const double* HWY_RESTRICT endpoint_x,
                                const double* HWY_RESTRICT endpoint_y, std::size_t count,
                                double* HWY_RESTRICT squared_distance) {
  const hn::ScalableTag<double> d;
  const std::size_t lanes = hn::Lanes(d);
  std::size_t i = 0;
  for (; i + lanes <= count; i += lanes)
    NearestSquaredAnywhereLanes<kernel>(d, map, endpoint_x, endpoint_y, i, squared_distance);
  const hn::CappedTag<double, 1> d1;
  for (; i < count; ++i)
    NearestSquaredAnywhereLanes<kernel>(d1, map, endpoint_x, endpoint_y, i, squared_distance);
}

void NearestSquaredAnywhere(const grid::OccupancyGrid& map, int kernel,
                            const double* HWY_RESTRICT endpoint_x,
                            const double* HWY_RESTRICT endpoint_y, std::size_t count,
                            double* HWY_RESTRICT squared_distance) {
  switch (kernel) {
    case 0:
      return NearestSquaredAnywhereLoop<0>(map, endpoint_x, endpoint_y, count, squared_distance);
    case 1:
      return NearestSquaredAnywhereLoop<1>(map, endpoint_x, endpoint_y, count, squared_distance);
    case 2:
      return NearestSquaredAnywhereLoop<2>(map, endpoint_x, endpoint_y, count, squared_distance);
    default:
      return NearestSquaredAnywhereLoop<3>(map, endpoint_x, endpoint_y, count, squared_distance);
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
  const auto argument =
      hn::Mul(hn::Mul(d2, hn::Set(d, squared_resolution)), hn::Set(d, inverse_sigma));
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
      if (squared_distance[k] >= 0.0)
        weight[k] = ExpNegative(squared_distance[k] * squared_resolution * inverse_sigma);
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
  for (; i < count; ++i)
    ScoreWeightLanes(d1, squared_distance, i, squared_resolution, inverse_sigma, weight);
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
using AnywhereFunction = void (*)(const grid::OccupancyGrid&, int, const double*, const double*,
                                  std::size_t, double*);
struct Choice {
  BatchFunction batch;
  AnywhereFunction anywhere;
  WeightFunction weights;
  const char* name;
};

#if HWY_ARCH_X86
// CPUID leaf 1, ECX bit 29 (Clang 14's __builtin_cpu_supports has no "f16c": the fuzz build).
bool HasF16c() {
  unsigned eax = 0, ebx = 0, ecx = 0, edx = 0;
  return __get_cpuid(1, &eax, &ebx, &ecx, &edx) != 0 && (ecx & bit_F16C) != 0;
}
#endif

// The compiled instruction sets this machine runs, best first.
std::vector<Choice> Runnable() {
  std::vector<Choice> runnable;
#if HWY_ARCH_X86
  __builtin_cpu_init();
  // (Unused when only the baseline is compiled: HWY_COMPILE_ONLY_STATIC in sanitizer trees.)
  [[maybe_unused]] const bool avx2 =
      __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
      __builtin_cpu_supports("bmi") && __builtin_cpu_supports("bmi2") && HasF16c() &&
      __builtin_cpu_supports("aes") && __builtin_cpu_supports("pclmul");
#if HWY_TARGETS & HWY_AVX3
  if (avx2 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
      __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512bw"))
    runnable.push_back({&N_AVX3::NearestSquaredBatch, &N_AVX3::NearestSquaredAnywhere,
                        &N_AVX3::ScoreWeights, hwy::TargetName(HWY_AVX3)});
#endif
#if HWY_TARGETS & HWY_AVX2
  if (avx2)
    runnable.push_back({&N_AVX2::NearestSquaredBatch, &N_AVX2::NearestSquaredAnywhere,
                        &N_AVX2::ScoreWeights, hwy::TargetName(HWY_AVX2)});
#endif
#if HWY_TARGETS & HWY_SSE4
  if (__builtin_cpu_supports("sse4.2") && __builtin_cpu_supports("aes") &&
      __builtin_cpu_supports("pclmul"))
    runnable.push_back({&N_SSE4::NearestSquaredBatch, &N_SSE4::NearestSquaredAnywhere,
                        &N_SSE4::ScoreWeights, hwy::TargetName(HWY_SSE4)});
#endif
#endif
  // Everywhere the instruction set the compiler targets (NEON on 64-bit ARM).
  runnable.push_back({&HWY_STATIC_DISPATCH(NearestSquaredBatch),
                      &HWY_STATIC_DISPATCH(NearestSquaredAnywhere),
                      &HWY_STATIC_DISPATCH(ScoreWeights), hwy::TargetName(HWY_STATIC_TARGET)});
  return runnable;
}

Choice& Chosen() {
  static Choice choice = Runnable().front();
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

void NearestSquaredAnywhere(const grid::OccupancyGrid& map, int kernel, const double* endpoint_x,
                            const double* endpoint_y, std::size_t count, double* squared_distance) {
  if (count == 0) return;
  if (map.width() == 0) {
    for (std::size_t i = 0; i < count; ++i) squared_distance[i] = -1.0;
    return;
  }
  Chosen().anywhere(map, kernel, endpoint_x, endpoint_y, count, squared_distance);
}

void ScoreWeights(const double* squared_distance, std::size_t count, double squared_resolution,
                  double inverse_sigma, double* weight) {
  Chosen().weights(squared_distance, count, squared_resolution, inverse_sigma, weight);
}

const char* VectorTarget() { return Chosen().name; }

std::vector<std::string> RunnableVectorTargets() {
  std::vector<std::string> names;
  for (const Choice& choice : Runnable()) names.emplace_back(choice.name);
  return names;
}

bool UseVectorTarget(const std::string& name) {
  for (const Choice& choice : Runnable()) {
    if (name != choice.name) continue;
    Chosen() = choice;
    return true;
  }
  return false;
}

}  // namespace dgmap::matching::detail
#endif
