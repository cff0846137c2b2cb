#include "io/packed_ranges.h"

#include <bit>
#include <cmath>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

namespace dgmap::io {
namespace {

geometry::SensorFrame Frame(std::vector<float> ranges) {
  geometry::SensorFrame frame;
  frame.scan.stamp = 1.5;
  frame.scan.ranges = std::move(ranges);
  return frame;
}

void ExpectSameBits(const std::vector<float>& expected, const std::vector<float>& actual) {
  ASSERT_EQ(expected.size(), actual.size());
  for (std::size_t i = 0; i < expected.size(); ++i)
    EXPECT_EQ(std::bit_cast<std::uint32_t>(expected[i]), std::bit_cast<std::uint32_t>(actual[i])) << i;
}

TEST(PackedRanges, GivesEveryScanBackBitForBitAndEmptiesTheFrames) {
  const float inf = std::numeric_limits<float>::infinity(), nan = std::numeric_limits<float>::quiet_NaN();
  std::vector<std::vector<float>> scans = {
      {1.07f, 1.08f, 0.0f, 81.91f, 0.01f, 1.07f},             // whole centimetres, as CARMEN writes
      {1.071f, 3.333f, 0.0f, 12.5f},                          // millimetres
      {1.0712f, 2.0f},                                        // neither: the floats kept
      {1.0f, inf, 2.0f},                                      // no unit for infinity
      {1.0f, nan},
      {-0.5f, 1e9f, std::nextafter(1.0f, 2.0f)},              // far, negative, the float above 1
      {},
  };
  std::vector<geometry::SensorFrame> frames;
  for (const std::vector<float>& scan : scans) frames.push_back(Frame(scan));
  const PackedRanges packed(frames);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    EXPECT_TRUE(frames[i].scan.ranges.empty()) << i;
    EXPECT_EQ(frames[i].scan.ranges.capacity(), 0u) << i;
    EXPECT_EQ(frames[i].scan.stamp, 1.5) << i;
    geometry::LaserScan scan;
    scan.ranges = {9.0f, 9.0f, 9.0f, 9.0f, 9.0f, 9.0f, 9.0f, 9.0f};  // overwritten, not appended to
    packed.Unpack(i, scan);
    ExpectSameBits(scans[i], scan.ranges);
  }
}

TEST(PackedRanges, TakesAboutOneByteAReadingForCentimetreScans) {
  std::vector<geometry::SensorFrame> frames;
  std::vector<std::vector<float>> scans;
  for (int s = 0; s < 50; ++s) {
    std::vector<float> ranges;
    for (int b = 0; b < 180; ++b)
      ranges.push_back(static_cast<float>((300 + 40 * std::sin(0.05 * (b + s))) / 100.0));
    for (float& r : ranges) r = static_cast<float>(std::nearbyint(r * 100.0) / 100.0);
    scans.push_back(ranges);
    frames.push_back(Frame(ranges));
  }
  const PackedRanges packed(frames);
  EXPECT_LE(packed.bytes(), 50u * 180u * 3u / 2u);  // against 4 bytes a float
  for (std::size_t i = 0; i < frames.size(); ++i) {
    geometry::LaserScan scan;
    packed.Unpack(i, scan);
    ExpectSameBits(scans[i], scan.ranges);
  }
}

}  // namespace
}  // namespace dgmap::io
