#include "transport/patch_cache.h"

namespace dgmap::transport {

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

}  // namespace dgmap::transport
