#pragma once
// The bounded queue between the laser callback and the filter thread (C++17: the ROS glue uses it).
// The callback must never wait for the filter, so a full queue drops its oldest item: the filter
// then works on the newest data, the lag stays bounded, and the odometry of every queued scan is
// still in tf's buffer. Every drop is counted.

#include <algorithm>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <utility>

namespace dgmap::rosnode {

template <typename Item>
class ScanQueue {
 public:
  explicit ScanQueue(std::size_t capacity) : capacity_(capacity > 0 ? capacity : 1) {}

  // Adds an item; returns true when the oldest one had to be dropped to make room. Items pushed
  // after Close() are dropped (and counted) too.
  bool Push(Item item) {
    bool dropped = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (closed_) {
        ++dropped_;
        return true;
      }
      if (items_.size() >= capacity_) {
        items_.pop_front();
        ++dropped_;
        dropped = true;
      }
      items_.push_back(std::move(item));
      high_water_ = std::max(high_water_, items_.size());
    }
    ready_.notify_one();
    return dropped;
  }

  // Waits for the next item; after Close(), returns the items still queued, then nullopt.
  std::optional<Item> Pop() {
    std::unique_lock<std::mutex> lock(mutex_);
    ready_.wait(lock, [this] { return closed_ || !items_.empty(); });
    if (items_.empty()) return std::nullopt;
    Item item = std::move(items_.front());
    items_.pop_front();
    return item;
  }

  void Close() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      closed_ = true;
    }
    ready_.notify_all();
  }

  std::uint64_t dropped() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return dropped_;
  }
  std::size_t size() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return items_.size();
  }
  std::size_t high_water() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return high_water_;
  }
  std::size_t capacity() const { return capacity_; }

 private:
  const std::size_t capacity_;
  mutable std::mutex mutex_;
  std::condition_variable ready_;
  std::deque<Item> items_;
  bool closed_ = false;
  std::uint64_t dropped_ = 0;
  std::size_t high_water_ = 0;
};

}  // namespace dgmap::rosnode
