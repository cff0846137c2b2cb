#include "io/packed_ranges.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <optional>

namespace dgmap::io {
namespace {

// Readings up to 2^31 units (21,000 km in millimetres); beyond, or not finite: not a whole unit.
constexpr double kLargestUnits = 2147483647.0;

float FromUnits(std::int64_t units, double per_metre) {
  return static_cast<float>(static_cast<double>(units) / per_metre);
}

// The reading as a whole number of units that gives its float back, or none.
std::optional<std::int64_t> ToUnits(float range, double per_metre) {
  const double scaled = std::nearbyint(static_cast<double>(range) * per_metre);
  if (!(std::fabs(scaled) <= kLargestUnits)) return std::nullopt;  // also NaN
  const auto units = static_cast<std::int64_t>(scaled);
  if (std::bit_cast<std::uint32_t>(FromUnits(units, per_metre)) != std::bit_cast<std::uint32_t>(range))
    return std::nullopt;
  return units;
}

void PutVarint(std::vector<std::uint8_t>& out, std::uint64_t value) {
  while (value >= 0x80) {
    out.push_back(static_cast<std::uint8_t>(value | 0x80));
    value >>= 7;
  }
  out.push_back(static_cast<std::uint8_t>(value));
}

std::uint64_t Zigzag(std::int64_t v) {
  return (static_cast<std::uint64_t>(v) << 1) ^ static_cast<std::uint64_t>(v >> 63);
}
std::int64_t Unzigzag(std::uint64_t v) { return static_cast<std::int64_t>(v >> 1) ^ -static_cast<std::int64_t>(v & 1); }

// Appends the scan's differences in units, or leaves `out` as it was and returns false.
bool PutUnits(std::vector<std::uint8_t>& out, std::span<const float> ranges, double per_metre) {
  const std::size_t start = out.size();
  std::int64_t previous = 0;
  for (const float range : ranges) {
    const std::optional<std::int64_t> units = ToUnits(range, per_metre);
    if (!units) {
      out.resize(start);
      return false;
    }
    PutVarint(out, Zigzag(*units - previous));
    previous = *units;
  }
  return true;
}

}  // namespace

PackedRanges::PackedRanges(std::span<geometry::SensorFrame> frames) {
  entries_.reserve(frames.size());
  for (geometry::SensorFrame& frame : frames) {
    std::vector<float>& ranges = frame.scan.ranges;
    Entry entry{bytes_.size(), static_cast<std::uint32_t>(ranges.size()), Encoding::kCentimetres};
    if (!PutUnits(bytes_, ranges, 100.0)) {
      entry.encoding = Encoding::kMillimetres;
      if (!PutUnits(bytes_, ranges, 1000.0)) {
        entry.encoding = Encoding::kFloats;
        const std::size_t start = bytes_.size();
        bytes_.resize(start + ranges.size() * sizeof(float));
        if (!ranges.empty()) std::memcpy(bytes_.data() + start, ranges.data(), ranges.size() * sizeof(float));
      }
    }
    entries_.push_back(entry);
    std::vector<float>().swap(ranges);
  }
  bytes_.shrink_to_fit();
}

void PackedRanges::Unpack(std::size_t i, geometry::LaserScan& scan) const {
  const Entry& entry = entries_.at(i);
  scan.ranges.resize(entry.count);
  const std::uint8_t* in = bytes_.data() + entry.offset;
  if (entry.encoding == Encoding::kFloats) {
    if (entry.count > 0) std::memcpy(scan.ranges.data(), in, entry.count * sizeof(float));
    return;
  }
  const double per_metre = entry.encoding == Encoding::kCentimetres ? 100.0 : 1000.0;
  std::int64_t units = 0;
  for (float& range : scan.ranges) {
    std::uint64_t value = 0;
    for (int shift = 0;; shift += 7) {
      const std::uint8_t byte = *in++;
      value |= static_cast<std::uint64_t>(byte & 0x7f) << shift;
      if (!(byte & 0x80)) break;
    }
    units += Unzigzag(value);
    range = FromUnits(units, per_metre);
  }
}

}  // namespace dgmap::io
