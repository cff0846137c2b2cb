#include "security/peer_quota.h"

#include <algorithm>
#include <utility>

namespace dgmap::security {

bool PeerQuota::Take(const std::string& peer, std::size_t amount) {
  std::lock_guard lock(mutex_);
  auto it = peers_.find(peer);
  const std::size_t held = it == peers_.end() ? 0 : it->second;
  if (amount > per_peer_ - std::min(held, per_peer_) || amount > total_ - std::min(used_, total_))
    return false;
  if (it == peers_.end()) it = peers_.emplace(peer, 0).first;
  it->second += amount;
  used_ += amount;
  return true;
}

void PeerQuota::Give(const std::string& peer, std::size_t amount) {
  std::lock_guard lock(mutex_);
  auto it = peers_.find(peer);
  if (it == peers_.end()) return;
  const std::size_t given = std::min(amount, it->second);
  used_ -= given;
  if ((it->second -= given) == 0) peers_.erase(it);
}

PeerQuota::Lease& PeerQuota::Lease::operator=(Lease&& other) noexcept {
  if (this == &other) return *this;
  if (quota_ != nullptr) quota_->Give(peer_, amount_);
  quota_ = std::exchange(other.quota_, nullptr);
  peer_ = std::move(other.peer_);
  amount_ = other.amount_;
  return *this;
}

PeerQuota::Lease::~Lease() {
  if (quota_ != nullptr) quota_->Give(peer_, amount_);
}

std::size_t PeerQuota::used() const {
  std::lock_guard lock(mutex_);
  return used_;
}

std::size_t PeerQuota::used(const std::string& peer) const {
  std::lock_guard lock(mutex_);
  auto it = peers_.find(peer);
  return it == peers_.end() ? 0 : it->second;
}

}  // namespace dgmap::security
