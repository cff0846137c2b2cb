#pragma once
// The range readings of a whole log, packed losslessly while SLAM runs, so that an offline run
// holds a few bytes per beam instead of a float (Intel, 13,631 scans × 180 beams: 9.8 MB of
// floats at the particle maps' peak). A scan whose every reading is a whole number of centimetres
// or millimetres as the readers make floats of them (CARMEN logs are written so; bags converted
// from them carry the same floats) is stored as the differences of consecutive readings in that
// unit, zigzag-varint coded (1–2 bytes each); any other scan keeps its floats' bytes. Unpacking
// gives the same floats bit for bit.

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "geometry/laser_scan.h"

namespace dgmap::io {

class PackedRanges {
 public:
  // Packs every frame's ranges and empties (and frees) them in `frames`.
  explicit PackedRanges(std::span<geometry::SensorFrame> frames);

  // Writes frame i's ranges back into `scan` (the frame's own scan, or a copy of it).
  void Unpack(std::size_t i, geometry::LaserScan& scan) const;

  std::size_t bytes() const { return bytes_.size(); }

 private:
  enum class Encoding : std::uint8_t { kFloats, kCentimetres, kMillimetres };
  struct Entry {
    std::uint64_t offset = 0;  // into bytes_
    std::uint32_t count = 0;   // readings
    Encoding encoding = Encoding::kFloats;
  };
  std::vector<std::uint8_t> bytes_;
  std::vector<Entry> entries_;
};

}  // namespace dgmap::io
