#include "grid/occupancy_grid.h"

#include <algorithm>
#include <atomic>
#include <cassert>
#include <cstring>
#include <limits>

#include "grid/patch_pool.h"

#if defined(__SANITIZE_THREAD__)  // GCC
#define DGMAP_THREAD_SANITIZER 1
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)  // Clang
#define DGMAP_THREAD_SANITIZER 1
#endif
#endif
#ifndef DGMAP_THREAD_SANITIZER
#define DGMAP_THREAD_SANITIZER 0
#endif

namespace dgmap::grid {

namespace {

std::uint16_t ToOffset(double fraction) {
  const double scaled = std::round(fraction * Cell::kOffsetScale);
  return static_cast<std::uint16_t>(std::clamp(scaled, 0.0, Cell::kOffsetScale - 1.0));
}

}  // namespace

void Cell::AddHit(double fx, double fy) {
  if (visits == std::numeric_limits<std::uint16_t>::max()) {
    // Saturated: halve both counts, which keeps the value hits / visits.
    hits = static_cast<std::uint16_t>(hits / 2);
    visits = static_cast<std::uint16_t>(visits / 2);
  }
  ++hits;
  ++visits;
  const double weight = 1.0 / hits;
  const double mean_x = offset_x / kOffsetScale, mean_y = offset_y / kOffsetScale;
  offset_x = ToOffset(mean_x + (fx - mean_x) * weight);
  offset_y = ToOffset(mean_y + (fy - mean_y) * weight);
}

void OccupancyGrid::AddHit(geometry::Point2 p) {
  const double x = std::clamp(p.x * inverse_resolution_, -kMaxCellIndex, kMaxCellIndex);
  const double y = std::clamp(p.y * inverse_resolution_, -kMaxCellIndex, kMaxCellIndex);
  const CellIndex c{CellFloor(x), CellFloor(y)};
  Mutable(c).AddHit(x - c.x, y - c.y);
}

void Cell::AddMiss() {
  if (visits == std::numeric_limits<std::uint16_t>::max()) {
    hits = static_cast<std::uint16_t>(hits / 2);
    visits = static_cast<std::uint16_t>(visits / 2);
  }
  ++visits;
}

OccupancyGrid::OccupancyGrid(const GridOptions& options)
    : resolution_(options.delta), inverse_resolution_(1.0 / options.delta) {
  assert(options.delta > 0.0);
}

bool OccupancyGrid::EnsurePatchInTable(int px, int py) {
  if (px >= origin_x_ && px < origin_x_ + width_ && py >= origin_y_ && py < origin_y_ + height_)
    return true;
  if (width_ == 0) {
    // The first patch: start a table of 8 × 8 patches (12.8 m at 5 cm) around it.
    origin_x_ = px - 4;
    origin_y_ = py - 4;
    width_ = height_ = 8;
    patches_.assign(static_cast<std::size_t>(width_) * height_, nullptr);
    return true;
  }
  // Grow by at least a quarter of the current size on the side that is left, so that a robot
  // exploring outward triggers O(log) reallocations; near the limit, by just what is needed.
  // (Patch indexes are within ±2^25, so none of this overflows an int.)
  int new_origin_x = 0, new_origin_y = 0, new_width = 0, new_height = 0;
  for (const bool margin : {true, false}) {
    const int grow_x = margin ? std::max(width_ / 4, 4) : 0;
    const int grow_y = margin ? std::max(height_ / 4, 4) : 0;
    new_origin_x = px < origin_x_ ? px - grow_x : origin_x_;
    new_origin_y = py < origin_y_ ? py - grow_y : origin_y_;
    const int new_end_x = px >= origin_x_ + width_ ? px + 1 + grow_x : origin_x_ + width_;
    const int new_end_y = py >= origin_y_ + height_ ? py + 1 + grow_y : origin_y_ + height_;
    new_width = new_end_x - new_origin_x;
    new_height = new_end_y - new_origin_y;
    if (static_cast<std::int64_t>(new_width) * new_height <= kMaxTablePatches) break;
    if (!margin) return false;
  }
  std::vector<std::shared_ptr<Patch>> grown(static_cast<std::size_t>(new_width) * new_height);
  for (int row = 0; row < height_; ++row) {
    for (int column = 0; column < width_; ++column) {
      auto& patch = patches_[row * width_ + column];
      if (!patch) continue;
      const int x = origin_x_ + column - new_origin_x;
      const int y = origin_y_ + row - new_origin_y;
      grown[y * new_width + x] = std::move(patch);
    }
  }
  patches_ = std::move(grown);
  origin_x_ = new_origin_x;
  origin_y_ = new_origin_y;
  width_ = new_width;
  height_ = new_height;
  return true;
}

Cell& OccupancyGrid::Mutable(CellIndex c) {
  const int px = c.x >> kPatchBits;
  const int py = c.y >> kPatchBits;
  if (!EnsurePatchInTable(px, py)) {
    ++dropped_writes_;
    return scratch_;
  }
  const std::size_t index = static_cast<std::size_t>(py - origin_y_) * width_ + (px - origin_x_);
  auto& patch = patches_[index];
  if (!patch) {
    patch = NewPatch();
  } else if (patch.use_count() > 1) {
    patch = NewPatch(*patch);  // copy-on-write: the shared original stays untouched
  } else {
    // Sole owner: every other owner dropped its reference with a release decrement of the count
    // (libstdc++'s shared_ptr: an acq_rel fetch_add), and use_count() read the last of them; this
    // acquire pairs with it, so their reads of the patch (a copy, matching) happen before our
    // writes. ThreadSanitizer does not model a standalone fence, so in its builds the acquire is
    // an operation it does model: an acq_rel increment of that same count (a copy of the handle,
    // dropped at once), which synchronises with those decrements as the fence does.
#if DGMAP_THREAD_SANITIZER
    { [[maybe_unused]] const std::shared_ptr<Patch> acquire = patch; }
#else
    std::atomic_thread_fence(std::memory_order_acquire);
#endif
  }
  return patch->at(c.x & kPatchMask, c.y & kPatchMask);
}

int OccupancyGrid::allocated_patches() const {
  return static_cast<int>(
      std::count_if(patches_.begin(), patches_.end(), [](const auto& p) { return p != nullptr; }));
}

int OccupancyGrid::unshared_patches() const {
  return static_cast<int>(std::count_if(patches_.begin(), patches_.end(),
                                        [](const auto& p) { return p && p.use_count() == 1; }));
}

const std::shared_ptr<const Patch> OccupancyGrid::SharedPatch(int px, int py) const {
  const unsigned column = static_cast<unsigned>(px - origin_x_);
  const unsigned row = static_cast<unsigned>(py - origin_y_);
  if (column >= static_cast<unsigned>(width_) || row >= static_cast<unsigned>(height_))
    return nullptr;
  return patches_[row * width_ + column];
}

void OccupancyGrid::AdoptPatch(int px, int py, std::shared_ptr<const Patch> patch) {
  if (!EnsurePatchInTable(px, py)) {
    ++dropped_writes_;
    return;
  }
  // The adopted patch is shared from now on, so it is never written in place (see Mutable).
  patches_[static_cast<std::size_t>(py - origin_y_) * width_ + (px - origin_x_)] =
      std::const_pointer_cast<Patch>(std::move(patch));
}

bool OccupancyGrid::PatchTableReadable() {
  static const bool readable = [] {
    // A handle's bytes, read as the kernel reads them: its first word must be its address, for an
    // empty handle and for one made as NewPatch() makes them.
    const auto first_word = [](const std::shared_ptr<Patch>& handle) {
      std::uint64_t word = 0;
      std::memcpy(&word, static_cast<const void*>(&handle), sizeof(word));
      return word;
    };
    const std::shared_ptr<Patch> empty;
    const std::shared_ptr<Patch> patch = NewPatch();
    return first_word(empty) == 0 &&
           first_word(patch) == reinterpret_cast<std::uintptr_t>(patch.get());
  }();
  return readable;
}

void OccupancyGrid::KnownBounds(CellIndex& min, CellIndex& max) const {
  int min_px = std::numeric_limits<int>::max(), min_py = std::numeric_limits<int>::max();
  int max_px = std::numeric_limits<int>::min(), max_py = std::numeric_limits<int>::min();
  for (int row = 0; row < height_; ++row) {
    for (int column = 0; column < width_; ++column) {
      if (!patches_[row * width_ + column]) continue;
      min_px = std::min(min_px, origin_x_ + column);
      max_px = std::max(max_px, origin_x_ + column);
      min_py = std::min(min_py, origin_y_ + row);
      max_py = std::max(max_py, origin_y_ + row);
    }
  }
  if (min_px > max_px) {
    min = max = CellIndex{};
    return;
  }
  min = {min_px * kPatchSize, min_py * kPatchSize};
  max = {(max_px + 1) * kPatchSize, (max_py + 1) * kPatchSize};
}

}  // namespace dgmap::grid
