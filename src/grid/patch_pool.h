#pragma once
// Patches are allocated and freed at a high rate (a particle copies every shared patch it writes;
// a worker copies and diffs them every scan), and glibc's allocator spends much of its time on
// such 8 KiB blocks (bin scans and consolidation). NewPatch() takes the patch's block from a
// per-thread free list; the block goes back to the list of the thread that drops the last strong
// reference. The control block is allocated apart, so that weak references (a worker's patch
// cache holds them) keep only it alive, not the 8 KiB. Each list keeps at most kPatchPoolBlocks
// blocks and gives the rest back to the system.

#include <cstddef>
#include <memory>
#include <new>
#include <vector>

#include "grid/occupancy_grid.h"

namespace dgmap::grid {

inline constexpr std::size_t kPatchPoolBlocks = 2048;  // 16 MiB per thread at most

namespace detail {

class PatchBlocks {
 public:
  ~PatchBlocks() {
    for (void* block : free_) Delete(block);
    Gone() = true;  // blocks freed later on this thread (at its exit) go straight back
  }
  static void* Take() {
    if (Gone()) return New();
    std::vector<void*>& free = ForThisThread().free_;
    if (free.empty()) return New();
    void* block = free.back();
    free.pop_back();
    return block;
  }
  static void Give(void* block) {
    if (Gone()) return Delete(block);
    std::vector<void*>& free = ForThisThread().free_;
    if (free.size() >= kPatchPoolBlocks) return Delete(block);
    free.push_back(block);
  }

 private:
  static void* New() { return ::operator new (sizeof(Patch), std::align_val_t{alignof(Patch)}); }
  static void Delete(void* block) { ::operator delete (block, std::align_val_t{alignof(Patch)}); }
  static PatchBlocks& ForThisThread() {
    thread_local PatchBlocks list;
    return list;
  }
  // Trivially destructible, so it can still be read after the list is gone.
  static bool& Gone() {
    thread_local bool gone = false;
    return gone;
  }

  std::vector<void*> free_;
};

struct PatchDeleter {
  void operator()(Patch* patch) const {
    patch->~Patch();
    PatchBlocks::Give(patch);
  }
};

}  // namespace detail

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
