#include "transport/keyed_map.h"

#include <algorithm>
#include <cstring>
#include <type_traits>

#include "grid/patch_pool.h"

namespace dgmap::transport {
namespace {

constexpr int kCells = grid::kPatchSize * grid::kPatchSize;

// Cells are compared bit for bit: a mean of -0.0 and one of +0.0 are different bytes on the wire.
bool SameCell(const grid::Cell& a, const grid::Cell& b) {
  static_assert(std::has_unique_object_representations_v<grid::Cell>,
                "Cell has padding: compare fields instead");
  return std::memcmp(&a, &b, sizeof(grid::Cell)) == 0;
}

const grid::Cell kEmptyCell{};

}  // namespace

PatchContent DiffPatch(const grid::Patch* base, const grid::Patch& patch, const PatchKey& key,
                       bool relative) {
  PatchContent content;
  content.key = key;
  content.relative = relative;
  for (int i = 0; i < kCells; ++i) {
    const grid::Cell& before = base ? base->cells[static_cast<std::size_t>(i)] : kEmptyCell;
    const grid::Cell& after = patch.cells[static_cast<std::size_t>(i)];
    if (!SameCell(before, after)) content.cells.push_back({static_cast<std::uint16_t>(i), after});
  }
  return content;
}

std::shared_ptr<const grid::Patch> ApplyContent(const grid::Patch* base,
                                                const PatchContent& content) {
  auto patch = base ? grid::NewPatch(*base) : grid::NewPatch();
  for (const CellChange& change : content.cells) patch->cells[change.index] = change.cell;
  return patch;
}

std::vector<KeyedMap::Change> KeyedMap::NameChanges(std::uint64_t sequence, std::uint32_t slot) {
  std::vector<Change> changes;
  std::vector<Entry> named;
  named.reserve(entries_.size() + 8);
  auto old = entries_.begin();
  const int x0 = grid_.origin_x(), y0 = grid_.origin_y();
  // One pass over the grid's table in row-major order, merged with the (sorted) names.
  for (int py = y0; py < y0 + grid_.height(); ++py) {
    for (int px = x0; px < x0 + grid_.width(); ++px) {
      const grid::Patch* patch = grid_.FindPatch(px, py);
      if (patch == nullptr) continue;
      const std::int64_t position = Position(px, py);
      while (old != entries_.end() && old->position < position) ++old;  // (patches never vanish)
      if (old != entries_.end() && old->position == position && old->patch.get() == patch) {
        named.push_back(std::move(*old));
        ++old;
        continue;
      }
      Change change;
      change.key = {sequence, slot, px, py};
      if (old != entries_.end() && old->position == position) {
        change.base = std::move(old->patch);
        ++old;
      }
      change.patch = grid_.SharedPatch(px, py);
      named.push_back({position, change.key, change.patch});
      changes.push_back(std::move(change));
    }
  }
  entries_ = std::move(named);
  return changes;
}

std::vector<KeyedMap::Entry>::const_iterator KeyedMap::Locate(int px, int py) const {
  return std::lower_bound(entries_.begin(), entries_.end(), Position(px, py),
                          [](const Entry& entry, std::int64_t p) { return entry.position < p; });
}

void KeyedMap::Adopt(const PatchKey& key, std::shared_ptr<const grid::Patch> patch) {
  grid_.AdoptPatch(key.px, key.py, patch);
  auto it = entries_.begin() + (Locate(key.px, key.py) - entries_.cbegin());
  if (it != entries_.end() && it->position == Position(key.px, key.py)) {
    it->key = key;
    it->patch = std::move(patch);
  } else {
    entries_.insert(it, Entry{Position(key.px, key.py), key, std::move(patch)});
  }
}

void KeyedMap::KeepOnly(const std::vector<PatchKey>& table) {
  auto wanted = table.begin();
  std::erase_if(entries_, [&](const Entry& entry) {
    while (wanted != table.end() && Position(wanted->px, wanted->py) < entry.position) ++wanted;
    if (wanted != table.end() && Position(wanted->px, wanted->py) == entry.position) return false;
    grid_.AdoptPatch(entry.key.px, entry.key.py, nullptr);
    return true;
  });
}

void KeyedMap::Reserve(const MapBounds& bounds) {
  if (bounds.width <= 0 || bounds.height <= 0) return;
  // Adopting at two opposite corners what is there already (usually no patch) grows the table
  // without allocating patches.
  for (const auto& [px, py] :
       {std::pair(bounds.origin_x, bounds.origin_y),
        std::pair(bounds.origin_x + bounds.width - 1, bounds.origin_y + bounds.height - 1)})
    grid_.AdoptPatch(px, py, grid_.SharedPatch(px, py));
}

std::vector<PatchKey> KeyedMap::Table() const {
  std::vector<PatchKey> table;
  table.reserve(entries_.size());
  for (const Entry& entry : entries_) table.push_back(entry.key);
  return table;
}

const std::shared_ptr<const grid::Patch>* KeyedMap::Find(int px, int py) const {
  auto it = Locate(px, py);
  return it != entries_.end() && it->position == Position(px, py) ? &it->patch : nullptr;
}

const PatchKey* KeyedMap::KeyAt(int px, int py) const {
  auto it = Locate(px, py);
  return it != entries_.end() && it->position == Position(px, py) ? &it->key : nullptr;
}

MapBounds BoundsOf(const grid::OccupancyGrid& grid) {
  return {grid.origin_x(), grid.origin_y(), grid.width(), grid.height()};
}

}  // namespace dgmap::transport
