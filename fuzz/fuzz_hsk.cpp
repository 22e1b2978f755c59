/// libFuzzer target: the .hsk decoder (hyperskin::io::parse_hsk) on arbitrary bytes, with a 16 MB cap on what a file
/// may decompress to. Whatever it accepts must decode to finite weights whose rows sum to one, and encode again to a
/// file that decodes to the same integers.
#include <hyperskin/io/hsk.h>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  fuzz::expect_only_hyperskin_errors([&] {
    const io::HskFile f = io::parse_hsk(fuzz::as_text(data, size), "fuzz.hsk", std::size_t(16) << 20);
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
