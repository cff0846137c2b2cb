#pragma once
// The bounded queue between a sensor and the filter: the ROS node's laser callback and
// `dgmap run --realtime` both feed the filter through it, so both drop the same scans. C++17 (the
// ROS glue includes it) and header-only.
//
// The producer must never wait for the filter, so when `capacity` scans wait, the oldest one's
// scan is dropped (counted): the filter then works on the newest data and the lag stays bounded.
// What is left of a dropped scan (its stamp, and so its odometry) stays in the queue, in order:
// the filter still moves its particles by every odometry step, as if it had seen the scan and
// not been due for an update. (GMapping, when it skips a scan, folds the step into the next
// scan's, which draws the motion noise for the sum once, from larger sigmas.) At most
// `dropped_capacity` such entries wait; beyond that the oldest is forgotten (counted), and its
// step reaches the filter folded into the next one.

#include <algorithm>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <optional>
#include <utility>

namespace dgmap::realtime {

template <typename Item>
class ScanQueue {
 public:
  struct Entry {
    Item item;
    bool scan_dropped = false;  // only the item's stamp and odometry are left
  };

  // `drop_scan` releases what a dropped item no longer needs (its ranges); it may be empty.
  explicit ScanQueue(std::size_t capacity, std::function<void(Item&)> drop_scan = {},
                     std::size_t dropped_capacity = 10000)
      : capacity_(std::max<std::size_t>(capacity, 1)),
        dropped_capacity_(dropped_capacity),
        drop_scan_(std::move(drop_scan)) {}

  // Adds an item; returns true when a scan had to be dropped to make room. An item pushed after
  // Close() is dropped (and counted) whole.
  bool Push(Item item) {
    bool dropped = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (closed_) {
        ++dropped_;
        return true;
      }
      // The dropped entries are always the oldest ones: every drop takes the oldest scan.
      if (entries_.size() - dropped_waiting_ >= capacity_) {
        Entry& oldest = entries_[dropped_waiting_];
        oldest.scan_dropped = true;
        if (drop_scan_) drop_scan_(oldest.item);
        ++dropped_waiting_;
        ++dropped_;
        dropped = true;
        if (dropped_waiting_ > dropped_capacity_) {
          entries_.pop_front();
          --dropped_waiting_;
          ++forgotten_;
        }
      }
      entries_.push_back({std::move(item), false});
      high_water_ = std::max(high_water_, entries_.size() - dropped_waiting_);
    }
    ready_.notify_one();
    return dropped;
  }

  // Waits for the next entry; after Close(), returns the entries still queued, then nullopt.
  std::optional<Entry> Pop() {
    std::unique_lock<std::mutex> lock(mutex_);
    ready_.wait(lock, [this] { return closed_ || !entries_.empty(); });
    if (entries_.empty()) return std::nullopt;
    Entry entry = std::move(entries_.front());
    entries_.pop_front();
    if (entry.scan_dropped) --dropped_waiting_;
    return entry;
  }

  void Close() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      closed_ = true;
    }
    ready_.notify_all();
  }

  // Scans dropped, whether their odometry is still queued, was handed out or was forgotten.
  std::uint64_t dropped() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return dropped_;
  }
  // Dropped entries removed whole because more than dropped_capacity waited.
  std::uint64_t forgotten() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return forgotten_;
  }
  // Scans waiting (not counting what is left of dropped ones).
  std::size_t size() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return entries_.size() - dropped_waiting_;
  }
  // The most scans that ever waited at once.
  std::size_t high_water() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return high_water_;
  }
  std::size_t capacity() const { return capacity_; }

 private:
  const std::size_t capacity_;
  const std::size_t dropped_capacity_;
  const std::function<void(Item&)> drop_scan_;
  mutable std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<Entry> entries_;
  std::size_t dropped_waiting_ = 0;  // the first entries, whose scans were dropped
  bool closed_ = false;
  std::uint64_t dropped_ = 0;
  std::uint64_t forgotten_ = 0;
  std::size_t high_water_ = 0;
};

}  // namespace dgmap::realtime
