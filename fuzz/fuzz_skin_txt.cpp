/// libFuzzer target: hyperskin::io::parse_skin_txt (the parser behind read_skin_txt) on arbitrary bytes.
#include <hyperskin/io/skin_txt.h>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  fuzz::expect_only_hyperskin_errors([&] {
    const Rig rig = io::parse_skin_txt(fuzz::as_text(data, size), "fuzz_skin.txt");
    // H >= 1 handles, 12P by H transforms, N by H weights, all finite (the parser does not check that weights sum
    // to 1: files from other tools need not).
    fuzz::require(rig.weights.cols() >= 1, "no handles but no error");
    fuzz::require(rig.transforms.cols() == rig.weights.cols(), "transforms and weights disagree on H");
    fuzz::require(rig.transforms.rows() % 12 == 0, "transforms are not 12P rows");
    fuzz::require(rig.weights.allFinite() && rig.transforms.allFinite(), "non-finite rig entries");
  });
  return 0;
}
