/// libFuzzer target: the Assimp scene reader (hyperskin::io::parse_assimp_scene: Assimp's parser, then our
/// evaluation of bones, morph weights and node animation). Byte 0 picks the format Assimp is told (FBX, Collada,
/// DirectX); the rest is the file.
#include <hyperskin/io/scene.h>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  if (size == 0) return 0;
  static const char* const kHints[] = {"fbx", "dae", "x"};
  const char* hint = kHints[data[0] % 3];
  fuzz::expect_only_hyperskin_errors([&] {
    const Animation a = io::parse_assimp_scene(fuzz::as_text(data + 1, size - 1), hint, std::string("fuzz.") + hint);
    fuzz::check_animation(a);
  });
  return 0;
}
