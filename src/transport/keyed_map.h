#pragma once
// A particle map whose patches carry their wire names (PatchKey), so that a map can be sent as a
// table of names plus only the patches the receiver lacks, and a processed map can be sent back
// as the cells that changed.

#include <cstdint>
#include <memory>
#include <vector>

#include "grid/occupancy_grid.h"
#include "transport/codec.h"

namespace dgmap::transport {

// The cells where `patch` differs from `base` (nullptr: the empty patch).
PatchContent DiffPatch(const grid::Patch* base, const grid::Patch& patch, const PatchKey& key,
                       bool relative);

// A new patch: a copy of `base` (nullptr: empty) with the content's cells written.
std::shared_ptr<const grid::Patch> ApplyContent(const grid::Patch* base,
                                                const PatchContent& content);

class KeyedMap {
 public:
  struct Change {
    PatchKey key;
    std::shared_ptr<const grid::Patch> base;  // the patch before (nullptr: none)
    std::shared_ptr<const grid::Patch> patch;
  };

  explicit KeyedMap(const grid::GridOptions& options = {}) : grid_(options) {}

  // Matching reads the grid; ProcessParticle may write it, after which NameChanges must be called.
  grid::OccupancyGrid& grid() { return grid_; }
  const grid::OccupancyGrid& grid() const { return grid_; }

  // Names every patch that changed since the last naming as written by (sequence, slot), and
  // returns the changes in table order. A named patch is also referenced here, so the grid
  // copies it before writing (copy-on-write): a changed patch always has a new address.
  std::vector<Change> NameChanges(std::uint64_t sequence, std::uint32_t slot);
  // Puts a patch with its name into the map (replacing what was at its position).
  void Adopt(const PatchKey& key, std::shared_ptr<const grid::Patch> patch);
  // Takes out the patches at positions `table` (in table order) does not name.
  void KeepOnly(const std::vector<PatchKey>& table);
  // Grows the patch table to cover `bounds` now (one reallocation instead of several).
  void Reserve(const MapBounds& bounds);

  std::vector<PatchKey> Table() const;  // every named patch, in table order
  std::size_t patch_count() const { return entries_.size(); }
  // The map's own tables (grid and names) in bytes, and as patches of the grid's table; its
  // patches are counted apart (they may be shared).
  std::size_t table_bytes() const {
    return table_patches() * sizeof(std::shared_ptr<grid::Patch>) + entries_.size() * sizeof(Entry);
  }
  std::size_t table_patches() const {
    return static_cast<std::size_t>(grid_.width()) * static_cast<std::size_t>(grid_.height());
  }
  const std::shared_ptr<const grid::Patch>* Find(int px, int py) const;
  const PatchKey* KeyAt(int px, int py) const;

 private:
  struct Entry {
    std::int64_t position;  // (py, px) packed so that table order is increasing
    PatchKey key;
    std::shared_ptr<const grid::Patch> patch;
  };
  static std::int64_t Position(int px, int py) {
    return (static_cast<std::int64_t>(py) << 32) +
           (static_cast<std::int64_t>(px) + (std::int64_t{1} << 31));
  }
  std::vector<Entry>::const_iterator Locate(int px, int py) const;

  grid::OccupancyGrid grid_;
  std::vector<Entry> entries_;  // sorted by position
};

MapBounds BoundsOf(const grid::OccupancyGrid& grid);

}  // namespace dgmap::transport
