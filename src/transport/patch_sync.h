#pragma once
// Patch synchronisation, one way for both architectures. A KeyedMap is a particle map whose
// patches carry their wire names (PatchKey), so that a map can be sent as a table of names plus
// only the patches the receiver lacks, and a processed map can be sent back as the cells that
// changed. The sender keeps a PatchLedger of what each peer holds and builds every bundle (a
// Stateless WorkPackage's maps, a Stateful Particles transfer, a full map for the accounting) with
// one BundleBuilder: each map's table of patch names, and the contents of those the peer lacks.
// The receiver assembles maps from the contents sent and its PatchCache, and names what it cannot
// find in a MissingPatches answer; NextRetry is the one bounded rule for what the sender does then.

#include <cstdint>
#include <deque>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <optional>
#include <unordered_map>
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

// A worker's store of map patches by (run, name): what lets a WorkPackage or a Particles message
// carry only the patches the worker has not seen. Patches that some map here holds are found
// through weak references (they cost nothing extra); patches worth keeping after no map holds
// them (those that came over the network, and a Stateless worker's own results) are also held in
// a least-recently-used list up to a byte budget. A sender that names a patch the worker no longer
// has is asked for it again (MissingPatches), so the cache is an optimisation, never the truth.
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

// What each peer holds as far as the sender knows: the patches it was sent, and those it made (a
// peer that processed slot s at step t holds the patches named (t, s)). A peer is one incarnation
// of a worker: one that restarts or rejoins is a new peer and holds nothing.
class PatchLedger {
 public:
  static constexpr int kNobody = -1;

  int NewPeer() { return next_peer_++; }
  void Forget(int peer) { peers_.erase(peer); }
  void Made(int peer, std::uint64_t step, std::uint32_t slot);
  void Sent(int peer, const PatchKey& key);
  void Lost(int peer, const PatchKey& key);  // the peer said it lacks it
  bool Holds(int peer, const PatchKey& key) const;
  // Sent sets much larger than the `live_patches` that maps hold now are cut down to `live()`.
  void Prune(std::size_t live_patches, const std::function<KeySet()>& live);

 private:
  std::uint64_t first_step_ = 0;
  std::deque<std::vector<int>> made_;  // per step from first_step_, per slot: the peer
  struct Peer {
    KeySet sent, lost;
  };
  std::unordered_map<int, Peer> peers_;
  int next_peer_ = 0;
};

// The missing-patches rule: the named patches go again twice at most, then every patch goes
// along (so the peer needs nothing it may have evicted: a transfer larger than its cache still
// completes), and a peer that still misses something has failed. `rounds` counts the answers.
enum class Retry { kNamed, kEverything, kGiveUp };
Retry NextRetry(int& rounds);

// What a transfer answered with MissingPatches carries the next time.
struct Resend {
  KeySet again;             // the patches the peer named (a BundleBuilder marks them lost)
  bool everything = false;  // every patch of every map: nothing is left to the peer's cache
  static Resend For(const wire::PatchTable& missing, Retry retry);
};

class BundleBuilder {
 public:
  // peer kNobody: a bundle for nobody in particular (resend.everything is then the sensible one).
  BundleBuilder(PatchLedger& ledger, int peer, Resend resend = {});

  // Adds one map: its table, and the contents of the patches the peer lacks, taken from `map()`
  // (called only when some content must go). held: the peer holds every patch of it.
  void Add(std::vector<PatchKey> table, const std::function<const KeyedMap&()>& map,
           bool held = false);
  void AddEmpty() { bundle_.maps.emplace_back(); }  // a map named otherwise (a Stateless base)
  std::size_t contents() const { return bundle_.contents.size(); }
  PatchBundle Take() { return std::move(bundle_); }

 private:
  PatchLedger* ledger_;
  int peer_;
  Resend resend_;
  KeySet included_;  // maps of one bundle often share patches: each goes once
  PatchBundle bundle_;
};

using ContentIndex = std::unordered_map<PatchKey, const PatchContent*, PatchKeyHash>;
ContentIndex IndexContents(const std::vector<PatchContent>& contents);

// The receiver: a map from its table, with the patches sent along first, then the cache's; the
// names of patches that are neither go to `missing` (the map is then incomplete). `start`, a map
// that probably shares most of the table (this slot's last map here), saves the look-ups of the
// positions whose names have not changed.
KeyedMap AssembleMap(const grid::GridOptions& options, const std::vector<PatchKey>& table,
                     const ContentIndex& contents, PatchCache& cache, std::uint64_t run,
                     std::vector<PatchKey>& missing, std::optional<KeyedMap> start = std::nullopt);

}  // namespace dgmap::transport
