#pragma once
/// @file animation.h
/// An animation from whatever the user has, chosen by the inputs' extensions:
/// | inputs                          | read by        | rest pose and faces                                          |
/// |---------------------------------|----------------|--------------------------------------------------------------|
/// | `.obj` files and directories    | io/obj.h       | `rest` (an OBJ), else the first pose                          |
/// | one scene file (`.fbx`, `.glb`, | io/scene.h     | the scene without its animation, or `rest`                   |
/// |   `.gltf`, `.dae`, `.x`, ...)   |                |                                                              |
/// | one `.pc2` or `.mdd` file       | io/point_cache.h | `rest` (an OBJ or a scene file): required, a cache has no faces |
/// | one `.npy` file, P by N by 3    | io/npy.h       | `rest` (an OBJ, a scene file, or an N by 3 `.npy` with `faces`), else the first pose |

#include <hyperskin/io/scene.h>
#include <hyperskin/types.h>

#include <string>
#include <vector>

namespace hyperskin::io {

/// How read_animation reads (the CLI's --rest, --faces, --take, --frames, --fps, --mesh).
struct AnimationSource {
  std::string rest;   ///< the rest pose's file (see the file comment); empty: the input's own
  std::string faces;  ///< F by 3 faces as `.npy` (integers or floats, 0-based), for a `.npy` rest or poses
  /// For scene files: the take, frames, sampling rate and meshes. frames_per_second also gives the other inputs
  /// their frame rate (pose p at time p / fps), which the glTF export uses; take, frames and meshes apply to scene
  /// files only.
  SceneOptions scene;
};

/// Reads an animation (see the file comment). Pose names are the OBJ files' stems, the frame numbers of a scene or
/// cache, or the sample indices.
/// @param[out] warnings  optional; one line for each thing the user should know (poses that equal the rest pose,
///                       faces that differ, skipped parts of a scene)
/// @throws Error(Io) naming the file if unreadable; Error(InvalidInput) naming the file for malformed input, vertex
///         counts that disagree, a cache without a rest mesh, or inputs of several kinds at once;
///         Error::about_options for scene options given with other inputs.
Animation read_animation(const std::vector<std::string>& inputs, const AnimationSource& source = {},
                         std::vector<std::string>* warnings = nullptr);

/// Reads several clips of one character (each path as one read_animation input, with the same source) and
/// concatenates their poses in the order given, with Animation::clip_names (each path's file or folder name, made
/// unique with "_2", "_3", ...) and clip_offsets. The rest pose, faces, texture coordinates and meshes are the first
/// clip's; pose names become "clip/pose".
/// @param[out] warnings  optional; each clip's reading warnings, prefixed with the clip's name
/// @throws as read_animation; Error(InvalidInput) naming the clip for a clip with another vertex count or another
///         rest pose (positions differing by more than 1e-9 of the rest pose's diagonal: give --rest), or fewer than
///         two paths (Error(InvalidArgument)).
Animation read_clips(const std::vector<std::string>& paths, const AnimationSource& source = {},
                     std::vector<std::string>* warnings = nullptr);

}  // namespace hyperskin::io
