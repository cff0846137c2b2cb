#include "transport/patch_sync.h"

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

// --- the cache -----------------------------------------------------------------------------------

std::shared_ptr<const grid::Patch> PatchCache::Find(std::uint64_t run, const PatchKey& key) {
  std::lock_guard lock(mutex_);
  auto it = index_.find({run, key});
  if (it == index_.end()) return nullptr;
  std::shared_ptr<const grid::Patch> patch = it->second.patch.lock();
  if (!patch) {
    index_.erase(it);
    return nullptr;
  }
  if (it->second.kept != recency_.end())
    recency_.splice(recency_.begin(), recency_, it->second.kept);
  return patch;
}

void PatchCache::Insert(std::uint64_t run, const PatchKey& key,
                        std::shared_ptr<const grid::Patch> patch, bool keep) {
  std::lock_guard lock(mutex_);
  const Name name{run, key};
  auto [it, inserted] = index_.try_emplace(name, Entry{{}, recency_.end()});
  Entry& entry = it->second;
  if (!inserted) {
    // Same name, same content (processing is deterministic): keep the copy we have if it lives.
    if (std::shared_ptr<const grid::Patch> existing = entry.patch.lock())
      patch = std::move(existing);
  }
  entry.patch = patch;
  if (keep) KeepLocked(entry, name, std::move(patch));
  if (++inserts_since_sweep_ >= 4096) SweepLocked();
}

void PatchCache::KeepLocked(Entry& entry, const Name& name,
                            std::shared_ptr<const grid::Patch> patch) {
  if (entry.kept != recency_.end()) {
    recency_.splice(recency_.begin(), recency_, entry.kept);
    return;
  }
  recency_.push_front({name, std::move(patch)});
  entry.kept = recency_.begin();
  while (recency_.size() * sizeof(grid::Patch) > budget_bytes_) {
    // The oldest loses its strong hold; a map that still holds the patch keeps it findable.
    auto found = index_.find(recency_.back().name);
    if (found != index_.end()) found->second.kept = recency_.end();
    recency_.pop_back();
  }
}

void PatchCache::SweepLocked() {
  inserts_since_sweep_ = 0;
  for (auto it = index_.begin(); it != index_.end();) {
    if (it->second.kept == recency_.end() && it->second.patch.expired()) {
      it = index_.erase(it);
    } else {
      ++it;
    }
  }
}

void PatchCache::Drop(std::uint64_t run) {
  std::lock_guard lock(mutex_);
  for (auto it = recency_.begin(); it != recency_.end();)
    it = it->name.run == run ? recency_.erase(it) : std::next(it);
  for (auto it = index_.begin(); it != index_.end();)
    it = it->first.run == run ? index_.erase(it) : std::next(it);
}

std::size_t PatchCache::names() const {
  std::lock_guard lock(mutex_);
  return index_.size();
}

std::size_t PatchCache::kept() const {
  std::lock_guard lock(mutex_);
  return recency_.size();
}

// --- the ledger and the bundles ------------------------------------------------------------------

void PatchLedger::Made(int peer, std::uint64_t step, std::uint32_t slot) {
  // Steps come from the filter one after the other; a jump far ahead starts the record afresh.
  if (made_.empty() || step < first_step_ || step - first_step_ > made_.size() + 65536) {
    made_.clear();
    first_step_ = step;
  }
  const std::size_t index = static_cast<std::size_t>(step - first_step_);
  if (made_.size() <= index) made_.resize(index + 1);
  std::vector<int>& slots = made_[index];
  if (slots.size() <= slot) slots.resize(slot + 1, kNobody);
  slots[slot] = peer;
}

void PatchLedger::Sent(int peer, const PatchKey& key) {
  Peer& record = peers_[peer];
  record.sent.insert(key);
  record.lost.erase(key);
}

void PatchLedger::Lost(int peer, const PatchKey& key) {
  Peer& record = peers_[peer];
  record.sent.erase(key);
  record.lost.insert(key);  // whoever made it: this peer has it no more
}

bool PatchLedger::Holds(int peer, const PatchKey& key) const {
  const auto it = peers_.find(peer);
  if (it != peers_.end() && it->second.lost.contains(key)) return false;
  if (key.sequence >= first_step_ && key.sequence - first_step_ < made_.size()) {
    const std::vector<int>& slots = made_[static_cast<std::size_t>(key.sequence - first_step_)];
    if (key.slot < slots.size() && slots[key.slot] == peer) return true;
  }
  return it != peers_.end() && it->second.sent.contains(key);
}

void PatchLedger::Prune(std::size_t live_patches, const std::function<KeySet()>& live) {
  std::optional<KeySet> keep;
  for (auto& [peer, record] : peers_) {
    if (record.sent.size() + record.lost.size() <= 4 * live_patches + 4096) continue;
    if (!keep) keep = live();
    const auto dead = [&](const PatchKey& key) { return !keep->contains(key); };
    std::erase_if(record.sent, dead);
    std::erase_if(record.lost, dead);
  }
}

Retry NextRetry(int& rounds) {
  ++rounds;
  return rounds < 3 ? Retry::kNamed : rounds == 3 ? Retry::kEverything : Retry::kGiveUp;
}

Resend Resend::For(const wire::PatchTable& missing, Retry retry) {
  Resend resend{{}, retry == Retry::kEverything};
  for (const PatchKey& key : FromProto(missing)) resend.again.insert(key);
  return resend;
}

BundleBuilder::BundleBuilder(PatchLedger& ledger, int peer, Resend resend)
    : ledger_(&ledger), peer_(peer), resend_(std::move(resend)) {
  if (peer_ != PatchLedger::kNobody)
    for (const PatchKey& key : resend_.again) ledger_->Lost(peer_, key);
}

void BundleBuilder::Add(std::vector<PatchKey> table, const std::function<const KeyedMap&()>& map,
                        bool held) {
  std::vector<PatchKey> lacking;
  for (const PatchKey& key : table)
    if ((resend_.everything || resend_.again.contains(key) ||
         (!held && (peer_ == PatchLedger::kNobody || !ledger_->Holds(peer_, key)))) &&
        !included_.contains(key))
      lacking.push_back(key);
  bundle_.maps.push_back(std::move(table));
  if (lacking.empty()) return;
  const KeyedMap& source = map();
  for (const PatchKey& key : lacking) {
    const std::shared_ptr<const grid::Patch>* patch = source.Find(key.px, key.py);
    if (patch == nullptr || !*patch || !included_.insert(key).second) continue;
    bundle_.contents.push_back(DiffPatch(nullptr, **patch, key, /*relative=*/false));
    // Held from now on: the next bundle need not carry it, and a peer that lost it says so.
    if (peer_ != PatchLedger::kNobody) ledger_->Sent(peer_, key);
  }
}

ContentIndex IndexContents(const std::vector<PatchContent>& contents) {
  ContentIndex index;
  index.reserve(contents.size());
  for (const PatchContent& content : contents) index.emplace(content.key, &content);
  return index;
}

KeyedMap AssembleMap(const grid::GridOptions& options, const std::vector<PatchKey>& table,
                     const ContentIndex& contents, PatchCache& cache, std::uint64_t run,
                     std::vector<PatchKey>& missing, std::optional<KeyedMap> start) {
  const bool started = start.has_value();
  KeyedMap map = started ? std::move(*start) : KeyedMap(options);
  for (const PatchKey& key : table) {
    if (const PatchKey* have = map.KeyAt(key.px, key.py); started && have && *have == key) continue;
    // One patch per content however many tables name it (a name stands for one content).
    std::shared_ptr<const grid::Patch> patch = cache.Find(run, key);
    if (auto sent = contents.find(key); !patch && sent != contents.end()) {
      patch = ApplyContent(nullptr, *sent->second);
      cache.Insert(run, key, patch);
    }
    if (!patch) {
      missing.push_back(key);
      continue;
    }
    map.Adopt(key, std::move(patch));
  }
  // Positions the start map has and the table does not name.
  if (started && missing.empty() && map.patch_count() > table.size()) map.KeepOnly(table);
  return map;
}

}  // namespace dgmap::transport
