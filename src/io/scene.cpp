// Scene files (io/scene.h): which reader takes which file.
#include <hyperskin/io/scene.h>

#include <algorithm>
#include <cctype>
#include <filesystem>

#include "detail/scene_readers.h"
#include "detail/text_file.h"

namespace hyperskin::io {
namespace {

bool is_gltf(const std::string& path) {
  const std::string ext = detail::extension_of(path);
  return ext == ".gltf" || ext == ".glb";
}

}  // namespace

bool is_scene_file(const std::string& path) {
  const std::string ext = detail::extension_of(path);
  if (ext.empty() || ext == ".obj" || ext == ".npy" || ext == ".pc2" || ext == ".mdd") return false;
  return is_gltf(path) || detail::assimp_reads(ext);
}

Animation read_scene(const std::string& path, const SceneOptions& options, std::vector<std::string>* warnings) {
  return is_gltf(path) ? detail::read_gltf_scene(path, options, false, warnings)
                       : detail::read_assimp_scene(path, options, false, warnings);
}

Animation read_scene_rest(const std::string& path, const SceneOptions& options, std::vector<std::string>* warnings) {
  return is_gltf(path) ? detail::read_gltf_scene(path, options, true, warnings)
                       : detail::read_assimp_scene(path, options, true, warnings);
}

}  // namespace hyperskin::io
