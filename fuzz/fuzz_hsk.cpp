/// libFuzzer target: the .hsk decoder (hyperskin::io::parse_hsk) on arbitrary bytes, with a 16 MB cap on what a file
/// may decompress to. Whatever it accepts must decode to finite weights whose rows sum to one, and encode again to a
/// file that decodes to the same integers. When the first byte is even, the checksum at the end is made to match
/// first, so that mutations reach the sections' decoding instead of stopping at the checksum.
#include <hyperskin/io/hsk.h>
#include <zlib.h>

#include <string>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  std::string bytes(fuzz::as_text(data, size));
  if (size > 8 && (data[0] & 1) == 0) {
    // The magic's first byte is 0x89 (odd): an even one stands for it, and the checksum is fixed.
    bytes[0] = '\x89';
    const uint32_t crc = static_cast<uint32_t>(
        crc32(0L, reinterpret_cast<const Bytef*>(bytes.data()), static_cast<uInt>(bytes.size() - 4)));
    for (int k = 0; k < 4; ++k) bytes[bytes.size() - 4 + k] = static_cast<char>((crc >> (8 * k)) & 0xff);
  }
  fuzz::expect_only_hyperskin_errors([&] {
    const io::HskFile f = io::parse_hsk(bytes, "fuzz.hsk", std::size_t(16) << 20);
    const Rig rig = f.rig();
    fuzz::require(rig.weights.allFinite() && rig.transforms.allFinite(), "non-finite decoded rig");
    fuzz::require((rig.weights.rowwise().sum().array() - 1).abs().maxCoeff() < 1e-6, "weights that do not sum to 1");
    const io::HskFile again = io::parse_hsk(io::encode_hsk(f, 1), "again.hsk", std::size_t(16) << 20);
    fuzz::require(again.weights.values == f.weights.values && again.transforms.values == f.transforms.values &&
                      again.pose_names == f.pose_names,
                  "encoding again changed the file");
  });
  return 0;
}
