#pragma once
// Patches are allocated and freed at a high rate (a particle copies every shared patch it writes;
// a worker copies and diffs them every scan), and glibc's allocator spends much of its time on
// such 8 KiB blocks (bin scans and consolidation). NewPatch() takes the patch's block from one
// process-wide free list, and the last strong reference gives it back there. The control block is
// allocated apart, so that weak references (a worker's patch cache holds them) keep only it alive,
// not the 8 KiB. The list keeps at most kPatchPoolBlocks blocks and gives the rest back to the
// system. One list for all threads (not one per thread): with matching threads, patches are
// copied on every thread but freed on the one that resamples, so per-thread lists left one thread
// allocating from glibc while another held 16 MiB of idle blocks (8 MB more peak memory at N = 30).

#include <atomic>
#include <cstddef>
#include <memory>
#include <mutex>
#include <new>
#include <vector>

#include "grid/occupancy_grid.h"

namespace dgmap::grid {

inline constexpr std::size_t kPatchPoolBlocks = 2048;  // 16 MiB at most

namespace detail {

class PatchBlocks {
 public:
  ~PatchBlocks() {
    for (void* block : free_) Delete(block);
    Gone() = true;  // blocks freed later (by static objects at exit) go straight back
  }
  static inline std::atomic<std::int64_t> live{0};  // blocks handed out and not given back

  static void* Take() {
    live.fetch_add(1, std::memory_order_relaxed);
    if (!Gone()) {
      PatchBlocks& pool = Instance();
      std::lock_guard lock(pool.mutex_);
      if (!pool.free_.empty()) {
        void* block = pool.free_.back();
        pool.free_.pop_back();
        return block;
      }
    }
    return New();
  }
  // Gives every idle block back to the system.
  static void ReleaseIdle() {
    if (Gone()) return;
    PatchBlocks& pool = Instance();
    std::lock_guard lock(pool.mutex_);
    for (void* block : pool.free_) Delete(block);
    pool.free_.clear();
  }
  static void Give(void* block) {
    live.fetch_sub(1, std::memory_order_relaxed);
    if (!Gone()) {
      PatchBlocks& pool = Instance();
      std::lock_guard lock(pool.mutex_);
      if (pool.free_.size() < kPatchPoolBlocks) {
        pool.free_.push_back(block);  // never reallocates: reserved
        return;
      }
    }
    Delete(block);
  }

 private:
  PatchBlocks() { free_.reserve(kPatchPoolBlocks); }
  static void* New() { return ::operator new (sizeof(Patch), std::align_val_t{alignof(Patch)}); }
  static void Delete(void* block) { ::operator delete (block, std::align_val_t{alignof(Patch)}); }
  static PatchBlocks& Instance() {
    static PatchBlocks pool;
    return pool;
  }
  // Trivially destructible, so it can still be read after the pool is gone.
  static bool& Gone() {
    static bool gone = false;
    return gone;
  }

  std::mutex mutex_;
  std::vector<void*> free_;
};

struct PatchDeleter {
  void operator()(Patch* patch) const {
    patch->~Patch();
    PatchBlocks::Give(patch);
  }
};

}  // namespace detail

// Patches alive in this process now (what a worker's map budget counts; shared ones once).
inline std::int64_t LivePatches() {
  return detail::PatchBlocks::live.load(std::memory_order_relaxed);
}

// Gives the free list's idle blocks back to the system allocator (after a run, when the maps are
// gone and what follows allocates other sizes).
inline void ReleaseIdlePatchBlocks() { detail::PatchBlocks::ReleaseIdle(); }

// An empty patch, or a copy of `original`. (If the control block cannot be allocated, shared_ptr
// calls the deleter, which returns the block.)
inline std::shared_ptr<Patch> NewPatch() {
  return std::shared_ptr<Patch>(new (detail::PatchBlocks::Take()) Patch(), detail::PatchDeleter{});
}
inline std::shared_ptr<Patch> NewPatch(const Patch& original) {
  return std::shared_ptr<Patch>(new (detail::PatchBlocks::Take()) Patch(original),
                                detail::PatchDeleter{});
}

}  // namespace dgmap::grid
