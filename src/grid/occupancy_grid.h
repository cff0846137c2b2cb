#pragma once
// A particle's map: an unbounded lattice of cells stored in fixed-size patches that are shared
// copy-on-write between particles. Copying a grid copies only the patch table; a patch is cloned
// the first time a shared copy is written. A shared patch is never written, so any number of
// threads may read grids that share patches without locks.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <vector>

#include "geometry/pose.h"

namespace dgmap::grid {

// What GMapping keeps per cell for matching: hit and visit counts and the mean hit point. The mean
// lies inside the cell (every hit does), so it is kept as an offset from the cell's corner in
// 1/65536 of a cell: 8 bytes per cell instead of GMapping's 16, at 0.8 µm resolution for 5 cm cells.
struct Cell {
  std::uint16_t offset_x = 0;
  std::uint16_t offset_y = 0;
  std::uint16_t hits = 0;
  std::uint16_t visits = 0;

  static constexpr double kOffsetScale = 65536.0;

  bool known() const { return visits > 0; }
  // GMapping's cell value hits / visits, or -1 for a cell never visited.
  double value() const { return visits == 0 ? -1.0 : static_cast<double>(hits) / visits; }
  // value() > 0.1 and value() < 0.1, in integers (GMapping's fullness threshold).
  bool occupied() const { return 10 * static_cast<int>(hits) > static_cast<int>(visits); }
  bool free() const { return 10 * static_cast<int>(hits) < static_cast<int>(visits) || visits == 0; }

  // A hit at the fractional position (fx, fy) ∈ [0, 1)² of the cell.
  void AddHit(double fx, double fy);
  void AddMiss();
};

struct CellIndex {
  int x = 0;
  int y = 0;
  friend bool operator==(CellIndex, CellIndex) = default;
};

inline constexpr int kPatchBits = 5;
inline constexpr int kPatchSize = 1 << kPatchBits;  // 32 × 32 cells, as in GMapping
inline constexpr int kPatchMask = kPatchSize - 1;

// The most patches one grid's table may span: 2^18 handles (4 MB), a square of 819 m at 5 cm
// cells (1.6 km at 10 cm), beyond what a grid SLAM map of one building needs. A write that would
// grow the table further (an endpoint far from the rest of the map: a corrupt reading) is dropped
// and counted instead, so bad data cannot exhaust the memory or write a map file of gigabytes.
inline constexpr std::int64_t kMaxTablePatches = std::int64_t{1} << 18;
// Cell indexes are kept within ±2^30 (int range with room to spare): farther points are clamped
// there, which lies outside every table the limit above allows, so their writes are dropped too.
inline constexpr double kMaxCellIndex = 1073741824.0;

// The cell index of a coordinate in cell units: floor() without a libm call (x86-64's baseline has
// no SSE4.1 rounding instruction), clamped to ±kMaxCellIndex so that an absurd value stays defined.
inline int CellFloor(double v) {
  v = std::clamp(v, -kMaxCellIndex, kMaxCellIndex);
  const int truncated = static_cast<int>(v);
  return truncated - (v < static_cast<double>(truncated) ? 1 : 0);
}

struct Patch {
  std::array<Cell, kPatchSize * kPatchSize> cells{};
  Cell& at(int local_x, int local_y) { return cells[local_y * kPatchSize + local_x]; }
  const Cell& at(int local_x, int local_y) const { return cells[local_y * kPatchSize + local_x]; }
};

struct GridOptions {
  double delta = 0.05;  // cell size in metres (slam_gmapping: delta)
  // slam_gmapping's initial map extent (xmin, ymin, xmax, ymax), accepted for compatibility. The
  // grid grows in every direction as the robot explores and allocates only what scans touch, so
  // these bound nothing; they are kept so that existing parameter files mean what they did.
  double xmin = -100.0;
  double ymin = -100.0;
  double xmax = 100.0;
  double ymax = 100.0;
};

class OccupancyGrid {
 public:
  explicit OccupancyGrid(const GridOptions& options = {});

  double resolution() const { return resolution_; }

  // Cell (i, j) covers [i·delta, (i+1)·delta) × [j·delta, (j+1)·delta).
  CellIndex WorldToCell(geometry::Point2 p) const {
    return {CellFloor(p.x * inverse_resolution_), CellFloor(p.y * inverse_resolution_)};
  }
  geometry::Point2 CellCenter(CellIndex c) const {
    return {(c.x + 0.5) * resolution_, (c.y + 0.5) * resolution_};
  }

  // The cell, or nullptr when it was never written (an unknown cell).
  const Cell* Find(CellIndex c) const {
    const Patch* patch = FindPatch(c.x >> kPatchBits, c.y >> kPatchBits);
    return patch ? &patch->at(c.x & kPatchMask, c.y & kPatchMask) : nullptr;
  }
  // The patch with patch coordinates (px, py) = (cell >> kPatchBits), or nullptr.
  const Patch* FindPatch(int px, int py) const {
    const unsigned column = static_cast<unsigned>(px - origin_x_);
    const unsigned row = static_cast<unsigned>(py - origin_y_);
    if (column >= static_cast<unsigned>(width_) || row >= static_cast<unsigned>(height_)) return nullptr;
    return patches_[row * width_ + column].get();
  }
  // The patch table as 64-bit words, for the matcher's vector kernel to gather patch addresses
  // from: the patch of table entry (py - origin_y()) · width() + (px - origin_x()) is at the
  // address in word kPatchTableStride · entry (0: no patch). The entries are the patches' shared
  // handles, and this reads the address each keeps in its first word, as std::shared_ptr does in
  // libstdc++ (and libc++ and MSVC's library): no second table per particle map. Where that does
  // not hold, PatchTableReadable() is false and the matcher searches without the vector kernel.
  const std::uint64_t* patch_table_words() const {
    return reinterpret_cast<const std::uint64_t*>(patches_.data());
  }
  static constexpr std::size_t kPatchTableStride = sizeof(std::shared_ptr<Patch>) / 8;
  static_assert(sizeof(std::shared_ptr<Patch>) % 8 == 0);
  static bool PatchTableReadable();

  // A writable cell: grows the grid and clones a shared patch as needed. Beyond the table limit
  // (kMaxTablePatches) it is a scratch cell that nothing reads, and dropped_writes() counts it.
  Cell& Mutable(CellIndex c);
  // Writes dropped at the table limit.
  std::uint64_t dropped_writes() const { return dropped_writes_; }
  // Registers a hit at p in the cell that contains it, or a miss (a beam passed through).
  void AddHit(geometry::Point2 p);
  void AddMiss(CellIndex c) { Mutable(c).AddMiss(); }
  // The mean hit point of a cell, in metres.
  geometry::Point2 MeanHit(CellIndex c, const Cell& cell) const {
    return {(c.x + cell.offset_x / Cell::kOffsetScale) * resolution_,
            (c.y + cell.offset_y / Cell::kOffsetScale) * resolution_};
  }

  // Number of allocated patches, and how many of them this grid owns alone.
  int allocated_patches() const;
  int unshared_patches() const;
  // Patch-coordinate bounds of the table: [origin, origin + size).
  int origin_x() const { return origin_x_; }
  int origin_y() const { return origin_y_; }
  int width() const { return width_; }
  int height() const { return height_; }
  // The shared handle of a patch (for transport: sending, diffing and adopting patches).
  const std::shared_ptr<const Patch> SharedPatch(int px, int py) const;
  void AdoptPatch(int px, int py, std::shared_ptr<const Patch> patch);

  // Bounding box of allocated patches in cell coordinates, [min, max). Empty grid: min == max.
  void KnownBounds(CellIndex& min, CellIndex& max) const;

 private:
  // Grows the table to hold patch (px, py); false when that would pass kMaxTablePatches.
  bool EnsurePatchInTable(int px, int py);
  double resolution_;
  double inverse_resolution_;
  int origin_x_ = 0;
  int origin_y_ = 0;
  int width_ = 0;
  int height_ = 0;
  // Patches are held as non-const; a patch whose use_count() > 1 is treated as immutable.
  std::vector<std::shared_ptr<Patch>> patches_;
  std::uint64_t dropped_writes_ = 0;
  Cell scratch_;  // the target of dropped writes
};

}  // namespace dgmap::grid
