#pragma once
// The input of the worker_session target: a script for one WorkerSession, as bytes that mutate
// well. fuzz/seeds.cc writes scripts with ScriptWriter; the target reads them with ScriptReader.
//
//   header:  member, epoch, particle count - 1 (mod 8), next step (one byte each)
//   then records, each an op byte (its low two bits) and its operands:
//     0 Message   u16 length (little-endian), that many bytes: a wire::Envelope
//     1 Wait      u8 milliseconds; then the session's Tick
//     2 Results   u8 n: the results of n / 2 waiting tasks come back (n odd: newest first)
//     3 AllResults  every waiting task's result, oldest first
// A script that ends early just ends; the target then returns every task's result.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace dgmap::fuzz {

enum class ScriptOp : std::uint8_t { kMessage = 0, kWait = 1, kResults = 2, kAllResults = 3 };

struct ScriptHeader {
  std::uint8_t member = 0, epoch = 0, particles_minus_one = 0, next_step = 0;
};

struct ScriptRecord {
  ScriptOp op = ScriptOp::kAllResults;
  std::string_view message;  // kMessage
  std::uint8_t operand = 0;  // kWait: milliseconds; kResults: n
};

class ScriptReader {
 public:
  ScriptReader(const std::uint8_t* data, std::size_t size)
      : bytes_(reinterpret_cast<const char*>(data), size) {}

  std::optional<ScriptHeader> Header() {
    if (bytes_.size() < 4) return std::nullopt;
    ScriptHeader header{Byte(), Byte(), Byte(), Byte()};
    return header;
  }

  std::optional<ScriptRecord> Next() {
    if (at_ >= bytes_.size()) return std::nullopt;
    ScriptRecord record;
    record.op = static_cast<ScriptOp>(Byte() & 3);
    if (record.op == ScriptOp::kMessage) {
      std::size_t length = Byte();
      length |= static_cast<std::size_t>(Byte()) << 8;
      length = std::min(length, bytes_.size() - at_);
      record.message = bytes_.substr(at_, length);
      at_ += length;
    } else if (record.op != ScriptOp::kAllResults) {
      record.operand = Byte();
    }
    return record;
  }

 private:
  std::uint8_t Byte() { return at_ < bytes_.size() ? static_cast<std::uint8_t>(bytes_[at_++]) : 0; }

  std::string_view bytes_;
  std::size_t at_ = 0;
};

class ScriptWriter {
 public:
  explicit ScriptWriter(const ScriptHeader& header) {
    for (std::uint8_t byte :
         {header.member, header.epoch, header.particles_minus_one, header.next_step})
      bytes_.push_back(static_cast<char>(byte));
  }
  ScriptWriter& Message(const std::string& envelope) {
    bytes_.push_back(static_cast<char>(ScriptOp::kMessage));
    bytes_.push_back(static_cast<char>(envelope.size() & 0xff));
    bytes_.push_back(static_cast<char>(envelope.size() >> 8));
    bytes_ += envelope;
    return *this;
  }
  ScriptWriter& Wait(std::uint8_t milliseconds) { return Op(ScriptOp::kWait, milliseconds); }
  ScriptWriter& Results(std::uint8_t count, bool newest_first = false) {
    return Op(ScriptOp::kResults, static_cast<std::uint8_t>(count << 1 | (newest_first ? 1 : 0)));
  }
  ScriptWriter& AllResults() {
    bytes_.push_back(static_cast<char>(ScriptOp::kAllResults));
    return *this;
  }
  const std::string& bytes() const { return bytes_; }

 private:
  ScriptWriter& Op(ScriptOp op, std::uint8_t operand) {
    bytes_.push_back(static_cast<char>(op));
    bytes_.push_back(static_cast<char>(operand));
    return *this;
  }
  std::string bytes_;
};

}  // namespace dgmap::fuzz
