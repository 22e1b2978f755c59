#pragma once
/// @file scene_frames.h
/// What the scene readers (gltf_reader.cpp, assimp_reader.cpp) share: choosing the sample times from an animation's
/// keyframes and SceneOptions, interpolating keyframes, and merging the evaluated meshes into one Animation.

#include <hyperskin/io/scene.h>

#include <Eigen/Geometry>
#include <string>
#include <vector>

namespace hyperskin::io::detail {

/// The times a scene is sampled at.
struct FrameSelection {
  std::vector<double> times;     ///< P seconds, increasing
  double frames_per_second = 0;  ///< the rate they follow, or 0 when they are not evenly spaced
  std::vector<std::string> names;  ///< P pose names: the frame number ("0001"), or the sample index
};

/// The sample times for an animation whose keyframes are at `keys` (seconds, any order, duplicates allowed).
/// @param[in] file  for messages
/// @throws Error::about_options for a malformed or empty `frames`, or `frames` without a known frame rate.
FrameSelection select_frames(std::vector<double> keys, const SceneOptions& options, const std::string& file);

/// The animation to sample: the index of `take` (a name, or a 0-based index) among `names`; the only one when take
/// is empty. @throws Error(InvalidInput) listing the names when there are several and none was chosen, or when
/// `take` is not one of them.
int choose_take(const std::vector<std::string>& names, const std::string& take, const std::string& file);

/// Keyframed values: the value at time t of keys (times, increasing) with values (one per key), linear between keys
/// (step: the previous key's), clamped outside. Lerp is the blend for values: lerp(a, b, s).
template <class T, class Lerp>
T sample_keys(const std::vector<double>& times, const std::vector<T>& values, double t, bool step, Lerp&& lerp) {
  if (times.empty()) return T{};
  if (t <= times.front()) return values.front();
  if (t >= times.back()) return values.back();
  const auto after = std::upper_bound(times.begin(), times.end(), t);
  const size_t k = static_cast<size_t>(after - times.begin());
  const double span = times[k] - times[k - 1];
  if (step || span <= 0) return values[k - 1];
  return lerp(values[k - 1], values[k], (t - times[k - 1]) / span);
}

/// Spherical interpolation that takes the short way.
inline Eigen::Quaterniond slerp_short(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b, double s) {
  return a.slerp(s, a.dot(b) < 0 ? Eigen::Quaterniond(-b.coeffs()) : b).normalized();
}

/// One mesh of a scene, evaluated.
struct EvaluatedMesh {
  std::string name;
  Eigen::MatrixXd rest;       ///< n by 3, world coordinates
  Eigen::MatrixXi faces;      ///< f by 3, 0-based into this mesh's vertices
  Eigen::MatrixXd texcoords;  ///< n by 2 (one per vertex, v up), or empty
  Eigen::MatrixXd poses;      ///< 3P by n
};

/// The meshes as one animation (vertices concatenated in order), with the frames' times, rate and names.
/// Scene files split a vertex wherever its normal or texture coordinate changes (a UV seam, a sharp edge); such
/// copies, which coincide in the rest pose and in every pose, are welded into one vertex here (the texture
/// coordinates become per face corner, Animation::face_texcoords), so that the mesh stays connected and the fit sees
/// each point once. Faces that welding collapses are dropped.
/// @throws Error(InvalidInput) naming the file if there is no vertex at all, or a position is not finite.
Animation merge_meshes(std::vector<EvaluatedMesh>& meshes, const FrameSelection& frames, const std::string& file);

/// Whether `name` is one of `wanted` (always, for an empty list).
bool is_wanted(const std::vector<std::string>& wanted, const std::string& name);

}  // namespace hyperskin::io::detail
