#pragma once
/// @file scene.h
/// Animations in scene files: glTF 2.0 (.gltf, .glb) through tinygltf, and FBX, Collada (.dae), DirectX (.x) and the
/// other formats that Assimp opens, through Assimp. The poses are the scene's meshes evaluated at sampled times, with
/// everything that moves them applied:
///   - skinning (skeletal animation: each vertex Σ_k w_k · G_{joint k}(t) · B_k⁻¹ · v),
///   - morph targets / blend shapes (v + Σ_m weight_m(t) · Δ_m),
///   - node animation (the mesh's own node moving, with its parents).
/// Every mesh of the scene (or those named by SceneOptions::meshes) is merged into one Animation, in world
/// coordinates, with each mesh's name and vertex range recorded (Animation::mesh_names, mesh_offsets). The rest pose
/// is the scene without its animation: the bind pose of skinned meshes, the default node transforms and morph
/// weights of the others.

#include <hyperskin/types.h>

#include <string>
#include <vector>

namespace hyperskin::io {

/// Which part of a scene becomes the animation.
struct SceneOptions {
  /// The animation ("take", "action", "clip") to sample, by name or 0-based index. Empty: the scene's only one; with
  /// several, an error that lists them.
  std::string take;
  /// Which frames: "A:B" or "A:B:STEP", frame numbers at frames_per_second (frame f is at time f / fps), B included.
  /// Empty: every keyframe time of the animation.
  std::string frames;
  /// Samples per second. 0: the animation's own keyframe times (and its frame rate, when they are evenly spaced).
  /// Otherwise the animation is sampled at this rate over its whole length (or over `frames`).
  double frames_per_second = 0;
  /// The meshes to read, by node or mesh name. Empty: all.
  std::vector<std::string> meshes;
};

/// Whether read_scene takes this file (by its extension: .gltf, .glb, .fbx, .dae, .x, .3ds, .blend, .ms3d, .md5mesh,
/// ... every format Assimp was built with).
bool is_scene_file(const std::string& path);

/// Reads the animation of a scene file (see the file comment).
/// @param[out] warnings  optional; gets a line for each thing that was skipped (points or lines instead of
///                       triangles, meshes without positions, ...)
/// @throws Error(Io) if unreadable; Error(InvalidInput) naming the file for a file that the reader rejects, a scene
///         without animation ("not a one-pose fit": use an OBJ), without meshes, several animations and no take chosen
///         (listing them), a take, mesh or frame range that is not there, or non-finite positions.
Animation read_scene(const std::string& path, const SceneOptions& options = {},
                     std::vector<std::string>* warnings = nullptr);

/// The rest pose alone, for a scene file that gives another input its rest pose and faces (the CLI's --rest): the
/// scene without its animation (none is needed), as an Animation with 0 poses.
/// @throws as read_scene does, but for the animation.
Animation read_scene_rest(const std::string& path, const SceneOptions& options = {},
                          std::vector<std::string>* warnings = nullptr);

/// The same for a glTF file held in memory (.glb or JSON .gltf with its buffers embedded as data URIs), for the fuzz
/// target; `name` starts every message.
Animation parse_gltf_scene(std::string_view bytes, const std::string& name, const SceneOptions& options = {},
                           std::vector<std::string>* warnings = nullptr);

/// The same for any format Assimp reads, held in memory (`hint` is the file extension, e.g. "fbx"), for the fuzz
/// target.
Animation parse_assimp_scene(std::string_view bytes, const std::string& hint, const std::string& name,
                             const SceneOptions& options = {}, std::vector<std::string>* warnings = nullptr);

}  // namespace hyperskin::io
