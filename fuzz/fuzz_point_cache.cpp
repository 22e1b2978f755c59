/// libFuzzer target: the point-cache parsers (hyperskin::io::parse_pc2, parse_mdd). Byte 0 picks the format (even:
/// PC2, odd: MDD); the rest is the file.
#include <hyperskin/io/point_cache.h>

#include <cmath>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  if (size == 0) return 0;
  const std::string_view bytes = fuzz::as_text(data + 1, size - 1);
  fuzz::expect_only_hyperskin_errors([&] {
    const io::PointCache cache = data[0] % 2 ? io::parse_mdd(bytes, "fuzz.mdd") : io::parse_pc2(bytes, "fuzz.pc2");
    // What the readers promise: 3P by N finite positions, exactly the bytes the header promised, one frame or time
    // per pose, increasing times.
    const std::size_t P = static_cast<std::size_t>(cache.poses.rows() / 3), N = static_cast<std::size_t>(cache.poses.cols());
    fuzz::require(P > 0 && N > 0 && cache.poses.rows() % 3 == 0, "empty or ragged poses");
    fuzz::require(cache.poses.allFinite(), "non-finite position");
    fuzz::require(P * N * 12 <= bytes.size(), "more positions than the file has bytes");
    fuzz::require(cache.frames.size() == P || cache.times.size() == P, "not one frame or time per pose");
    for (std::size_t k = 1; k < cache.times.size(); ++k) fuzz::require(cache.times[k] >= cache.times[k - 1], "times decrease");
  });
  return 0;
}
