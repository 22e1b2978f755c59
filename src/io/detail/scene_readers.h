#pragma once
/// @file scene_readers.h
/// The two scene readers behind io/scene.h, for scene.cpp to dispatch to.

#include <hyperskin/io/scene.h>

namespace hyperskin::io::detail {

/// glTF 2.0 through tinygltf (gltf_reader.cpp). rest_only: just the rest pose (no animation needed; P = 0).
Animation read_gltf_scene(const std::string& path, const SceneOptions& options, bool rest_only,
                          std::vector<std::string>* warnings);

/// Every other format Assimp opens (assimp_reader.cpp).
Animation read_assimp_scene(const std::string& path, const SceneOptions& options, bool rest_only,
                            std::vector<std::string>* warnings);

/// Whether Assimp reads files with this extension (e.g. ".fbx").
bool assimp_reads(const std::string& extension);

}  // namespace hyperskin::io::detail
