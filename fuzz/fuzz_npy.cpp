/// libFuzzer target: hyperskin::io::parse_npy (the parser behind read_npy) on arbitrary bytes.
#include <hyperskin/io/npy.h>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  fuzz::expect_only_hyperskin_errors([&] {
    const io::NpyArray array = io::parse_npy(fuzz::as_text(data, size), "fuzz.npy");
    // The data holds exactly product(shape) values (0 if any dimension is 0), and never more values than the input
    // had bytes: a header must not make the reader allocate what the file cannot back.
    bool has_zero = false;
    for (const std::int64_t dim : array.shape) {
      fuzz::require(dim >= 0, "negative dimension");
      has_zero = has_zero || dim == 0;
    }
    std::size_t count = 1;
    if (has_zero) {
      count = 0;
    } else {
      for (const std::int64_t dim : array.shape) {
        fuzz::require(static_cast<std::size_t>(dim) <= size / count, "shape holds more values than the file has bytes");
        count *= static_cast<std::size_t>(dim);
      }
    }
    fuzz::require(array.data.size() == count, "data size differs from the product of the shape");
  });
  return 0;
}
