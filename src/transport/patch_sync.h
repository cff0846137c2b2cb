#pragma once
// Patch synchronisation, one way for both architectures. The sender keeps a PatchLedger of what
// each peer holds and builds every bundle (a Stateless WorkPackage's maps, a Stateful Particles
// transfer, a full map for the accounting) with one BundleBuilder: each map's table of patch
// names, and the contents of those the peer lacks. The receiver assembles maps from the contents
// sent and its PatchCache, and names what it cannot find in a MissingPatches answer; NextRetry is
// the one bounded rule for what the sender does then.

#include <cstdint>
#include <deque>
#include <functional>
#include <optional>
#include <unordered_map>
#include <vector>

#include "transport/keyed_map.h"
#include "transport/patch_cache.h"

namespace dgmap::transport {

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

// What a transfer answered with MissingPatches carries the next time.
struct Resend {
  KeySet again;             // the patches the peer named
  bool everything = false;  // every patch of every map: nothing is left to the peer's cache
};

// The missing-patches rule: the named patches go again twice at most, then every patch goes
// along (so the peer needs nothing it may have evicted: a transfer larger than its cache still
// completes), and a peer that still misses something has failed. `rounds` counts the answers.
enum class Retry { kNamed, kEverything, kGiveUp };
Retry NextRetry(int& rounds);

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
