#include "transport/codec.h"

#include <zstd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <memory>
#include <optional>

namespace dgmap::transport {
namespace {

// PatchContent carries grid::Cell field by field: a change of Cell must be mirrored in the cell
// codec below and in wire.proto (and the protocol version bumped).
static_assert(sizeof(grid::Cell) == 8 &&
                  std::is_same_v<decltype(grid::Cell::offset_x), std::uint16_t> &&
                  std::is_same_v<decltype(grid::Cell::hits), std::uint16_t>,
              "grid::Cell changed: update EncodeCells/DecodeCells and wire.proto");

// zstd's fastest level: patches are mostly zero cells, which level 1 already squeezes, and the
// main robot's CPU is the scarce one.
constexpr int kCompressionLevel = 1;
constexpr std::int32_t kMaxPatchCoordinate = 1 << 24;
constexpr int kPatchCells = grid::kPatchSize * grid::kPatchSize;

[[noreturn]] void Fail(const std::string& what) { throw DecodeError(what); }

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

// The cells of a patch, 10 bytes each, little-endian: the index, then Cell's four fields. The one
// place that knows the cell layout on the wire.
std::string EncodeCells(const std::vector<CellChange>& cells) {
  std::string bytes(cells.size() * 10, '\0');
  char* out = bytes.data();
  for (const CellChange& change : cells)
    for (std::uint16_t value : {change.index, change.cell.offset_x, change.cell.offset_y,
                                change.cell.hits, change.cell.visits}) {
      *out++ = static_cast<char>(value & 0xff);
      *out++ = static_cast<char>(value >> 8);
    }
  return bytes;
}

std::vector<CellChange> DecodeCells(const std::string& bytes) {
  if (bytes.size() % 10 != 0 || bytes.size() / 10 > kPatchCells)
    Fail("patch.cells: " + std::to_string(bytes.size()) + " bytes, not whole cells of one patch");
  std::vector<CellChange> cells(bytes.size() / 10);
  const auto* in = reinterpret_cast<const unsigned char*>(bytes.data());
  auto next = [&in] {
    const auto value = static_cast<std::uint16_t>(in[0] | (in[1] << 8));
    in += 2;
    return value;
  };
  int previous = -1;
  for (CellChange& change : cells) {
    change.index = next();
    if (change.index >= kPatchCells || change.index <= previous)
      Fail("patch.cells: cell index " + std::to_string(change.index) + " out of order or range");
    previous = change.index;
    change.cell = {next(), next(), next(), next()};
  }
  return cells;
}

void CheckPatchCoordinates(std::int64_t px, std::int64_t py) {
  if (std::abs(px) > kMaxPatchCoordinate || std::abs(py) > kMaxPatchCoordinate)
    Fail("patch coordinates (" + std::to_string(px) + ", " + std::to_string(py) + ") out of range");
}

wire::PatchContent ToProto(const PatchContent& content) {
  wire::PatchContent proto;
  proto.set_px(content.key.px);
  proto.set_py(content.key.py);
  proto.set_sequence(content.key.sequence);
  proto.set_slot(content.key.slot);
  proto.set_relative(content.relative);
  proto.set_cells(EncodeCells(content.cells));
  return proto;
}

PatchContent FromProto(const wire::PatchContent& proto) {
  CheckPatchCoordinates(proto.px(), proto.py());
  return {{proto.sequence(), proto.slot(), proto.px(), proto.py()},
          proto.relative(),
          DecodeCells(proto.cells())};
}

// A pose as steps of its coordinates' bits from another pose (WorkReply.pose_step).
using PoseStep = std::array<std::int64_t, 3>;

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

geometry::Pose2 PoseAt(const Column& poses, int i) {
  return {poses[3 * i], poses[3 * i + 1], poses[3 * i + 2]};
}

}  // namespace

std::size_t PatchKeyHash::operator()(const PatchKey& key) const {
  std::uint64_t h = key.sequence * 0x9e3779b97f4a7c15ULL;
  h ^= (static_cast<std::uint64_t>(key.slot) << 1) + 0x632be59bd9b4e019ULL + (h << 6) + (h >> 2);
  h ^= (static_cast<std::uint64_t>(static_cast<std::uint32_t>(key.px)) << 32 |
        static_cast<std::uint32_t>(key.py)) +
       0x85ebca6b + (h << 6) + (h >> 2);
  return static_cast<std::size_t>(h ^ (h >> 29));
}

void SetOptions(wire::MatcherOptions& m, wire::GridOptions& g, const matching::MatcherOptions& o,
                const grid::GridOptions& grid) {
  m.set_max_range(o.maxRange);
  m.set_max_urange(o.maxUrange);
  m.set_sigma(o.sigma);
  m.set_kernel_size(o.kernelSize);
  m.set_lstep(o.lstep);
  m.set_astep(o.astep);
  m.set_iterations(o.iterations);
  m.set_lsigma(o.lsigma);
  m.set_lskip(o.lskip);
  m.set_minimum_score(o.minimumScore);
  m.set_free_cell_check(o.freeCellCheck);
  m.set_improved_proposal(o.improved_proposal);
  m.set_llsamplerange(o.llsamplerange);
  m.set_llsamplestep(o.llsamplestep);
  m.set_lasamplerange(o.lasamplerange);
  m.set_lasamplestep(o.lasamplestep);
  g.set_delta(grid.delta);
  g.set_xmin(grid.xmin);
  g.set_ymin(grid.ymin);
  g.set_xmax(grid.xmax);
  g.set_ymax(grid.ymax);
}

matching::MatcherOptions FromProto(const wire::MatcherOptions& p) {
  return {p.max_range(),     p.max_urange(),    p.sigma(),           p.kernel_size(),
          p.lstep(),         p.astep(),         p.iterations(),      p.lsigma(),
          p.lskip(),         p.minimum_score(), p.free_cell_check(), p.improved_proposal(),
          p.llsamplerange(), p.llsamplestep(),  p.lasamplerange(),   p.lasamplestep()};
}

grid::GridOptions FromProto(const wire::GridOptions& p) {
  return {p.delta(), p.xmin(), p.ymin(), p.xmax(), p.ymax()};
}

wire::LaserScan ToProto(const geometry::LaserScan& scan) {
  wire::LaserScan proto;
  proto.set_stamp(scan.stamp);
  proto.set_angle_min(scan.angle_min);
  proto.set_angle_increment(scan.angle_increment);
  proto.set_range_min(scan.range_min);
  proto.set_range_max(scan.range_max);
  proto.mutable_mount()->set_x(scan.mount.x);
  proto.mutable_mount()->set_y(scan.mount.y);
  proto.mutable_mount()->set_theta(scan.mount.theta);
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
  geometry::LaserScan scan;
  scan.stamp = proto.stamp();
  scan.angle_min = proto.angle_min();
  scan.angle_increment = proto.angle_increment();
  scan.range_min = proto.range_min();
  scan.range_max = proto.range_max();
  scan.mount = {proto.mount().x(), proto.mount().y(), proto.mount().theta()};
  if (proto.range_divisor() == 0) {
    scan.ranges.assign(proto.ranges().begin(), proto.ranges().end());  // NaN and inf: "invalid"
    return scan;
  }
  scan.ranges.reserve(static_cast<std::size_t>(proto.range_codes_size()));
  int exception = 0;
  for (std::uint32_t code : proto.range_codes())
    scan.ranges.push_back(code == 0 ? proto.ranges(exception++)
                                    : DecodeRange(code, proto.range_divisor()));
  return scan;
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
  return {proto.origin_x(), proto.origin_y(), static_cast<int>(proto.width()),
          static_cast<int>(proto.height())};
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

std::vector<PatchKey> FromProto(const wire::PatchTable& proto) {
  std::vector<PatchKey> table(static_cast<std::size_t>(proto.px_size()));
  for (int i = 0; i < proto.px_size(); ++i)
    table[static_cast<std::size_t>(i)] = {proto.sequence(i), proto.slot(i), proto.px(i),
                                          proto.py(i)};
  return table;
}

std::size_t CheckTable(const wire::PatchTable& proto, const DecodeLimits& limits) {
  const int n = proto.px_size();
  if (static_cast<std::size_t>(n) > limits.max_map_patches || proto.py_size() != n ||
      proto.sequence_size() != n || proto.slot_size() != n)
    Fail("patch_table: columns of " + std::to_string(n) + ", " + std::to_string(proto.py_size()) +
         ", " + std::to_string(proto.sequence_size()) + ", " + std::to_string(proto.slot_size()) +
         " entries");
  std::int64_t min_x = 0, max_x = 0, min_y = 0, max_y = 0;
  for (int i = 0; i < n; ++i) {
    CheckPatchCoordinates(proto.px(i), proto.py(i));
    min_x = i == 0 ? proto.px(i) : std::min<std::int64_t>(min_x, proto.px(i));
    max_x = i == 0 ? proto.px(i) : std::max<std::int64_t>(max_x, proto.px(i));
    min_y = i == 0 ? proto.py(i) : std::min<std::int64_t>(min_y, proto.py(i));
    max_y = i == 0 ? proto.py(i) : std::max<std::int64_t>(max_y, proto.py(i));
  }
  // The receiver allocates a table covering the bounding box: keep that bounded too.
  const double area =
      n > 0 ? static_cast<double>(max_x - min_x + 1) * static_cast<double>(max_y - min_y + 1) : 0.0;
  if (area > static_cast<double>(limits.max_map_patches))
    Fail("patch_table: bounding box too large");
  return static_cast<std::size_t>(area);
}

void AddWork(std::span<const filter::ParticleWork> work, Column* poses, Column* noise) {
  bool any_noise = false;
  poses->Reserve(static_cast<int>(3 * work.size()));
  for (const filter::ParticleWork& w : work) {
    poses->Add(w.predicted.x);
    poses->Add(w.predicted.y);
    poses->Add(w.predicted.theta);
    any_noise = any_noise || w.noise != matching::ProposalNoise{};
  }
  // Noise is all zeros unless the improved proposal is on; zeros are not sent.
  if (any_noise)
    for (const filter::ParticleWork& w : work) noise->Add(w.noise.begin(), w.noise.end());
}

std::vector<filter::ParticleWork> WorkOf(const Column& poses, const Column& noise) {
  std::vector<filter::ParticleWork> work(static_cast<std::size_t>(poses.size() / 3));
  for (int i = 0; i < static_cast<int>(work.size()); ++i) {
    work[static_cast<std::size_t>(i)].predicted = PoseAt(poses, i);
    if (!noise.empty())
      for (int k = 0; k < 3; ++k) work[static_cast<std::size_t>(i)].noise[k] = noise[3 * i + k];
  }
  return work;
}

void AddResult(wire::WorkReply& reply, std::uint32_t slot, const matching::MatchResult& result,
               const geometry::Pose2* from) {
  reply.add_slot(slot);
  if (from != nullptr) {
    const PoseStep step = StepBetween(*from, result.pose);
    reply.mutable_pose_step()->Add(step.begin(), step.end());
  } else {
    for (double value : {result.pose.x, result.pose.y, result.pose.theta}) reply.add_pose(value);
  }
  reply.add_log_likelihood(result.log_likelihood);
  reply.add_score(result.score);
  reply.add_matched_beams(result.matched_beams);
  reply.add_evaluations(result.evaluations);
}

matching::MatchResult ResultAt(const wire::WorkReply& reply, int i,
                               const geometry::Pose2& predicted) {
  matching::MatchResult result;
  if (reply.pose_step_size() != 0) {
    result.pose = ApplyStep(predicted, {reply.pose_step(3 * i), reply.pose_step(3 * i + 1),
                                        reply.pose_step(3 * i + 2)});
  } else {
    result.pose = PoseAt(reply.pose(), i);
  }
  result.log_likelihood = reply.log_likelihood(i);
  result.score = reply.score(i);
  result.matched_beams = reply.matched_beams(i);
  result.evaluations = reply.evaluations(i);
  return result;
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
  // ZSTD_compress always records the size; a frame without it is not ours.
  if (declared == ZSTD_CONTENTSIZE_ERROR || declared == ZSTD_CONTENTSIZE_UNKNOWN)
    Fail("patches: not a zstd frame with a content size");
  if (declared > limits.max_inflated_bytes)
    Fail("patches: inflates to " + std::to_string(declared) + " bytes, more than the limit");
  std::string raw(static_cast<std::size_t>(declared), '\0');
  thread_local const std::unique_ptr<ZSTD_DCtx, decltype(&ZSTD_freeDCtx)> context(ZSTD_createDCtx(),
                                                                                  ZSTD_freeDCtx);
  const std::size_t size =
      ZSTD_decompressDCtx(context.get(), raw.data(), raw.size(), bytes.data(), bytes.size());
  if (ZSTD_isError(size) || size != declared) Fail("patches: a damaged or truncated zstd frame");
  wire::PatchBundle proto;
  if (!proto.ParseFromArray(raw.data(), static_cast<int>(raw.size())))
    Fail("patches: not a PatchBundle");
  // What the tables and the contents make the receiver allocate, before it does.
  std::size_t area = 0, entries = 0;
  for (const wire::PatchTable& table : proto.maps()) {
    area += CheckTable(table, limits);
    entries += static_cast<std::size_t>(table.px_size());
  }
  if (std::max(area, entries) > limits.max_bundle_patches)
    Fail("patches: tables of " + std::to_string(std::max(area, entries)) +
         " patches in all, more than the limit");
  if (static_cast<std::size_t>(proto.contents_size()) > limits.max_bundle_contents)
    Fail("patches: " + std::to_string(proto.contents_size()) +
         " patch contents, more than the limit");
  bundle.maps.reserve(static_cast<std::size_t>(proto.maps_size()));
  for (const wire::PatchTable& table : proto.maps()) bundle.maps.push_back(FromProto(table));
  bundle.contents.reserve(static_cast<std::size_t>(proto.contents_size()));
  for (const wire::PatchContent& content : proto.contents())
    bundle.contents.push_back(FromProto(content));
  return bundle;
}

}  // namespace dgmap::transport
