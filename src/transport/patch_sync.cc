#include "transport/patch_sync.h"

namespace dgmap::transport {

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

BundleBuilder::BundleBuilder(PatchLedger& ledger, int peer, Resend resend)
    : ledger_(&ledger), peer_(peer), resend_(std::move(resend)) {}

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
