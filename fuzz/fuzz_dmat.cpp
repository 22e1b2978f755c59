/// libFuzzer target: hyperskin::io::parse_dmat and parse_tmat (the parsers behind read_dmat and read_tmat), both on
/// the same arbitrary bytes.
#include <hyperskin/io/dmat.h>

#include <climits>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  const std::string_view text = fuzz::as_text(data, size);
  fuzz::expect_only_hyperskin_errors([&] {
    const Eigen::MatrixXd matrix = io::parse_dmat(text, "fuzz.dmat");
    fuzz::require(matrix.rows() <= INT_MAX && matrix.cols() <= INT_MAX, "DMAT dimension above INT_MAX");
    // (allFinite on an empty matrix still walks its columns, up to 2^31 of them.)
    fuzz::require(matrix.size() == 0 || matrix.allFinite(), "non-finite DMAT entry");
    // Each number takes at least one digit and one separator (the last one perhaps none).
    fuzz::require(static_cast<std::size_t>(matrix.size()) <= size / 2 + 1, "more DMAT entries than the file holds");
  });
  fuzz::expect_only_hyperskin_errors([&] {
    const std::vector<Eigen::Matrix<double, 3, 4>> transforms = io::parse_tmat(text, "fuzz.Tmat");
    fuzz::require(!transforms.empty(), "no transforms but no error");
    for (const auto& t : transforms) fuzz::require(t.allFinite(), "non-finite Tmat entry");
  });
  return 0;
}
