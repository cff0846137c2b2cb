#include "io/bag_structure.h"

#include <bzlib.h>
#include <roslz4/lz4s.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include "io/log.h"

namespace dgmap::io {
namespace {

// Record kinds ("op" field) of the bag format 2.0.
constexpr std::uint8_t kMessageData = 0x02;
constexpr std::uint8_t kBagHeader = 0x03;
constexpr std::uint8_t kIndexData = 0x04;
constexpr std::uint8_t kChunk = 0x05;
constexpr std::uint8_t kChunkInfo = 0x06;
constexpr std::uint8_t kConnection = 0x07;
constexpr std::string_view kMagic = "#ROSBAG V2.0\n";
constexpr std::string_view kMagic12 = "#ROSBAG V1.2";
// rosbag writes chunks of about 768 KB; a message may make one larger. A size beyond this is a
// damaged field, and allocating it would be the next failure.
constexpr std::uint32_t kMaxChunkBytes = 1u << 28;

using Fields = std::map<std::string, std::string, std::less<>>;

template <typename T>
T Decode(std::string_view bytes) {
  T value;
  std::memcpy(&value, bytes.data(), sizeof value);  // the format is little-endian, as is x86-64
  return value;
}

class Checker {
 public:
  explicit Checker(const std::filesystem::path& path) : path_(path), file_(path, std::ios::binary) {
    if (!file_) throw InputError(path_.string() + ": cannot open");
    file_.seekg(0, std::ios::end);
    size_ = static_cast<std::uint64_t>(file_.tellg());
  }

  void Run() {
    // rosbag takes the format from the first line with sscanf("#ROS%s V%d.%d") into a 100-byte
    // buffer: a longer word overflows it, and "#ROSBAG V2.0junk" passes for 2.0 with the records
    // starting after the next newline (the fuzzer found one that made rosbag allocate 1.8 GB).
    // Not "#ROS" at all: rosbag refuses the file itself. Otherwise only the lines that real bags
    // have pass; format 1.2 is left to rosbag.
    if (size_ < 4 || Bytes(0, 4, "the format line") != "#ROS") return;
    const std::string start = Bytes(0, std::min<std::uint64_t>(size_, 64), "the format line");
    const std::string_view line = std::string_view(start).substr(0, start.find('\n'));
    if (line == kMagic12) return;
    Require(start.size() >= kMagic.size() && start.substr(0, kMagic.size()) == kMagic, 0,
            "the first line is neither '#ROSBAG V2.0' nor '#ROSBAG V1.2'");
    std::uint64_t position = kMagic.size();
    const Fields header = HeaderAt(position, "the bag header");
    Require(Op(header, position) == kBagHeader, position, "the bag header record is not one");
    const auto index_pos = Field<std::uint64_t>(header, "index_pos", position);
    if (index_pos == 0) return;  // unindexed: rosbag says so
    const auto connections = Field<std::uint32_t>(header, "conn_count", position);
    const auto chunks = Field<std::uint32_t>(header, "chunk_count", position);
    // What rosbag reads at index_pos: the connection records, then the chunk infos.
    position = index_pos;
    for (std::uint32_t i = 0; i < connections; ++i) {
      const Fields fields = HeaderAt(position, "a connection record");
      Require(Op(fields, position) == kConnection, position, "expected a connection record");
      // rosbag parses the record's data as a header too (topic, type, md5sum, definition): the
      // fuzzer found a damaged field length there read past rosbag's buffer.
      const std::uint64_t data_length_at = DataStart(position) - 4;
      HeaderAt(data_length_at, "a connection header");
      position = RecordEnd(position);
    }
    struct ChunkInfo {
      std::uint64_t chunk_pos;
      std::size_t connections;
    };
    std::vector<ChunkInfo> infos;
    for (std::uint32_t i = 0; i < chunks; ++i) {
      const std::uint64_t at = position;
      const Fields fields = HeaderAt(at, "a chunk info record");
      Require(Op(fields, at) == kChunkInfo, at, "expected a chunk info record");
      const auto count = Field<std::uint32_t>(fields, "count", at);
      // rosbag reads count (connection, messages) pairs right after the data length, whatever
      // the data length says.
      const std::uint64_t pairs_at = DataStart(at);
      const std::string pairs = Bytes(pairs_at, 8ull * count, "a chunk info's connection list");
      std::set<std::uint32_t> ids;
      for (std::uint32_t k = 0; k < count; ++k)
        ids.insert(Decode<std::uint32_t>(std::string_view(pairs).substr(8 * k, 4)));
      infos.push_back({Field<std::uint64_t>(fields, "chunk_pos", at), ids.size()});
      position = pairs_at + 8ull * count;
    }
    for (const ChunkInfo& info : infos) CheckChunk(info.chunk_pos, info.connections);
  }

 private:
  [[noreturn]] void Fail(std::uint64_t position, const std::string& what) const {
    throw InputError(path_.string() + ": byte " + std::to_string(position) + ": " + what +
                     " (damaged bag?)");
  }
  // `what` is only built into a message on failure: checks run for every record.
  void Require(bool condition, std::uint64_t position, std::string_view what) const {
    if (!condition) Fail(position, std::string(what));
  }

  std::string Bytes(std::uint64_t at, std::uint64_t count, const char* what) {
    if (at > size_ || count > size_ - at)
      Fail(at, std::string(what) + " runs past the end of the file");
    std::string bytes(count, '\0');
    file_.clear();
    file_.seekg(static_cast<std::streamoff>(at));
    file_.read(bytes.data(), static_cast<std::streamsize>(count));
    if (!file_) Fail(at, std::string("cannot read ") + what);
    return bytes;
  }

  std::uint32_t U32At(std::uint64_t at, const char* what) {
    return Decode<std::uint32_t>(Bytes(at, 4, what));
  }

  // A record at `at`: u32 header length, header, u32 data length, data.
  Fields HeaderAt(std::uint64_t at, const char* what) {
    const std::uint32_t length = U32At(at, what);
    return ParseHeader(Bytes(at + 4, length, what), at);
  }
  std::uint64_t DataStart(std::uint64_t at) { return at + 4 + U32At(at, "a record") + 4; }
  std::uint64_t RecordEnd(std::uint64_t at) {
    const std::uint64_t data_length_at = at + 4 + U32At(at, "a record");
    return data_length_at + 4 + U32At(data_length_at, "a record's data length");
  }

  // Header fields: u32 length, then "name=value" (ros::Header's layout).
  Fields ParseHeader(std::string_view header, std::uint64_t at) const {
    Fields fields;
    std::size_t offset = 0;
    while (offset < header.size()) {
      Require(header.size() - offset >= 4, at, "a header field's length is cut off");
      const auto length = Decode<std::uint32_t>(header.substr(offset, 4));
      offset += 4;
      Require(length <= header.size() - offset, at, "a header field runs past its header");
      const std::string_view field = header.substr(offset, length);
      const std::size_t equals = field.find('=');
      Require(equals != std::string_view::npos, at, "a header field has no '='");
      // ros::Header keeps the last of two fields of one name, a map here the first: a bag with
      // both would be checked with other values than rosbag reads (the fuzzer found one).
      Require(
          fields
              .emplace(std::string(field.substr(0, equals)), std::string(field.substr(equals + 1)))
              .second,
          at, "a header field appears twice");
      offset += length;
    }
    return fields;
  }

  template <typename T>
  T Field(const Fields& fields, std::string_view name, std::uint64_t at) const {
    const auto it = fields.find(name);
    if (it == fields.end()) Fail(at, "the record has no '" + std::string(name) + "' field");
    if (it->second.size() != sizeof(T))
      Fail(at, "the '" + std::string(name) + "' field has the wrong size");
    return Decode<T>(it->second);
  }
  std::uint8_t Op(const Fields& fields, std::uint64_t at) const {
    return Field<std::uint8_t>(fields, "op", at);
  }

  // The chunk at `at` as rosbag decompresses it, its records, and the index records after it.
  void CheckChunk(std::uint64_t at, std::size_t index_records) {
    const Fields header = HeaderAt(at, "a chunk record");
    Require(Op(header, at) == kChunk, at, "a chunk info points at a record that is no chunk");
    const auto compression = header.find("compression");
    Require(compression != header.end(), at, "the chunk has no 'compression' field");
    const auto size = Field<std::uint32_t>(header, "size", at);
    const std::uint64_t data_at = DataStart(at);
    const std::uint32_t stored = U32At(data_at - 4, "a chunk's data length");
    Require(size <= kMaxChunkBytes && stored <= kMaxChunkBytes, at,
            "the chunk claims more than 256 MiB");
    std::string data = Bytes(data_at, stored, "a chunk");
    std::string chunk;
    bool compression_known = true;
    if (compression->second == "none") {
      Require(size == stored, at,
              "an uncompressed chunk whose size field differs from its data length");
      chunk = std::move(data);
    } else if (compression->second == "bz2" || compression->second == "lz4") {
      chunk.assign(size, '\0');
      unsigned int produced = size;
      const bool ok = compression->second == "bz2"
                          ? BZ2_bzBuffToBuffDecompress(chunk.data(), &produced, data.data(), stored,
                                                       0, 0) == BZ_OK
                          : roslz4_buffToBuffDecompress(data.data(), stored, chunk.data(),
                                                        &produced) == ROSLZ4_OK;
      Require(ok, at, "the " + compression->second + " chunk does not decompress");
      Require(produced == size, at,
              "the chunk decompresses to " + std::to_string(produced) + " bytes, its header says " +
                  std::to_string(size));
    } else {
      // rosbag rejects an unknown compression when it reads the chunk's messages, but it reads
      // the index records after the chunk when it opens the bag: those are still checked (the
      // fuzzer found a bag whose "lz3" chunk hid a damaged index record).
      compression_known = false;
    }
    // Every record of the chunk must lie inside it.
    std::map<std::uint32_t, std::uint8_t> records;  // offset → op
    std::uint64_t offset = 0;
    while (compression_known && offset < chunk.size()) {
      const std::string_view rest = std::string_view(chunk).substr(offset);
      if (rest.size() < 4)
        Fail(at, "a record in the chunk is cut off at offset " + std::to_string(offset));
      const auto header_length = Decode<std::uint32_t>(rest);
      if (header_length > rest.size() - 4 || rest.size() - 4 - header_length < 4)
        Fail(at, "a record header in the chunk runs past its end (offset " +
                     std::to_string(offset) + ")");
      const Fields fields = ParseHeader(rest.substr(4, header_length), at);
      const auto data_length = Decode<std::uint32_t>(rest.substr(4 + header_length));
      if (data_length > rest.size() - 8 - header_length)
        Fail(at, "a record's data in the chunk runs past its end (offset " +
                     std::to_string(offset) + ")");
      records[static_cast<std::uint32_t>(offset)] = Op(fields, at);
      offset += 8ull + header_length + data_length;
    }
    // The index records after the chunk: each entry (sec, nsec, offset) must point at a message
    // record (rosbag reads a record there and takes its data as the message).
    std::uint64_t position = data_at + stored;
    for (std::size_t i = 0; i < index_records; ++i) {
      const Fields fields = HeaderAt(position, "an index record");
      Require(Op(fields, position) == kIndexData, position,
              "expected an index record after the chunk");
      const auto count = Field<std::uint32_t>(fields, "count", position);
      const std::uint64_t entries_at = DataStart(position);
      const std::string entries = Bytes(entries_at, 12ull * count, "an index record");
      for (std::uint32_t k = 0; compression_known && k < count; ++k) {
        const auto entry = Decode<std::uint32_t>(std::string_view(entries).substr(12 * k + 8, 4));
        const auto record = records.find(entry);
        if (record == records.end() || record->second != kMessageData)
          Fail(entries_at + 12ull * k,
               "an index entry points at no message record of the chunk at byte " +
                   std::to_string(at));
      }
      position = entries_at + 12ull * count;
    }
  }

  const std::filesystem::path& path_;
  std::ifstream file_;
  std::uint64_t size_ = 0;
};

}  // namespace

void CheckBagStructure(const std::filesystem::path& path) { Checker(path).Run(); }

}  // namespace dgmap::io
