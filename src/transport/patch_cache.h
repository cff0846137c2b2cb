#pragma once
// A worker's store of map patches by (run, name): what lets a WorkPackage or a Particles message
// carry only the patches the worker has not seen. Patches that some map here holds are found
// through weak references (they cost nothing extra); patches worth keeping after no map holds
// them (those that came over the network, and a Stateless worker's own results) are also held in
// a least-recently-used list up to a byte budget. A sender that names a patch the worker no longer
// has is asked for it again (MissingPatches), so the cache is an optimisation, never the truth.

#include <cstdint>
#include <list>
#include <memory>
#include <mutex>
#include <unordered_map>

#include "grid/occupancy_grid.h"
#include "transport/codec.h"

namespace dgmap::transport {

class PatchCache {
 public:
  explicit PatchCache(std::size_t budget_bytes) : budget_bytes_(budget_bytes) {}

  std::shared_ptr<const grid::Patch> Find(std::uint64_t run, const PatchKey& key);
  // keep: hold the patch (within the budget) even when no map does any more.
  void Insert(std::uint64_t run, const PatchKey& key, std::shared_ptr<const grid::Patch> patch,
              bool keep = true);
  // Forgets a run (its main robot said EndSession, or went silent).
  void Drop(std::uint64_t run);

  std::size_t names() const;  // patches that can be found now (or until the next sweep)
  std::size_t kept() const;   // patches held by the budgeted list

 private:
  struct Name {
    std::uint64_t run;
    PatchKey key;
    friend bool operator==(const Name&, const Name&) = default;
  };
  struct NameHash {
    std::size_t operator()(const Name& name) const {
      return PatchKeyHash{}(name.key) ^ static_cast<std::size_t>(name.run * 0xff51afd7ed558ccdULL);
    }
  };
  struct Kept {
    Name name;
    std::shared_ptr<const grid::Patch> patch;
  };
  struct Entry {
    std::weak_ptr<const grid::Patch> patch;
    std::list<Kept>::iterator kept;  // recency_.end() when not kept
  };
  void KeepLocked(Entry& entry, const Name& name, std::shared_ptr<const grid::Patch> patch);
  void SweepLocked();

  std::size_t budget_bytes_;
  mutable std::mutex mutex_;
  std::list<Kept> recency_;  // most recently used first
  std::unordered_map<Name, Entry, NameHash> index_;
  std::size_t inserts_since_sweep_ = 0;
};

}  // namespace dgmap::transport
