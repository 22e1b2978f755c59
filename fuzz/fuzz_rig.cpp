/// libFuzzer target: the rig directory's reader (hyperskin::io::rig_from_arrays, read_rig's core) on two or three
/// .npy files cut from the input: bytes 0-1 give the length of the weights file (little-endian), then that many
/// bytes are weights.npy, bytes 2-3 of the rest the length of transforms.npy, and what follows it (if anything) is
/// rest.npy.
#include <hyperskin/io/npy.h>
#include <hyperskin/io/rig.h>

#include "fuzz_util.h"

namespace {

/// The next length-prefixed piece of the input (the rest of it if the length runs past the end).
std::string_view take(std::string_view& in) {
  if (in.size() < 2) {
    const std::string_view all = in;
    in = {};
    return all;
  }
  const std::size_t length = static_cast<unsigned char>(in[0]) | static_cast<unsigned char>(in[1]) << 8;
  in.remove_prefix(2);
  const std::string_view piece = in.substr(0, length);
  in.remove_prefix(piece.size());
  return piece;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  std::string_view in = fuzz::as_text(data, size);
  const std::string_view w = take(in), t = take(in);
  fuzz::expect_only_hyperskin_errors([&] {
    const io::NpyArray weights = io::parse_npy(w, "weights.npy"), transforms = io::parse_npy(t, "transforms.npy");
    io::NpyArray rest;
    if (!in.empty()) rest = io::parse_npy(in, "rest.npy");
    const Rig rig = io::rig_from_arrays(weights, transforms, in.empty() ? nullptr : &rest, "fuzz");
    // What read_rig promises: N by H weights and 12P by H transforms that match the files, all finite.
    fuzz::require(rig.weights.rows() == weights.shape[0] && rig.weights.cols() == weights.shape[1],
                  "weights are not the file's N by H");
    fuzz::require(rig.transforms.rows() == 12 * transforms.shape[0] && rig.transforms.cols() == rig.weights.cols(),
                  "transforms are not 12P by H");
    fuzz::require(rig.weights.allFinite() && rig.transforms.allFinite() && rig.rest.allFinite(), "non-finite rig");
    fuzz::require(rig.rest.size() == 0 || (rig.rest.rows() == rig.weights.rows() && rig.rest.cols() == 3),
                  "rest positions are not N by 3");
  });
  return 0;
}
