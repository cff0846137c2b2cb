// The map bundle a worker receives (a WorkPackage's or a Particles message's `patches`: patch
// tables and the contents of the patches it lacks) on arbitrary bytes, through what the worker
// does with it: DecompressBundle, then AssembleMap for each table from the contents and the patch
// cache, then the Stateless retry that assembles the same table again on top of the first map.
// The first byte chooses the frame: odd, the rest is the zstd frame itself (zstd's header and the
// declared size); even, the rest is a serialised PatchBundle that the target compresses first,
// so that mutations reach the protobuf and the cell codec. A rejection is a DecodeError; a crash,
// a violated property, a hang or a sanitizer report is a bug.

#include <zstd.h>

#include <cstring>
#include <map>
#include <optional>
#include <string>
#include <utility>

#include "fuzz/fuzz_target.h"
#include "transport/codec.h"
#include "transport/patch_sync.h"

namespace {

using dgmap::transport::PatchBundle;
using dgmap::transport::PatchContent;
using dgmap::transport::PatchKey;

std::string Compress(std::string_view raw) {
  std::string frame(ZSTD_compressBound(raw.size()), '\0');
  const std::size_t size = ZSTD_compress(frame.data(), frame.size(), raw.data(), raw.size(), 1);
  FUZZ_CHECK(!ZSTD_isError(size));
  frame.resize(size);
  return frame;
}

bool SameContent(const PatchContent& a, const PatchContent& b) {
  if (!(a.key == b.key) || a.relative != b.relative || a.cells.size() != b.cells.size())
    return false;
  for (std::size_t i = 0; i < a.cells.size(); ++i)
    if (a.cells[i].index != b.cells[i].index ||
        std::memcmp(&a.cells[i].cell, &b.cells[i].cell, sizeof(a.cells[i].cell)) != 0)
      return false;
  return true;
}

// What DecompressBundle promises of what it returns, and that encoding it gives it back.
void CheckDecoded(const PatchBundle& bundle, const dgmap::transport::DecodeLimits& limits) {
  for (const auto& table : bundle.maps) FUZZ_CHECK(table.size() <= limits.max_map_patches);
  for (const PatchContent& content : bundle.contents) {
    int previous = -1;
    for (const auto& change : content.cells) {
      FUZZ_CHECK(change.index < dgmap::grid::kPatchSize * dgmap::grid::kPatchSize);
      FUZZ_CHECK(static_cast<int>(change.index) > previous);
      previous = change.index;
    }
  }
  const PatchBundle again =
      dgmap::transport::DecompressBundle(dgmap::transport::CompressBundle(bundle), limits);
  FUZZ_CHECK(again.maps == bundle.maps);
  FUZZ_CHECK(again.contents.size() == bundle.contents.size());
  for (std::size_t i = 0; i < bundle.contents.size(); ++i)
    FUZZ_CHECK(SameContent(again.contents[i], bundle.contents[i]));
}

// The map assembled from `table`: it names only what the table names, at most one patch per
// position, the table's last name at each position when nothing was missing, and its grid holds
// the very patches it names (unless the grid refused one beyond its table limit).
void CheckAssembled(const dgmap::transport::KeyedMap& map, const std::vector<PatchKey>& table,
                    const std::vector<PatchKey>& missing) {
  const dgmap::transport::KeySet named(table.begin(), table.end());
  std::map<std::pair<int, int>, PatchKey> last;
  for (const PatchKey& key : table) last.insert_or_assign({key.px, key.py}, key);
  FUZZ_CHECK(map.patch_count() <= last.size());
  for (const PatchKey& key : missing) FUZZ_CHECK(named.contains(key));
  for (const PatchKey& key : map.Table()) {
    FUZZ_CHECK(named.contains(key));
    const auto* patch = map.Find(key.px, key.py);
    FUZZ_CHECK(patch != nullptr && *patch != nullptr);
    if (map.grid().dropped_writes() == 0)
      FUZZ_CHECK(map.grid().FindPatch(key.px, key.py) == patch->get());
  }
  if (missing.empty())
    for (const auto& [position, key] : last) {
      const PatchKey* held = map.KeyAt(position.first, position.second);
      FUZZ_CHECK(held != nullptr && *held == key);
    }
}

}  // namespace

DGMAP_FUZZ_TARGET(map_bundle) {
  if (size == 0) return 0;
  namespace transport = dgmap::transport;
  transport::DecodeLimits limits;  // the worker's, but a smaller inflation limit: cheap inputs
  limits.max_inflated_bytes = std::size_t{4} << 20;
  const std::string_view rest(reinterpret_cast<const char*>(data) + 1, size - 1);
  const std::string frame = (data[0] & 1) != 0 ? std::string(rest) : Compress(rest);
  PatchBundle bundle;
  try {
    bundle = transport::DecompressBundle(frame, limits);
  } catch (const transport::DecodeError&) {
    return 0;  // the documented rejection
  }
  CheckDecoded(bundle, limits);

  constexpr std::size_t kCacheBytes = std::size_t{64} << 10;
  transport::PatchCache cache(kCacheBytes);
  const transport::ContentIndex contents = transport::IndexContents(bundle.contents);
  const dgmap::grid::GridOptions grid;
  std::optional<transport::KeyedMap> last;
  for (const std::vector<PatchKey>& table : bundle.maps) {
    std::vector<PatchKey> missing;
    transport::KeyedMap map = transport::AssembleMap(grid, table, contents, cache, 1, missing);
    CheckAssembled(map, table, missing);
    // The Stateless worker's next package for this slot starts from the map it assembled.
    std::vector<PatchKey> missing_again;
    last = transport::AssembleMap(grid, table, contents, cache, 1, missing_again, std::move(map));
    CheckAssembled(*last, table, missing_again);
    FUZZ_CHECK(cache.kept() * sizeof(dgmap::grid::Patch) <= kCacheBytes);
  }
  // The main robot's side of a WorkReply: relative contents change the patch it has there.
  for (const PatchContent& content : bundle.contents) {
    const auto* base = last ? last->Find(content.key.px, content.key.py) : nullptr;
    const auto patch = transport::ApplyContent(base ? base->get() : nullptr, content);
    for (const auto& change : content.cells)
      FUZZ_CHECK(std::memcmp(&patch->cells[change.index], &change.cell, sizeof(change.cell)) == 0);
  }
  last.reset();
  cache.Drop(1);
  FUZZ_CHECK(cache.kept() == 0 && cache.names() == 0);
  return 0;
}
