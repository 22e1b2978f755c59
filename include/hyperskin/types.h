#pragma once
/// @file types.h
/// The notation, the error type and the two types that carry everything: Animation (input) and Rig (output).
///
/// Notation used in every header of hyperskin:
///   N  vertices, index i          P  poses (deformed frames, not counting the rest pose), index p
///   H  handles, index j           F  faces (triangles)
///   V  rest positions (N by 3)    A  the animation: deformed positions
///   W  weights (N by H)           T  handle transforms: one 3x4 affine matrix per pose and handle
///   v̄_i = [x y z 1]ᵀ  the homogeneous rest position of vertex i.
/// Linear blend skinning (the model everything fits):  v'_{p,i} = Σ_j W(i,j) · T_{p,j} · v̄_i.
///
/// A "12P vector" packs one 3x4 matrix per pose, row-major within a pose:  q[12p + 4k + c] = T_p(k, c)
/// (k = row 0..2, c = column 0..3, column 3 = translation). Equivalently it is a column-major 4 by 3P matrix X with
/// X(c, 3p + k) = T_p(k, c), so that Xᵀ v̄ stacks T_p v̄ over the poses. transform_at() and set_transform_at() read
/// and write one 3x4 matrix of a 12P by H matrix of such vectors.

#include <Eigen/Core>
#include <functional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace hyperskin {

/// What went wrong, for callers that map errors to exit codes.
enum class ErrorCode {
  InvalidArgument,  ///< an option or parameter is out of range (e.g. H < 1)
  InvalidInput,     ///< input data is malformed or inconsistent (e.g. NaN coordinates, vertex counts differ)
  Io,               ///< a file could not be read or written
  Numerical,        ///< a solve failed in a way that the input cannot explain
};

/// The one exception type of hyperskin. The message names the bad input (file, option) and what is wrong.
///
/// An error about options (Error::about_options) writes each option's declared name (options.h) in braces in its
/// text, e.g. "{max_influences} must be at least 0 (got -3)". what() shows the plain names ("max_influences must
/// ..."); a front end shows its own spelling instead with spelled() (the CLI: "--max-influences must ...").
class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code), text_(message) {}

  /// An InvalidArgument error about options: `text` names each of them as {name}.
  static Error about_options(const std::string& text) {
    Error e(ErrorCode::InvalidArgument, spell(text, [](std::string_view name) { return std::string(name); }));
    e.text_ = text;
    e.about_options_ = true;
    return e;
  }

  ErrorCode code() const { return code_; }
  /// The names of the options this error is about, in order of appearance (empty for other errors).
  std::vector<std::string> options() const;
  /// The message with every {name} replaced by name_of(name); the message itself for errors not about options.
  std::string spelled(const std::function<std::string(std::string_view)>& name_of) const {
    return about_options_ ? spell(text_, name_of) : std::string(what());
  }

 private:
  static std::string spell(const std::string& text, const std::function<std::string(std::string_view)>& name_of);

  ErrorCode code_;
  std::string text_;  ///< the message, with {name} placeholders when about_options_
  bool about_options_ = false;
};

inline std::string Error::spell(const std::string& text,
                                const std::function<std::string(std::string_view)>& name_of) {
  std::string out;
  for (size_t at = 0; at < text.size();) {
    const size_t open = text.find('{', at), close = open == std::string::npos ? open : text.find('}', open);
    if (close == std::string::npos) {
      out += text.substr(at);
      break;
    }
    out += text.substr(at, open - at);
    out += name_of(std::string_view(text).substr(open + 1, close - open - 1));
    at = close + 1;
  }
  return out;
}

inline std::vector<std::string> Error::options() const {
  std::vector<std::string> names;
  if (about_options_)
    spell(text_, [&](std::string_view name) {
      names.emplace_back(name);
      return std::string();
    });
  return names;
}

/// The 3x4 matrix T_{p,j} in a 12P by H matrix of 12P vectors (see the notation above).
inline Eigen::Matrix<double, 3, 4> transform_at(const Eigen::MatrixXd& transforms, int p, int j) {
  Eigen::Matrix<double, 3, 4> t;
  for (int k = 0; k < 3; ++k)
    for (int c = 0; c < 4; ++c) t(k, c) = transforms(12 * p + 4 * k + c, j);
  return t;
}

/// Stores t as T_{p,j} in a 12P by H matrix of 12P vectors. A 3 by 3 t sets the linear part only.
template <class Derived>
void set_transform_at(Eigen::MatrixXd& transforms, int p, int j, const Eigen::MatrixBase<Derived>& t) {
  for (int k = 0; k < 3; ++k)
    for (int c = 0; c < t.cols(); ++c) transforms(12 * p + 4 * k + c, j) = t(k, c);
}

/// A mesh animation: a rest mesh and P deformed poses with the same vertices.
struct Animation {
  Eigen::MatrixXd rest;   ///< N by 3 rest positions
  Eigen::MatrixXi faces;  ///< F by 3 triangles, 0-based vertex indices (may have 0 rows: a point cloud)
  /// 3P by N deformed positions: column i holds vertex i in every pose, rows 3p..3p+2 are pose p's x, y, z.
  /// (Column per vertex, so that everything the method does per vertex reads contiguous memory.)
  Eigen::MatrixXd poses;
  std::vector<std::string> pose_names;  ///< P names (file stems), used when writing reconstructed poses

  // What the input says beyond the positions, carried through to the outputs (all optional; the fit ignores them).
  Eigen::MatrixXd texcoords;       ///< T by 2 texture coordinates (u, v; v up, as in OBJ), or empty
  Eigen::MatrixXi face_texcoords;  ///< F by 3: each face corner's row of texcoords, or empty
  std::vector<double> times;       ///< P seconds: each pose's time in the input's animation, or empty if unknown
  double frames_per_second = 0;    ///< the input's frame rate, or 0 if unknown
  /// The meshes merged into this animation (scene files), in order: mesh k holds the vertices
  /// mesh_offsets[k] .. mesh_offsets[k+1] − 1 (K names, K + 1 offsets); empty for a single unnamed mesh.
  std::vector<std::string> mesh_names;
  std::vector<int> mesh_offsets;
  /// The clips concatenated into this animation (several clips, one skin), in order: clip k holds the poses
  /// clip_offsets[k] .. clip_offsets[k+1] − 1 (K names, K + 1 offsets); empty for a single clip. times, when given,
  /// increase within each clip.
  std::vector<std::string> clip_names;
  std::vector<int> clip_offsets;

  int num_vertices() const { return static_cast<int>(rest.rows()); }
  int num_poses() const { return static_cast<int>(poses.rows() / 3); }
  /// Pose p as an N by 3 matrix.
  Eigen::MatrixXd pose(int p) const { return poses.middleRows(3 * p, 3).transpose(); }
};

/// A linear-blend-skinning rig: weights and one affine transform per handle per pose.
struct Rig {
  Eigen::MatrixXd weights;  ///< N by H, every row ≥ 0 and summing to 1
  /// 12P by H: column j is handle j's 12P vector (see the notation above): entry 12p + 4k + c = T_{p,j}(k, c).
  Eigen::MatrixXd transforms;
  /// N by 3: the rig's own rest positions when it was fitted with them (solve_rest); empty = the animation's.
  Eigen::MatrixXd rest;
  /// A skeleton (skeleton.h), or both empty: handle j is then bone j, parents[j] its parent bone (−1 for a root),
  /// joints.row(j) its joint, the point in rest coordinates that it rotates about. The transforms stay global
  /// (T_{p,j} maps rest coordinates to pose p), so everything that skins the rig ignores the skeleton; with fixed bone
  /// lengths a bone's joint moves with its parent: T_{p,j} c_j = T_{p,parents[j]} c_j.
  std::vector<int> parents;  ///< H entries, or empty
  Eigen::MatrixXd joints;    ///< H by 3, or empty

  /// The rest positions to skin: the rig's own if it has them, else `given` (the animation's).
  const Eigen::MatrixXd& rest_or(const Eigen::MatrixXd& given) const { return rest.size() > 0 ? rest : given; }
  int num_vertices() const { return static_cast<int>(weights.rows()); }
  int num_handles() const { return static_cast<int>(weights.cols()); }
  int num_poses() const { return static_cast<int>(transforms.rows() / 12); }
  bool has_skeleton() const { return !parents.empty(); }
  /// The 3x4 transform T_{p,j} of handle j in pose p.
  Eigen::Matrix<double, 3, 4> transform(int p, int j) const { return transform_at(transforms, p, j); }
  /// Sets T_{p,j} (transforms must already be 12P by H).
  void set_transform(int p, int j, const Eigen::Matrix<double, 3, 4>& t) { set_transform_at(transforms, p, j, t); }
};

/// The outcome of a k-means with rigid motions on an animation's trajectories, seeded by clusters of the trajectories
/// (Step 2's start from rigid clusters, ClosestFlatResult::rigid_clusters): a rigid refinement's start from spread
/// clusters is the same k-means, and refine_rig takes it over instead of running it again.
struct RigidClusters {
  std::vector<int> labels;  ///< N: every vertex's cluster, in [0, H)
  Eigen::MatrixXd motions;  ///< 12P by H: every cluster's rigid motion (the transforms of its handle)
  int rounds = 0;           ///< the rounds of k-means it was given (RefineOptions::cluster_rounds)
};

}  // namespace hyperskin
