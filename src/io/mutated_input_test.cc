// The readers on damaged input: a few hundred logs mutated at random (seeded, so every run tries
// the same ones) must each either read or fail with an InputError that names the file. Anything
// else (another exception, a crash, a hang) fails the test. The cases one by one, each with its
// exact message, are in carmen_reader_test.cc and bag_reader_test.cc; this is the sweep between
// them.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "io/io_test_util.h"
#include "io/log_reader.h"
#ifdef DGMAP_IO_HAS_BAG
#include "io/rosbag_test_writer.h"
#endif

namespace dgmap::io {
namespace {

using testing::ScratchDirectory;

// A CARMEN log as the benchmark logs look: a PARAM line, then per scan two ODOM lines and a
// FLASER line of 20 beams, 0.1 s apart.
std::vector<std::string> BaseCarmenLog() {
  std::vector<std::string> lines = {"PARAM robot_front_laser_max 50 0 host 0"};
  for (int i = 0; i < 30; ++i) {
    const double t = 100.0 + 0.1 * i;
    for (int k = 0; k < 2; ++k) {
      std::ostringstream odom;
      odom << "ODOM " << 0.05 * i + 0.025 * k << " 0.01 " << 0.002 * i << " 0.3 0 0 "
           << t + 0.05 * k << " host " << t + 0.05 * k;
      lines.push_back(odom.str());
    }
    std::ostringstream scan;
    scan << "FLASER 20";
    for (int b = 0; b < 20; ++b) scan << ' ' << 2.0 + 0.1 * b;
    scan << ' ' << 0.05 * i << " 0 0 " << 0.05 * i << " 0 0 " << t + 0.02 << " host " << t + 0.02;
    lines.push_back(scan.str());
  }
  return lines;
}

std::vector<std::string> Split(const std::string& line) {
  std::vector<std::string> fields;
  std::istringstream in(line);
  std::string field;
  while (in >> field) fields.push_back(field);
  return fields;
}

std::string Join(const std::vector<std::string>& fields) {
  std::string line;
  for (const std::string& field : fields) line += (line.empty() ? "" : " ") + field;
  return line;
}

// One to four edits of the kinds a broken disk, a bad converter or a hand edit makes.
std::vector<std::string> Mutate(std::vector<std::string> lines, std::mt19937& random) {
  static const std::vector<std::string> kTokens = {
      "nan",        "-inf",        "inf", "1e308", "-1e308",
      "1e-320",     "-1",          "0",   "abc",   "",
      "1e",         "+",           ".",   "0x10",  "99999999999999999999",
      "4294967297", "-2147483649", "1e6", "5000",  "20",
      "1,5"};
  const int edits = std::uniform_int_distribution<int>(1, 4)(random);
  for (int e = 0; e < edits && !lines.empty(); ++e) {
    const std::size_t at = std::uniform_int_distribution<std::size_t>(0, lines.size() - 1)(random);
    std::vector<std::string> fields = Split(lines[at]);
    const auto field = [&] {
      return std::uniform_int_distribution<std::size_t>(
          0, fields.empty() ? 0 : fields.size() - 1)(random);
    };
    const auto token = [&] {
      return kTokens[std::uniform_int_distribution<std::size_t>(0, kTokens.size() - 1)(random)];
    };
    switch (std::uniform_int_distribution<int>(0, 7)(random)) {
      case 0:  // a field replaced
        if (!fields.empty()) fields[field()] = token();
        lines[at] = Join(fields);
        break;
      case 1:  // a field lost
        if (!fields.empty()) fields.erase(fields.begin() + static_cast<std::ptrdiff_t>(field()));
        lines[at] = Join(fields);
        break;
      case 2:  // a field too many
        fields.insert(fields.begin() + static_cast<std::ptrdiff_t>(field()), token());
        lines[at] = Join(fields);
        break;
      case 3:  // the line cut short
        lines[at].resize(std::uniform_int_distribution<std::size_t>(0, lines[at].size())(random));
        break;
      case 4:  // lines lost
        lines.erase(lines.begin() + static_cast<std::ptrdiff_t>(at),
                    lines.begin() + static_cast<std::ptrdiff_t>(std::min(lines.size(), at + 5)));
        break;
      case 5:  // two lines swapped (stamps out of order)
        std::swap(lines[at],
                  lines[std::uniform_int_distribution<std::size_t>(0, lines.size() - 1)(random)]);
        break;
      case 6: {  // the line replaced by bytes
        std::string bytes(std::uniform_int_distribution<std::size_t>(0, 60)(random), ' ');
        for (char& c : bytes)
          c = static_cast<char>(std::uniform_int_distribution<int>(1, 255)(random));
        lines[at] = bytes;
        break;
      }
      default:  // a line repeated
        lines.insert(lines.begin() + static_cast<std::ptrdiff_t>(at), lines[at]);
        break;
    }
  }
  return lines;
}

// Reads `path`; true when it read. Fails the test on anything but an InputError naming the file.
bool ReadsOrNamesTheFile(const std::filesystem::path& path, const std::string& what) {
  try {
    const Log log = ReadLog(path, {});
    for (const geometry::SensorFrame& frame : log.frames) {
      EXPECT_TRUE(std::isfinite(frame.scan.stamp)) << what;
      EXPECT_TRUE(std::isfinite(frame.odometry.x) && std::isfinite(frame.odometry.y) &&
                  std::isfinite(frame.odometry.theta))
          << what;
    }
    return true;
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find(path.filename().string()), std::string::npos)
        << what << ": " << error.what();
  } catch (const std::exception& error) {
    ADD_FAILURE() << what << ": not an InputError: " << error.what();
  }
  return false;
}

TEST(MutatedInput, CarmenLogsReadOrFailNamingTheFile) {
  ScratchDirectory directory;
  const std::vector<std::string> base = BaseCarmenLog();
  std::mt19937 random(20261216);
  int read = 0, failed = 0;
  for (int trial = 0; trial < 300; ++trial) {
    std::string text;
    for (const std::string& line : Mutate(base, random)) text += line + '\n';
    const bool gzip = trial % 3 == 2;
    if (trial % 7 == 6)
      text.resize(std::uniform_int_distribution<std::size_t>(0, text.size())(random));
    const std::filesystem::path path = directory / (gzip ? "mutated.clf.gz" : "mutated.clf");
    if (gzip) {
      testing::WriteGzipFile(path, text);
      if (trial % 9 == 8) {  // the compressed stream cut short
        std::string bytes = testing::ReadFile(path);
        bytes.resize(bytes.size() / 2);
        testing::WriteFile(path, bytes);
      }
    } else {
      testing::WriteFile(path, text);
    }
    (ReadsOrNamesTheFile(path, "trial " + std::to_string(trial)) ? read : failed)++;
  }
  // Both outcomes occur, so the sweep tests both paths.
  EXPECT_GT(read, 20);
  EXPECT_GT(failed, 100);
}

#ifdef DGMAP_IO_HAS_BAG
namespace ra = rosbag_access;

void WriteBag(const std::filesystem::path& path, ra::TestBagWriter::Compression compression) {
  ra::TestBagWriter bag(path.string(), compression);
  bag.Write("/tf_static",
            {ra::TransformMessage{{10, 0}, "base_link", "laser", {0.1, 0.0, 0.2}, {0, 0, 0, 1}}});
  for (int i = 0; i < 20; ++i) {
    const ra::Time stamp{10, static_cast<std::uint32_t>(i) * 40'000'000u};
    ra::OdometryMessage odometry;
    odometry.stamp = stamp;
    odometry.frame_id = "odom";
    odometry.child_frame_id = "base_link";
    odometry.position = {0.02 * i, 0.0, 0.0};
    odometry.orientation = {0.0, 0.0, 0.0, 1.0};
    bag.Write("/odom", odometry);
    ra::ScanMessage scan;
    scan.stamp = {10, static_cast<std::uint32_t>(i) * 40'000'000u + 20'000'000u};
    scan.frame_id = "laser";
    scan.angle_min = -1.5f;
    scan.angle_increment = 0.1f;
    scan.range_min = 0.1f;
    scan.range_max = 30.0f;
    for (int b = 0; b < 31; ++b) scan.ranges.push_back(2.0f + 0.05f * static_cast<float>(b));
    bag.Write("/scan", scan);
  }
  bag.Close();
}

TEST(MutatedInput, BagsReadOrFailNamingTheFile) {
  ScratchDirectory directory;
  std::mt19937 random(1216);
  int read = 0, failed = 0;
  for (const auto compression :
       {ra::TestBagWriter::Compression::kNone, ra::TestBagWriter::Compression::kBz2,
        ra::TestBagWriter::Compression::kLz4}) {
    WriteBag(directory / "base.bag", compression);
    const std::string base = testing::ReadFile(directory / "base.bag");
    for (int trial = 0; trial < 60; ++trial) {
      std::string bytes = base;
      if (trial % 4 == 3) {
        bytes.resize(std::uniform_int_distribution<std::size_t>(0, bytes.size())(random));
      } else {
        const int flips = std::uniform_int_distribution<int>(1, 12)(random);
        for (int f = 0; f < flips; ++f)
          bytes[std::uniform_int_distribution<std::size_t>(0, bytes.size() - 1)(random)] =
              static_cast<char>(std::uniform_int_distribution<int>(0, 255)(random));
      }
      const std::filesystem::path path = directory / "mutated.bag";
      testing::WriteFile(path, bytes);
      (ReadsOrNamesTheFile(path, "bag trial " + std::to_string(trial)) ? read : failed)++;
    }
  }
  EXPECT_GT(read, 0);
  EXPECT_GT(failed, 0);
}

std::string U32(std::uint32_t value) {
  return std::string(reinterpret_cast<const char*>(&value), 4);
}

// The two kinds of damage that crashed or stalled rosbag_storage, one each, with the message.
TEST(MutatedInput, DamagedIndexAndArrayLengthAreNamed) {
  ScratchDirectory directory;
  WriteBag(directory / "base.bag", ra::TestBagWriter::Compression::kNone);
  const std::string base = testing::ReadFile(directory / "base.bag");
  const std::filesystem::path path = directory / "damaged.bag";
  // An index entry pointing far past its chunk (rosbag read there: a crash).
  {
    std::string bytes = base;
    // Top-level records follow each other from byte 13: u32 header length, header, u32 data
    // length, data. The first index record's first entry is (sec, nsec, offset).
    const std::string index_op("op=\x04", 4);
    std::size_t entries = 0;
    for (std::size_t at = 13; at + 8 <= bytes.size() && entries == 0;) {
      std::uint32_t header_length = 0, data_length = 0;
      std::memcpy(&header_length, bytes.data() + at, 4);
      std::memcpy(&data_length, bytes.data() + at + 4 + header_length, 4);
      if (std::string_view(bytes).substr(at + 4, header_length).find(index_op) !=
          std::string_view::npos)
        entries = at + 8 + header_length;
      at += 8ull + header_length + data_length;
    }
    ASSERT_NE(entries, 0u);
    bytes.replace(entries + 8, 4, U32(0x00FFFF00u));
    testing::WriteFile(path, bytes);
    try {
      ReadLog(path, {});
      ADD_FAILURE() << "read a bag whose index points outside its chunk";
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what()).find("an index entry points at no message record"),
                std::string::npos)
          << error.what();
    }
  }
  // A LaserScan whose range count says 2^31: rosbag's deserializer allocated and cleared 8 GB.
  {
    std::string bytes = base;
    std::string ranges = U32(31);
    for (int b = 0; b < 2; ++b) {
      const float value = 2.0f + 0.05f * static_cast<float>(b);
      ranges += std::string(reinterpret_cast<const char*>(&value), 4);
    }
    const std::size_t at = bytes.find(ranges);  // the first scan's ranges
    ASSERT_NE(at, std::string::npos);
    bytes.replace(at, 4, U32(0x80000000u));
    testing::WriteFile(path, bytes);
    try {
      ReadLog(path, {});
      ADD_FAILURE() << "read a scan of 2^31 ranges";
    } catch (const InputError& error) {
      EXPECT_NE(std::string(error.what())
                    .find("damaged.bag: topic '/scan': a sensor_msgs/LaserScan message at 10.02"),
                std::string::npos)
          << error.what();
      EXPECT_NE(std::string(error.what()).find("declares 2147483648 elements"), std::string::npos)
          << error.what();
    }
  }
}

// What the bag_reader fuzzer found (fuzz/corpus/bag_reader/regression-*), one test each.
std::string ErrorReading(const std::filesystem::path& path) {
  try {
    ReadLog(path, {});
  } catch (const InputError& error) {
    return error.what();
  }
  return "(read without an error)";
}

// Writes `bytes` as damaged.bag in `directory`: reading it must fail naming a header field that
// runs past its header.
void ExpectFieldPastItsHeader(const ScratchDirectory& directory, const std::string& bytes) {
  const std::filesystem::path path = directory / "damaged.bag";
  testing::WriteFile(path, bytes);
  EXPECT_THAT(ErrorReading(path),
              ::testing::MatchesRegex(".*damaged.bag: byte [0-9]+: a header field runs past its "
                                      "header \\(damaged bag\\?\\)"));
}

// rosbag reads the index records after every chunk when it opens a bag, whatever the chunk's
// compression; the check returned early on an unknown compression, and rosbag then parsed a
// damaged index record header past its buffer.
TEST(MutatedInput, UnknownCompressionDoesNotHideADamagedIndexRecord) {
  ScratchDirectory directory;
  WriteBag(directory / "base.bag", ra::TestBagWriter::Compression::kNone);
  std::string bytes = testing::ReadFile(directory / "base.bag");
  const std::size_t compression = bytes.find("compression=none");
  ASSERT_NE(compression, std::string::npos);
  bytes.replace(compression, 16, "compression=zzzz");
  // The first index record's op field: its length becomes far larger than its header.
  const std::size_t op = bytes.find(std::string("\x04\0\0\0op=\x04", 8));
  ASSERT_NE(op, std::string::npos);
  bytes.replace(op, 4, U32(0x000F0000u));
  ExpectFieldPastItsHeader(directory, bytes);
}

// rosbag parses a connection record's data as a header (topic, type, md5sum, definition); a
// field length there was not checked and rosbag read past its buffer.
TEST(MutatedInput, DamagedConnectionHeaderIsNamed) {
  ScratchDirectory directory;
  WriteBag(directory / "base.bag", ra::TestBagWriter::Compression::kBz2);
  std::string bytes = testing::ReadFile(directory / "base.bag");
  // The connection records at index_pos are the last ones in the file.
  const std::size_t md5sum = bytes.rfind("md5sum=");
  ASSERT_NE(md5sum, std::string::npos);
  bytes.replace(md5sum - 4, 4, U32(0x00010000u));
  ExpectFieldPastItsHeader(directory, bytes);
}

// rosbag takes the format from the first line with sscanf("#ROS%s V%d.%d") into a 100-byte
// buffer: "#ROSBAG V2.0t…" passed for 2.0 (with the records after the next newline: a 1.8 GB
// allocation from 69 bytes), and a long word overflows the buffer.
TEST(MutatedInput, OnlyRealVersionLinesReachRosbag) {
  ScratchDirectory directory;
  WriteBag(directory / "base.bag", ra::TestBagWriter::Compression::kNone);
  const std::string base = testing::ReadFile(directory / "base.bag");
  const std::filesystem::path path = directory / "damaged.bag";
  const std::string expected =
      "damaged.bag: byte 0: the first line is neither '#ROSBAG V2.0' nor '#ROSBAG V1.2' (damaged "
      "bag?)";
  std::string bytes = base;
  bytes[12] = 't';
  testing::WriteFile(path, bytes);
  EXPECT_THAT(ErrorReading(path), ::testing::HasSubstr(expected));
  testing::WriteFile(path, "#ROS" + std::string(300, 'A') + " V2.0\n" + base.substr(13));
  EXPECT_THAT(ErrorReading(path), ::testing::HasSubstr(expected));
}

// Two header fields of one name: rosbag keeps the last, the check kept the first, so it checked
// other offsets than rosbag then read. The bag header record (at byte 13) is padded: a second
// index_pos field is put into its header and taken out of its padding, so nothing else moves.
TEST(MutatedInput, HeaderFieldTwiceIsRefused) {
  ScratchDirectory directory;
  WriteBag(directory / "base.bag", ra::TestBagWriter::Compression::kNone);
  std::string bytes = testing::ReadFile(directory / "base.bag");
  std::uint32_t header_length = 0, data_length = 0;
  std::memcpy(&header_length, bytes.data() + 13, 4);
  std::memcpy(&data_length, bytes.data() + 17 + header_length, 4);
  const std::string field = U32(18) + "index_pos=" + std::string(8, '\x7f');
  ASSERT_GE(data_length, field.size());
  bytes.replace(17 + header_length, 4, U32(data_length - static_cast<std::uint32_t>(field.size())));
  bytes.insert(17 + header_length, field);
  bytes.replace(13, 4, U32(header_length + static_cast<std::uint32_t>(field.size())));
  bytes.erase(21 + header_length + field.size(), field.size());  // from the padding
  ASSERT_EQ(bytes.size(), testing::ReadFile(directory / "base.bag").size());
  const std::filesystem::path path = directory / "damaged.bag";
  testing::WriteFile(path, bytes);
  EXPECT_THAT(ErrorReading(path),
              ::testing::HasSubstr("damaged.bag: byte 13: a header field appears twice"));
}
#endif

}  // namespace
}  // namespace dgmap::io
