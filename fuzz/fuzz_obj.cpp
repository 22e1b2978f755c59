/// libFuzzer target: hyperskin::io::parse_obj (the parser behind read_obj) on arbitrary bytes.
#include <hyperskin/io/obj.h>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  fuzz::expect_only_hyperskin_errors([&] {
    const io::ObjMesh mesh = io::parse_obj(fuzz::as_text(data, size), "fuzz.obj");
    // What read_obj promises when it returns: at least one vertex, finite n by 3 positions, f by 3 faces whose
    // 0-based indices are in range.
    fuzz::require(mesh.vertices.rows() > 0 && mesh.vertices.cols() == 3, "vertices are not n by 3 with n > 0");
    fuzz::require(mesh.vertices.allFinite(), "non-finite vertex coordinates");
    fuzz::require(mesh.faces.rows() == 0 || mesh.faces.cols() == 3, "faces are not f by 3");
    if (mesh.faces.size() > 0) {
      fuzz::require(mesh.faces.minCoeff() >= 0, "negative face index");
      fuzz::require(mesh.faces.maxCoeff() < mesh.vertices.rows(), "face index past the last vertex");
    }
  });
  return 0;
}
