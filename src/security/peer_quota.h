#pragma once
// How much of something a process holds for its peers — sessions, runs, queued work, bytes —
// against a limit per peer (its authenticated key; every plaintext peer is the key "") and one
// for the process, so that one peer cannot take what the others need. Thread-safe.

#include <cstddef>
#include <map>
#include <mutex>
#include <optional>
#include <string>

namespace dgmap::security {

class PeerQuota {
 public:
  PeerQuota(std::size_t per_peer, std::size_t total) : per_peer_(per_peer), total_(total) {}

  // Takes `amount` for `peer` if both limits allow it; false (nothing taken) otherwise.
  bool Take(const std::string& peer, std::size_t amount = 1);
  // Gives back what Take took (never more than the peer holds).
  void Give(const std::string& peer, std::size_t amount = 1);

  // What Take took, given back when the lease ends (the quota must outlive it).
  class Lease {
   public:
    Lease(Lease&& other) noexcept { *this = std::move(other); }
    Lease& operator=(Lease&& other) noexcept;
    ~Lease();

   private:
    friend class PeerQuota;
    Lease(PeerQuota* quota, std::string peer, std::size_t amount)
        : quota_(quota), peer_(std::move(peer)), amount_(amount) {}
    PeerQuota* quota_ = nullptr;
    std::string peer_;
    std::size_t amount_ = 0;
  };
  std::optional<Lease> Lend(const std::string& peer, std::size_t amount = 1) {
    if (!Take(peer, amount)) return std::nullopt;
    return Lease(this, peer, amount);
  }

  std::size_t used() const;
  std::size_t used(const std::string& peer) const;

 private:
  std::size_t per_peer_, total_;
  mutable std::mutex mutex_;
  std::size_t used_ = 0;
  std::map<std::string, std::size_t> peers_;  // only peers that hold something
};

}  // namespace dgmap::security
