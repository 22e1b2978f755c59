/// libFuzzer target: the glTF scene reader (hyperskin::io::parse_gltf_scene: tinygltf's parser, then our evaluation of
/// skins, morph targets and node animation) on arbitrary bytes, .glb or JSON .gltf with embedded buffers.
#include <hyperskin/io/scene.h>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  fuzz::expect_only_hyperskin_errors([&] {
    const Animation a = io::parse_gltf_scene(fuzz::as_text(data, size), "fuzz.glb");
    fuzz::check_animation(a);
  });
  return 0;
}
