#include "transport/wire_codec.h"

#include <zstd.h>

#include <spdlog/spdlog.h>

#include <atomic>
#include <bit>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <mutex>

namespace dgmap::transport {
namespace {

// PatchContent carries grid::Cell field by field: a change of Cell must be mirrored in wire.proto
// (and kProtocolVersion bumped).
static_assert(sizeof(grid::Cell) == 8 &&
                  std::is_same_v<decltype(grid::Cell::offset_x), std::uint16_t> &&
                  std::is_same_v<decltype(grid::Cell::hits), std::uint16_t>,
              "grid::Cell changed: update PatchContent in wire.proto and its codec");

// zstd's fastest level: patches are mostly zero cells, which level 1 already squeezes, and the
// main robot's CPU is the scarce one.
constexpr int kCompressionLevel = 1;
constexpr std::size_t kMaxBeams = 1 << 16;
constexpr std::size_t kMaxSlots = 1 << 20;
constexpr std::int32_t kMaxPatchCoordinate = 1 << 24;
constexpr double kMaxCoordinate = 1e7;  // metres: poses and cell means beyond are garbage

[[noreturn]] void Fail(const std::string& what) { throw DecodeError(what); }

void CheckFinite(double value, const char* field) {
  if (!std::isfinite(value)) Fail(std::string(field) + " is not finite");
}

void CheckCoordinate(double value, const char* field) {
  CheckFinite(value, field);
  if (std::abs(value) > kMaxCoordinate)
    Fail(std::string(field) + " = " + std::to_string(value) + " is out of range");
}

void CheckRange(double value, double low, double high, const char* field) {
  if (!(value >= low && value <= high))
    Fail(std::string(field) + " = " + std::to_string(value) + " is outside [" +
         std::to_string(low) + ", " + std::to_string(high) + "]");
}

template <typename Repeated>
void CheckCount(const Repeated& values, std::size_t expected, const char* field) {
  if (static_cast<std::size_t>(values.size()) != expected)
    Fail(std::string(field) + " has " + std::to_string(values.size()) + " values, expected " +
         std::to_string(expected));
}

template <typename Repeated>
void CheckAtMost(const Repeated& values, std::size_t limit, const char* field) {
  if (static_cast<std::size_t>(values.size()) > limit)
    Fail(std::string(field) + " has " + std::to_string(values.size()) + " values, more than " +
         std::to_string(limit));
}

void SetPoses(google::protobuf::RepeatedField<double>* poses, const geometry::Pose2& pose) {
  poses->Add(pose.x);
  poses->Add(pose.y);
  poses->Add(pose.theta);
}

geometry::Pose2 PoseAt(const google::protobuf::RepeatedField<double>& poses, std::size_t i) {
  const geometry::Pose2 pose{poses[static_cast<int>(3 * i)], poses[static_cast<int>(3 * i + 1)],
                             poses[static_cast<int>(3 * i + 2)]};
  CheckCoordinate(pose.x, "pose.x");
  CheckCoordinate(pose.y, "pose.y");
  CheckCoordinate(pose.theta, "pose.theta");
  return pose;
}

float DecodeRange(std::uint32_t code, std::uint32_t divisor) {
  return static_cast<float>(static_cast<double>(code - 1) / static_cast<double>(divisor));
}

// The integer code of a reading if decoding it gives back the same bits.
std::optional<std::uint32_t> RangeCode(float range, std::uint32_t divisor) {
  if (!(range >= 0.0f) || range > 1e5f) return std::nullopt;  // NaN, inf, negative: as floats
  const long long units = std::llround(static_cast<double>(range) * divisor);
  if (units < 0 || units >= (1ll << 31)) return std::nullopt;
  const std::uint32_t code = static_cast<std::uint32_t>(units) + 1;
  const float decoded = DecodeRange(code, divisor);
  if (std::memcmp(&decoded, &range, sizeof range) != 0) return std::nullopt;
  return code;
}

// Noise is all zeros unless the improved proposal is on; zeros are not sent.
bool HasNoise(const filter::ParticleWork& work) {
  return work.noise[0] != 0.0 || work.noise[1] != 0.0 || work.noise[2] != 0.0;
}

}  // namespace

PoseStep StepBetween(const geometry::Pose2& from, const geometry::Pose2& to) {
  auto step = [](double a, double b) {
    return std::bit_cast<std::int64_t>(std::bit_cast<std::uint64_t>(b) -
                                       std::bit_cast<std::uint64_t>(a));
  };
  return {step(from.x, to.x), step(from.y, to.y), step(from.theta, to.theta)};
}

geometry::Pose2 ApplyStep(const geometry::Pose2& from, const PoseStep& step) {
  auto apply = [](double a, std::int64_t s) {
    return std::bit_cast<double>(std::bit_cast<std::uint64_t>(a) + std::bit_cast<std::uint64_t>(s));
  };
  return {apply(from.x, step[0]), apply(from.y, step[1]), apply(from.theta, step[2])};
}

wire::Pose ToProto(const geometry::Pose2& pose) {
  wire::Pose proto;
  proto.set_x(pose.x);
  proto.set_y(pose.y);
  proto.set_theta(pose.theta);
  return proto;
}

geometry::Pose2 FromProto(const wire::Pose& proto) {
  CheckCoordinate(proto.x(), "pose.x");
  CheckCoordinate(proto.y(), "pose.y");
  CheckCoordinate(proto.theta(), "pose.theta");
  return {proto.x(), proto.y(), proto.theta()};
}

wire::MatcherOptions ToProto(const matching::MatcherOptions& options) {
  wire::MatcherOptions proto;
  proto.set_max_range(options.maxRange);
  proto.set_max_urange(options.maxUrange);
  proto.set_sigma(options.sigma);
  proto.set_kernel_size(options.kernelSize);
  proto.set_lstep(options.lstep);
  proto.set_astep(options.astep);
  proto.set_iterations(options.iterations);
  proto.set_lsigma(options.lsigma);
  proto.set_lskip(options.lskip);
  proto.set_minimum_score(options.minimumScore);
  proto.set_free_cell_check(options.freeCellCheck);
  proto.set_improved_proposal(options.improved_proposal);
  proto.set_llsamplerange(options.llsamplerange);
  proto.set_llsamplestep(options.llsamplestep);
  proto.set_lasamplerange(options.lasamplerange);
  proto.set_lasamplestep(options.lasamplestep);
  return proto;
}

matching::MatcherOptions FromProto(const wire::MatcherOptions& proto) {
  // Bounds that keep a worker from looping or allocating without end; real settings are far inside.
  CheckRange(proto.max_range(), 0.0, 1e4, "matcher.max_range");
  CheckRange(proto.max_urange(), 0.0, 1e4, "matcher.max_urange");
  CheckRange(proto.sigma(), 1e-12, 1e6, "matcher.sigma");
  CheckRange(proto.kernel_size(), 0, 16, "matcher.kernel_size");
  CheckRange(proto.lstep(), 0.0, 1e3, "matcher.lstep");
  CheckRange(proto.astep(), 0.0, 1e3, "matcher.astep");
  CheckRange(proto.iterations(), 0, 64, "matcher.iterations");
  CheckRange(proto.lsigma(), 1e-12, 1e6, "matcher.lsigma");
  CheckRange(proto.lskip(), 0, 1 << 16, "matcher.lskip");
  CheckRange(proto.minimum_score(), -1e12, 1e12, "matcher.minimum_score");
  CheckRange(proto.llsamplerange(), 0.0, 1e3, "matcher.llsamplerange");
  CheckRange(proto.llsamplestep(), 0.0, 1e3, "matcher.llsamplestep");
  CheckRange(proto.lasamplerange(), 0.0, 1e3, "matcher.lasamplerange");
  CheckRange(proto.lasamplestep(), 0.0, 1e3, "matcher.lasamplestep");
  if (proto.llsamplestep() > 0 && proto.llsamplerange() / proto.llsamplestep() > 50)
    Fail("matcher.llsamplerange / llsamplestep > 50");
  if (proto.lasamplestep() > 0 && proto.lasamplerange() / proto.lasamplestep() > 50)
    Fail("matcher.lasamplerange / lasamplestep > 50");
  matching::MatcherOptions options;
  options.maxRange = proto.max_range();
  options.maxUrange = proto.max_urange();
  options.sigma = proto.sigma();
  options.kernelSize = proto.kernel_size();
  options.lstep = proto.lstep();
  options.astep = proto.astep();
  options.iterations = proto.iterations();
  options.lsigma = proto.lsigma();
  options.lskip = proto.lskip();
  options.minimumScore = proto.minimum_score();
  options.freeCellCheck = proto.free_cell_check();
  options.improved_proposal = proto.improved_proposal();
  options.llsamplerange = proto.llsamplerange();
  options.llsamplestep = proto.llsamplestep();
  options.lasamplerange = proto.lasamplerange();
  options.lasamplestep = proto.lasamplestep();
  return options;
}

wire::GridOptions ToProto(const grid::GridOptions& options) {
  wire::GridOptions proto;
  proto.set_delta(options.delta);
  proto.set_xmin(options.xmin);
  proto.set_ymin(options.ymin);
  proto.set_xmax(options.xmax);
  proto.set_ymax(options.ymax);
  return proto;
}

grid::GridOptions FromProto(const wire::GridOptions& proto) {
  CheckRange(proto.delta(), 1e-3, 100.0, "grid.delta");
  CheckRange(proto.xmin(), -1e5, 1e5, "grid.xmin");
  CheckRange(proto.ymin(), -1e5, 1e5, "grid.ymin");
  CheckRange(proto.xmax(), -1e5, 1e5, "grid.xmax");
  CheckRange(proto.ymax(), -1e5, 1e5, "grid.ymax");
  // The initial patch table is allocated at once: keep it below 4 M entries.
  const double patch_metres = proto.delta() * grid::kPatchSize;
  const double columns = std::abs(proto.xmax() - proto.xmin()) / patch_metres + 2;
  const double rows = std::abs(proto.ymax() - proto.ymin()) / patch_metres + 2;
  if (columns * rows > static_cast<double>(1 << 22)) Fail("grid extent / delta is too large");
  return {proto.delta(), proto.xmin(), proto.ymin(), proto.xmax(), proto.ymax()};
}

wire::LaserScan ToProto(const geometry::LaserScan& scan) {
  wire::LaserScan proto;
  proto.set_stamp(scan.stamp);
  proto.set_angle_min(scan.angle_min);
  proto.set_angle_increment(scan.angle_increment);
  proto.set_range_min(scan.range_min);
  proto.set_range_max(scan.range_max);
  *proto.mutable_mount() = ToProto(scan.mount);
  // Integer codes when they reproduce (nearly) every reading bit for bit: half the bytes of floats.
  for (const std::uint32_t divisor : {100u, 1000u}) {
    std::size_t exceptions = 0;
    for (float range : scan.ranges)
      if (!RangeCode(range, divisor)) ++exceptions;
    if (4 * exceptions > scan.ranges.size()) continue;
    proto.set_range_divisor(divisor);
    proto.mutable_range_codes()->Reserve(static_cast<int>(scan.ranges.size()));
    for (float range : scan.ranges) {
      const std::optional<std::uint32_t> code = RangeCode(range, divisor);
      proto.add_range_codes(code.value_or(0));
      if (!code) proto.add_ranges(range);
    }
    return proto;
  }
  proto.mutable_ranges()->Add(scan.ranges.begin(), scan.ranges.end());
  return proto;
}

geometry::LaserScan FromProto(const wire::LaserScan& proto) {
  CheckFinite(proto.stamp(), "scan.stamp");
  CheckRange(proto.angle_min(), -100.0, 100.0, "scan.angle_min");
  CheckRange(proto.angle_increment(), -10.0, 10.0, "scan.angle_increment");
  CheckFinite(proto.range_min(), "scan.range_min");
  // range_max may be +inf in some drivers; NaN is not.
  if (std::isnan(proto.range_max())) Fail("scan.range_max is NaN");
  CheckAtMost(proto.ranges(), kMaxBeams, "scan.ranges");
  CheckAtMost(proto.range_codes(), kMaxBeams, "scan.range_codes");
  geometry::LaserScan scan;
  scan.stamp = proto.stamp();
  scan.angle_min = proto.angle_min();
  scan.angle_increment = proto.angle_increment();
  scan.range_min = proto.range_min();
  scan.range_max = proto.range_max();
  if (proto.range_divisor() == 0) {
    if (proto.range_codes_size() != 0) Fail("scan.range_codes without range_divisor");
    scan.ranges.assign(proto.ranges().begin(), proto.ranges().end());  // NaN and inf are "invalid"
  } else {
    if (proto.range_divisor() > 1000000) Fail("scan.range_divisor out of range");
    scan.ranges.reserve(static_cast<std::size_t>(proto.range_codes_size()));
    int exception = 0;
    for (std::uint32_t code : proto.range_codes()) {
      if (code == 0) {
        if (exception >= proto.ranges_size())
          Fail("scan.range_codes: more exceptions than scan.ranges");
        scan.ranges.push_back(proto.ranges(exception++));
      } else {
        scan.ranges.push_back(DecodeRange(code, proto.range_divisor()));
      }
    }
    if (exception != proto.ranges_size()) Fail("scan.ranges: values left over after the codes");
  }
  scan.mount = FromProto(proto.mount());
  return scan;
}

namespace {

constexpr std::size_t kCellBytes = 10;

void PutU16(char* out, std::uint16_t value) {
  out[0] = static_cast<char>(value & 0xff);
  out[1] = static_cast<char>(value >> 8);
}

std::uint16_t GetU16(const char* in) {
  return static_cast<std::uint16_t>(static_cast<unsigned char>(in[0]) |
                                    (static_cast<unsigned char>(in[1]) << 8));
}

}  // namespace

wire::PatchContent ToProto(const PatchContent& content) {
  wire::PatchContent proto;
  proto.set_px(content.key.px);
  proto.set_py(content.key.py);
  proto.set_sequence(content.key.sequence);
  proto.set_slot(content.key.slot);
  proto.set_relative(content.relative);
  std::string* cells = proto.mutable_cells();
  cells->resize(content.cells.size() * kCellBytes);
  char* out = cells->data();
  for (const CellChange& change : content.cells) {
    PutU16(out, change.index);
    PutU16(out + 2, change.cell.offset_x);
    PutU16(out + 4, change.cell.offset_y);
    PutU16(out + 6, change.cell.hits);
    PutU16(out + 8, change.cell.visits);
    out += kCellBytes;
  }
  return proto;
}

PatchContent FromProto(const wire::PatchContent& proto) {
  if (std::abs(proto.px()) > kMaxPatchCoordinate || std::abs(proto.py()) > kMaxPatchCoordinate)
    Fail("patch coordinates out of range");
  const std::string& cells = proto.cells();
  if (cells.size() % kCellBytes != 0)
    Fail("patch.cells: " + std::to_string(cells.size()) + " bytes, not whole cells");
  const std::size_t n = cells.size() / kCellBytes;
  if (n > static_cast<std::size_t>(grid::kPatchSize * grid::kPatchSize))
    Fail("patch.cells: more cells than a patch has");
  PatchContent content;
  content.key = {proto.sequence(), proto.slot(), proto.px(), proto.py()};
  content.relative = proto.relative();
  content.cells.resize(n);
  const char* in = cells.data();
  int previous = -1;
  for (std::size_t i = 0; i < n; ++i, in += kCellBytes) {
    CellChange& change = content.cells[i];
    change.index = GetU16(in);
    if (change.index >= grid::kPatchSize * grid::kPatchSize)
      Fail("patch.cells: cell index beyond the patch");
    if (static_cast<int>(change.index) <= previous) Fail("patch.cells: cell indexes must increase");
    previous = change.index;
    change.cell.offset_x = GetU16(in + 2);
    change.cell.offset_y = GetU16(in + 4);
    change.cell.hits = GetU16(in + 6);
    change.cell.visits = GetU16(in + 8);
  }
  return content;
}

wire::PatchTable ToProto(const std::vector<PatchKey>& table) {
  wire::PatchTable proto;
  const int n = static_cast<int>(table.size());
  proto.mutable_px()->Reserve(n);
  proto.mutable_py()->Reserve(n);
  proto.mutable_sequence()->Reserve(n);
  proto.mutable_slot()->Reserve(n);
  for (const PatchKey& key : table) {
    proto.add_px(key.px);
    proto.add_py(key.py);
    proto.add_sequence(key.sequence);
    proto.add_slot(key.slot);
  }
  return proto;
}

std::vector<PatchKey> FromProto(const wire::PatchTable& proto, const DecodeLimits& limits) {
  const std::size_t n = static_cast<std::size_t>(proto.px_size());
  CheckAtMost(proto.px(), limits.max_map_patches, "patch_table.px");
  CheckCount(proto.py(), n, "patch_table.py");
  CheckCount(proto.sequence(), n, "patch_table.sequence");
  CheckCount(proto.slot(), n, "patch_table.slot");
  std::vector<PatchKey> table(n);
  std::int64_t min_x = 0, max_x = 0, min_y = 0, max_y = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const int k = static_cast<int>(i);
    table[i] = {proto.sequence(k), proto.slot(k), proto.px(k), proto.py(k)};
    if (std::abs(table[i].px) > kMaxPatchCoordinate || std::abs(table[i].py) > kMaxPatchCoordinate)
      Fail("patch_table: coordinates out of range");
    if (i == 0) {
      min_x = max_x = table[i].px;
      min_y = max_y = table[i].py;
    }
    min_x = std::min<std::int64_t>(min_x, table[i].px);
    max_x = std::max<std::int64_t>(max_x, table[i].px);
    min_y = std::min<std::int64_t>(min_y, table[i].py);
    max_y = std::max<std::int64_t>(max_y, table[i].py);
  }
  // The receiver allocates a table covering the bounding box: keep that bounded too.
  if (n > 0 && static_cast<double>(max_x - min_x + 1) * static_cast<double>(max_y - min_y + 1) >
                   static_cast<double>(limits.max_map_patches))
    Fail("patch_table: bounding box too large");
  return table;
}

wire::MapBounds ToProto(const MapBounds& bounds) {
  wire::MapBounds proto;
  proto.set_origin_x(bounds.origin_x);
  proto.set_origin_y(bounds.origin_y);
  proto.set_width(static_cast<std::uint32_t>(bounds.width));
  proto.set_height(static_cast<std::uint32_t>(bounds.height));
  return proto;
}

MapBounds FromProto(const wire::MapBounds& proto) {
  if (std::abs(proto.origin_x()) > kMaxPatchCoordinate ||
      std::abs(proto.origin_y()) > kMaxPatchCoordinate || proto.width() > (1u << 16) ||
      proto.height() > (1u << 16))
    Fail("map bounds out of range");
  return {proto.origin_x(), proto.origin_y(), static_cast<int>(proto.width()),
          static_cast<int>(proto.height())};
}

wire::WorkerLoad ToProto(const WorkerLoad& load) {
  wire::WorkerLoad proto;
  proto.set_busy_seconds(load.busy_seconds);
  proto.set_cpu_seconds(load.cpu_seconds);
  proto.set_wall_seconds(load.wall_seconds);
  return proto;
}

WorkerLoad FromProto(const wire::WorkerLoad& proto) {
  CheckRange(proto.busy_seconds(), 0.0, 1e9, "load.busy_seconds");
  CheckRange(proto.cpu_seconds(), 0.0, 1e12, "load.cpu_seconds");
  CheckRange(proto.wall_seconds(), 0.0, 1e12, "load.wall_seconds");
  return {proto.busy_seconds(), proto.cpu_seconds(), proto.wall_seconds()};
}

std::string CompressBundle(const PatchBundle& bundle) {
  wire::PatchBundle proto;
  for (const auto& table : bundle.maps) *proto.add_maps() = ToProto(table);
  for (const PatchContent& content : bundle.contents) *proto.add_contents() = ToProto(content);
  const std::string raw = proto.SerializeAsString();
  std::string compressed(ZSTD_compressBound(raw.size()), '\0');
  // One context per thread, reused: ZSTD_compress would allocate (and page in) a fresh one of
  // about a megabyte on every call.
  thread_local const std::unique_ptr<ZSTD_CCtx, decltype(&ZSTD_freeCCtx)> context(ZSTD_createCCtx(),
                                                                                  ZSTD_freeCCtx);
  const std::size_t size = ZSTD_compressCCtx(context.get(), compressed.data(), compressed.size(),
                                             raw.data(), raw.size(), kCompressionLevel);
  if (ZSTD_isError(size)) throw std::runtime_error(std::string("zstd: ") + ZSTD_getErrorName(size));
  compressed.resize(size);
  return compressed;
}

PatchBundle DecompressBundle(std::string_view bytes, const DecodeLimits& limits) {
  PatchBundle bundle;
  if (bytes.empty()) return bundle;
  const unsigned long long declared = ZSTD_getFrameContentSize(bytes.data(), bytes.size());
  if (declared == ZSTD_CONTENTSIZE_ERROR) Fail("patches: not a zstd frame");
  // ZSTD_compress always records the size; a frame without it is not ours.
  if (declared == ZSTD_CONTENTSIZE_UNKNOWN) Fail("patches: zstd frame without a content size");
  if (declared > limits.max_inflated_bytes)
    Fail("patches: inflates to " + std::to_string(declared) + " bytes, more than the limit");
  std::string raw(static_cast<std::size_t>(declared), '\0');
  thread_local const std::unique_ptr<ZSTD_DCtx, decltype(&ZSTD_freeDCtx)> context(ZSTD_createDCtx(),
                                                                                  ZSTD_freeDCtx);
  const std::size_t size =
      ZSTD_decompressDCtx(context.get(), raw.data(), raw.size(), bytes.data(), bytes.size());
  if (ZSTD_isError(size)) Fail(std::string("patches: zstd: ") + ZSTD_getErrorName(size));
  if (size != declared) Fail("patches: truncated zstd frame");
  wire::PatchBundle proto;
  if (!proto.ParseFromArray(raw.data(), static_cast<int>(raw.size())))
    Fail("patches: not a PatchBundle");
  bundle.maps.reserve(static_cast<std::size_t>(proto.maps_size()));
  for (const wire::PatchTable& table : proto.maps())
    bundle.maps.push_back(FromProto(table, limits));
  bundle.contents.reserve(static_cast<std::size_t>(proto.contents_size()));
  for (const wire::PatchContent& content : proto.contents())
    bundle.contents.push_back(FromProto(content));
  return bundle;
}

wire::WorkPackage ToProto(const WorkPackage& message) {
  wire::WorkPackage proto;
  proto.set_step(message.step);
  proto.mutable_slot()->Add(message.slots.begin(), message.slots.end());
  proto.set_match(message.match);
  *proto.mutable_matcher() = ToProto(message.matcher);
  *proto.mutable_grid() = ToProto(message.grid);
  *proto.mutable_scan() = ToProto(message.scan);
  bool noise = false;
  for (const filter::ParticleWork& work : message.work) {
    SetPoses(proto.mutable_predicted(), work.predicted);
    noise = noise || HasNoise(work);
  }
  if (noise)
    for (const filter::ParticleWork& work : message.work)
      proto.mutable_noise()->Add(work.noise.begin(), work.noise.end());
  proto.set_patches(CompressBundle(message.patches));
  proto.mutable_base()->Add(message.bases.begin(), message.bases.end());
  return proto;
}

WorkPackage FromProto(const wire::WorkPackage& proto, const DecodeLimits& limits) {
  WorkPackage message;
  message.step = proto.step();
  const std::size_t n = static_cast<std::size_t>(proto.slot_size());
  if (n == 0) Fail("work_package without particles");
  CheckAtMost(proto.slot(), 1024, "work_package.slot");
  CheckCount(proto.predicted(), 3 * n, "work_package.predicted");
  if (proto.noise_size() != 0) CheckCount(proto.noise(), 3 * n, "work_package.noise");
  message.slots.assign(proto.slot().begin(), proto.slot().end());
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (message.slots[i] == message.slots[j])
        Fail("work_package: slot " + std::to_string(message.slots[i]) + " twice");
  message.match = proto.match();
  message.matcher = FromProto(proto.matcher());
  message.grid = FromProto(proto.grid());
  message.scan = FromProto(proto.scan());
  message.work.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    message.work[i].predicted = PoseAt(proto.predicted(), i);
    if (proto.noise_size() != 0)
      for (std::size_t k = 0; k < 3; ++k) {
        const double z = proto.noise(static_cast<int>(3 * i + k));
        CheckFinite(z, "work_package.noise");
        message.work[i].noise[k] = z;
      }
  }
  message.patches = DecompressBundle(proto.patches(), limits);
  if (message.patches.maps.size() != n)
    Fail("work_package.patches: " + std::to_string(message.patches.maps.size()) +
         " patch tables for " + std::to_string(n) + " particles");
  if (proto.base_size() != 0) {
    CheckCount(proto.base(), n, "work_package.base");
    message.bases.assign(proto.base().begin(), proto.base().end());
    for (std::size_t i = 0; i < n; ++i) {
      if (message.bases[i] == 0) continue;
      if (message.bases[i] > message.step)
        Fail("work_package.base: a map from step " + std::to_string(message.bases[i] - 1) +
             " for step " + std::to_string(message.step));
      if (!message.patches.maps[i].empty())
        Fail("work_package: slot " + std::to_string(message.slots[i]) +
             " has both a base map and a patch table");
    }
  }
  return message;
}

wire::WorkReply ToProto(const WorkReply& message) {
  wire::WorkReply proto;
  proto.set_step(message.step);
  proto.set_request(message.request);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  const bool steps = !message.pose_steps.empty();
  for (std::size_t i = 0; i < message.results.size(); ++i) {
    const ParticleResult& particle = message.results[i];
    proto.add_slot(particle.slot);
    if (steps) {
      proto.mutable_pose_step()->Add(message.pose_steps[i].begin(), message.pose_steps[i].end());
    } else {
      SetPoses(proto.mutable_pose(), particle.result.pose);
    }
    proto.add_log_likelihood(particle.result.log_likelihood);
    proto.add_score(particle.result.score);
    proto.add_matched_beams(particle.result.matched_beams);
    proto.add_evaluations(particle.result.evaluations);
  }
  if (!message.changed.empty()) {
    PatchBundle bundle;
    bundle.contents = message.changed;
    proto.set_changed_patches(CompressBundle(bundle));
  }
  if (message.bounds) *proto.mutable_bounds() = ToProto(*message.bounds);
  *proto.mutable_load() = ToProto(message.load);
  return proto;
}

WorkReply FromProto(const wire::WorkReply& proto, const DecodeLimits& limits) {
  WorkReply message;
  message.step = proto.step();
  message.request = proto.request();
  message.member = proto.member();
  message.epoch = proto.epoch();
  const std::size_t n = static_cast<std::size_t>(proto.slot_size());
  CheckAtMost(proto.slot(), kMaxSlots, "work_reply.slot");
  const bool steps = proto.pose_step_size() != 0;
  if (steps) {
    CheckCount(proto.pose_step(), 3 * n, "work_reply.pose_step");
    if (proto.pose_size() != 0) Fail("work_reply: both pose and pose_step");
  } else {
    CheckCount(proto.pose(), 3 * n, "work_reply.pose");
  }
  CheckCount(proto.log_likelihood(), n, "work_reply.log_likelihood");
  CheckCount(proto.score(), n, "work_reply.score");
  CheckCount(proto.matched_beams(), n, "work_reply.matched_beams");
  CheckCount(proto.evaluations(), n, "work_reply.evaluations");
  message.results.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const int k = static_cast<int>(i);
    ParticleResult& particle = message.results[i];
    particle.slot = proto.slot(k);
    if (steps) {
      message.pose_steps.push_back(
          {proto.pose_step(3 * k), proto.pose_step(3 * k + 1), proto.pose_step(3 * k + 2)});
    } else {
      particle.result.pose = PoseAt(proto.pose(), i);
    }
    // -inf is a possible likelihood in principle; NaN never is.
    if (std::isnan(proto.log_likelihood(k)) || std::isnan(proto.score(k)))
      Fail("work_reply: NaN weight");
    particle.result.log_likelihood = proto.log_likelihood(k);
    particle.result.score = proto.score(k);
    particle.result.matched_beams = proto.matched_beams(k);
    particle.result.evaluations = proto.evaluations(k);
  }
  if (!proto.changed_patches().empty()) {
    PatchBundle bundle = DecompressBundle(proto.changed_patches(), limits);
    if (!bundle.maps.empty()) Fail("work_reply.changed_patches: unexpected patch tables");
    message.changed = std::move(bundle.contents);
  }
  if (proto.has_bounds()) message.bounds = FromProto(proto.bounds());
  message.load = FromProto(proto.load());
  return message;
}

wire::StartPackage ToProto(const StartPackage& message) {
  wire::StartPackage proto;
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  proto.set_particle_count(message.particle_count);
  *proto.mutable_matcher() = ToProto(message.matcher);
  *proto.mutable_grid() = ToProto(message.grid);
  proto.set_main_host(message.main_host);
  proto.set_broadcast_port(message.broadcast_port);
  proto.set_reply_port(message.reply_port);
  proto.set_next_step(message.next_step);
  return proto;
}

StartPackage FromProto(const wire::StartPackage& proto) {
  StartPackage message;
  message.member = proto.member();
  message.epoch = proto.epoch();
  message.particle_count = proto.particle_count();
  if (message.particle_count == 0 || message.particle_count > kMaxSlots)
    Fail("start_package.particle_count = " + std::to_string(message.particle_count));
  message.matcher = FromProto(proto.matcher());
  message.grid = FromProto(proto.grid());
  if (proto.main_host().size() > 255) Fail("start_package.main_host too long");
  for (char c : proto.main_host())
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == ':' ||
          c == '[' || c == ']' || c == '_'))
      Fail("start_package.main_host has invalid characters");
  message.main_host = proto.main_host();
  if (proto.broadcast_port() == 0 || proto.broadcast_port() > 65535 || proto.reply_port() == 0 ||
      proto.reply_port() > 65535)
    Fail("start_package: invalid port");
  message.broadcast_port = proto.broadcast_port();
  message.reply_port = proto.reply_port();
  message.next_step = proto.next_step();
  return message;
}

wire::SensorData ToProto(const SensorData& message) {
  wire::SensorData proto;
  proto.set_step(message.step);
  proto.set_match(message.match);
  *proto.mutable_scan() = ToProto(message.scan);
  proto.mutable_slot()->Add(message.slots.begin(), message.slots.end());
  bool noise = false;
  for (const filter::ParticleWork& work : message.work) {
    SetPoses(proto.mutable_pose(), work.predicted);
    noise = noise || HasNoise(work);
  }
  if (noise)
    for (const filter::ParticleWork& work : message.work)
      proto.mutable_noise()->Add(work.noise.begin(), work.noise.end());
  return proto;
}

SensorData FromProto(const wire::SensorData& proto) {
  SensorData message;
  message.step = proto.step();
  message.match = proto.match();
  message.scan = FromProto(proto.scan());
  const std::size_t n = static_cast<std::size_t>(proto.slot_size());
  CheckAtMost(proto.slot(), kMaxSlots, "sensor_data.slot");
  CheckCount(proto.pose(), 3 * n, "sensor_data.pose");
  if (proto.noise_size() != 0) CheckCount(proto.noise(), 3 * n, "sensor_data.noise");
  message.slots.assign(proto.slot().begin(), proto.slot().end());
  message.work.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    message.work[i].predicted = PoseAt(proto.pose(), i);
    if (proto.noise_size() != 0)
      for (std::size_t k = 0; k < 3; ++k) {
        const double z = proto.noise(static_cast<int>(3 * i + k));
        CheckFinite(z, "sensor_data.noise");
        message.work[i].noise[k] = z;
      }
  }
  return message;
}

wire::GoOn ToProto(const GoOn& message) {
  wire::GoOn proto;
  proto.set_next_step(message.next_step);
  return proto;
}

GoOn FromProto(const wire::GoOn& proto) { return {proto.next_step()}; }

wire::IndexMessage ToProto(const IndexMessage& message) {
  wire::IndexMessage proto;
  proto.set_next_step(message.next_step);
  proto.mutable_parents()->Add(message.parents.begin(), message.parents.end());
  proto.mutable_owners()->Add(message.owners.begin(), message.owners.end());
  return proto;
}

IndexMessage FromProto(const wire::IndexMessage& proto) {
  CheckAtMost(proto.owners(), kMaxSlots, "index_message.owners");
  const std::size_t n = static_cast<std::size_t>(proto.owners_size());
  if (proto.parents_size() != 0) CheckCount(proto.parents(), n, "index_message.parents");
  IndexMessage message;
  message.next_step = proto.next_step();
  message.parents.assign(proto.parents().begin(), proto.parents().end());
  for (std::uint32_t parent : message.parents)
    if (parent >= n) Fail("index_message.parents: " + std::to_string(parent) + " is not a slot");
  message.owners.assign(proto.owners().begin(), proto.owners().end());
  for (std::int32_t owner : message.owners)
    if (owner < -1) Fail("index_message.owners: " + std::to_string(owner));
  return message;
}

wire::ResampleMessage ToProto(const ResampleMessage& message) {
  wire::ResampleMessage proto;
  proto.set_next_step(message.next_step);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  proto.mutable_missing()->Add(message.missing.begin(), message.missing.end());
  return proto;
}

ResampleMessage FromProto(const wire::ResampleMessage& proto) {
  CheckAtMost(proto.missing(), kMaxSlots, "resample_message.missing");
  ResampleMessage message;
  message.next_step = proto.next_step();
  message.member = proto.member();
  message.epoch = proto.epoch();
  message.missing.assign(proto.missing().begin(), proto.missing().end());
  return message;
}

wire::Particles ToProto(const Particles& message) {
  wire::Particles proto;
  proto.set_next_step(message.next_step);
  proto.set_transfer(message.transfer);
  proto.mutable_slot()->Add(message.slots.begin(), message.slots.end());
  proto.set_patches(CompressBundle(message.patches));
  return proto;
}

Particles FromProto(const wire::Particles& proto, const DecodeLimits& limits) {
  CheckAtMost(proto.slot(), kMaxSlots, "particles.slot");
  Particles message;
  message.next_step = proto.next_step();
  message.transfer = proto.transfer();
  message.slots.assign(proto.slot().begin(), proto.slot().end());
  message.patches = DecompressBundle(proto.patches(), limits);
  if (message.patches.maps.size() != message.slots.size())
    Fail("particles: " + std::to_string(message.patches.maps.size()) + " patch tables for " +
         std::to_string(message.slots.size()) + " slots");
  return message;
}

wire::ParticlesAck ToProto(const ParticlesAck& message) {
  wire::ParticlesAck proto;
  proto.set_transfer(message.transfer);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  return proto;
}

ParticlesAck FromProto(const wire::ParticlesAck& proto) {
  return {proto.transfer(), proto.member(), proto.epoch()};
}

wire::MissingPatches ToProto(const MissingPatches& message) {
  wire::MissingPatches proto;
  proto.set_request(message.request);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  *proto.mutable_patches() = ToProto(message.patches);
  proto.mutable_need_table()->Add(message.need_table.begin(), message.need_table.end());
  return proto;
}

MissingPatches FromProto(const wire::MissingPatches& proto, const DecodeLimits& limits) {
  MissingPatches message;
  message.request = proto.request();
  message.member = proto.member();
  message.epoch = proto.epoch();
  message.patches = FromProto(proto.patches(), limits);
  CheckAtMost(proto.need_table(), 1024, "missing_patches.need_table");
  message.need_table.assign(proto.need_table().begin(), proto.need_table().end());
  return message;
}

wire::Ping ToProto(const Ping& message) {
  wire::Ping proto;
  proto.set_nonce(message.nonce);
  return proto;
}

Ping FromProto(const wire::Ping& proto) { return {proto.nonce()}; }

wire::Pong ToProto(const Pong& message) {
  wire::Pong proto;
  proto.set_nonce(message.nonce);
  proto.set_instance(message.instance);
  proto.set_threads(message.threads);
  *proto.mutable_load() = ToProto(message.load);
  proto.set_in_session(message.in_session);
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  proto.set_next_step(message.next_step);
  return proto;
}

Pong FromProto(const wire::Pong& proto) {
  Pong message;
  message.nonce = proto.nonce();
  message.instance = proto.instance();
  message.threads = proto.threads();
  message.load = FromProto(proto.load());
  message.in_session = proto.in_session();
  message.member = proto.member();
  message.epoch = proto.epoch();
  message.next_step = proto.next_step();
  return message;
}

wire::Recover ToProto(const Recover& message) {
  wire::Recover proto;
  proto.set_member(message.member);
  proto.set_epoch(message.epoch);
  proto.set_step(message.step);
  return proto;
}

Recover FromProto(const wire::Recover& proto) {
  return {proto.member(), proto.epoch(), proto.step()};
}

wire::Envelope ToProto(const Envelope& envelope) {
  wire::Envelope proto;
  proto.set_protocol_version(envelope.protocol_version);
  proto.set_run_id(envelope.run_id);
  proto.set_sequence(envelope.sequence);
  std::visit(
      [&proto](const auto& body) {
        using T = std::decay_t<decltype(body)>;
        if constexpr (std::is_same_v<T, WorkPackage>)
          *proto.mutable_work_package() = ToProto(body);
        else if constexpr (std::is_same_v<T, WorkReply>)
          *proto.mutable_work_reply() = ToProto(body);
        else if constexpr (std::is_same_v<T, StartPackage>)
          *proto.mutable_start_package() = ToProto(body);
        else if constexpr (std::is_same_v<T, SensorData>)
          *proto.mutable_sensor_data() = ToProto(body);
        else if constexpr (std::is_same_v<T, IndexMessage>)
          *proto.mutable_index_message() = ToProto(body);
        else if constexpr (std::is_same_v<T, ResampleMessage>)
          *proto.mutable_resample_message() = ToProto(body);
        else if constexpr (std::is_same_v<T, Particles>)
          *proto.mutable_particles() = ToProto(body);
        else if constexpr (std::is_same_v<T, GoOn>)
          *proto.mutable_go_on() = ToProto(body);
        else if constexpr (std::is_same_v<T, MissingPatches>)
          *proto.mutable_missing_patches() = ToProto(body);
        else if constexpr (std::is_same_v<T, ParticlesAck>)
          *proto.mutable_particles_ack() = ToProto(body);
        else if constexpr (std::is_same_v<T, Ping>)
          *proto.mutable_ping() = ToProto(body);
        else if constexpr (std::is_same_v<T, Pong>)
          *proto.mutable_pong() = ToProto(body);
        else if constexpr (std::is_same_v<T, Recover>)
          *proto.mutable_recover() = ToProto(body);
        else if constexpr (std::is_same_v<T, EndSession>)
          proto.mutable_end_session();
      },
      envelope.body);
  return proto;
}

Envelope FromProto(const wire::Envelope& proto, const DecodeLimits& limits) {
  if (proto.protocol_version() != kProtocolVersion)
    Fail("protocol version " + std::to_string(proto.protocol_version()) + ", expected " +
         std::to_string(kProtocolVersion));
  Envelope envelope;
  envelope.protocol_version = proto.protocol_version();
  envelope.run_id = proto.run_id();
  envelope.sequence = proto.sequence();
  switch (proto.body_case()) {
    case wire::Envelope::kWorkPackage:
      envelope.body = FromProto(proto.work_package(), limits);
      break;
    case wire::Envelope::kWorkReply:
      envelope.body = FromProto(proto.work_reply(), limits);
      break;
    case wire::Envelope::kStartPackage:
      envelope.body = FromProto(proto.start_package());
      break;
    case wire::Envelope::kSensorData:
      envelope.body = FromProto(proto.sensor_data());
      break;
    case wire::Envelope::kIndexMessage:
      envelope.body = FromProto(proto.index_message());
      break;
    case wire::Envelope::kResampleMessage:
      envelope.body = FromProto(proto.resample_message());
      break;
    case wire::Envelope::kParticles:
      envelope.body = FromProto(proto.particles(), limits);
      break;
    case wire::Envelope::kGoOn:
      envelope.body = FromProto(proto.go_on());
      break;
    case wire::Envelope::kMissingPatches:
      envelope.body = FromProto(proto.missing_patches(), limits);
      break;
    case wire::Envelope::kParticlesAck:
      envelope.body = FromProto(proto.particles_ack());
      break;
    case wire::Envelope::kPing:
      envelope.body = FromProto(proto.ping());
      break;
    case wire::Envelope::kPong:
      envelope.body = FromProto(proto.pong());
      break;
    case wire::Envelope::kRecover:
      envelope.body = FromProto(proto.recover());
      break;
    case wire::Envelope::kEndSession:
      envelope.body = EndSession{};
      break;
    case wire::Envelope::BODY_NOT_SET:
      Fail("envelope without a body");
  }
  return envelope;
}

std::string Encode(const Envelope& envelope) { return ToProto(envelope).SerializeAsString(); }

Envelope DecodeOrThrow(const void* data, std::size_t size, const DecodeLimits& limits) {
  if (size > limits.max_message_bytes)
    Fail("frame of " + std::to_string(size) + " bytes, more than " +
         std::to_string(limits.max_message_bytes));
  if (size == 0) Fail("empty frame");
  wire::Envelope proto;
  // ParseFromArray rejects truncated and malformed input (it never reads past `size`).
  if (!proto.ParseFromArray(data, static_cast<int>(size)))
    Fail("not a wire::Envelope (" + std::to_string(size) + " bytes)");
  return FromProto(proto, limits);
}

namespace {

std::atomic<std::uint64_t> rejected_frames{0};

}  // namespace

std::optional<Envelope> Decode(const void* data, std::size_t size, const DecodeLimits& limits,
                               std::optional<std::uint64_t> expected_run, std::string_view where) {
  try {
    Envelope envelope = DecodeOrThrow(data, size, limits);
    if (expected_run && envelope.run_id != *expected_run) {
      LogRejected(where, "a " + std::string(BodyName(envelope.body)) + " of run " +
                             std::to_string(envelope.run_id) + ", not of this run " +
                             std::to_string(*expected_run));
      return std::nullopt;
    }
    return envelope;
  } catch (const DecodeError& error) {
    LogRejected(where, error.what());
  } catch (const std::exception& error) {  // bad_alloc and the like: still not a crash
    LogRejected(where, std::string("decoder failure: ") + error.what());
  }
  return std::nullopt;
}

void LogRejected(std::string_view where, std::string_view reason) {
  ++rejected_frames;
  // At most 10 lines per second, so that a peer flooding garbage cannot flood the log.
  using Clock = std::chrono::steady_clock;
  static std::mutex mutex;
  static Clock::time_point window_start;
  static int lines_in_window = 0;
  static std::uint64_t suppressed = 0;
  std::lock_guard lock(mutex);
  const Clock::time_point now = Clock::now();
  if (now - window_start > std::chrono::seconds(1)) {
    if (suppressed > 0) spdlog::warn("({} more rejected frames not logged)", suppressed);
    window_start = now;
    lines_in_window = 0;
    suppressed = 0;
  }
  if (++lines_in_window > 10) {
    ++suppressed;
    return;
  }
  spdlog::warn("rejected a frame on {}: {}", where, reason);
}

std::uint64_t RejectedFrames() { return rejected_frames.load(); }

const char* BodyName(const Body& body) {
  static constexpr const char* kNames[] = {"WorkPackage",  "WorkReply",    "StartPackage",
                                           "SensorData",   "IndexMessage", "ResampleMessage",
                                           "Particles",    "GoOn",         "MissingPatches",
                                           "ParticlesAck", "Ping",         "Pong",
                                           "Recover",      "EndSession"};
  static_assert(std::size(kNames) == std::variant_size_v<Body>);
  return kNames[body.index()];
}

}  // namespace dgmap::transport
