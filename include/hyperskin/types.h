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
/// X(c, 3p + k) = T_p(k, c), so that Xᵀ v̄ stacks T_p v̄ over the poses.

#include <Eigen/Core>
#include <stdexcept>
#include <string>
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
class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ErrorCode code() const { return code_; }

 private:
  ErrorCode code_;
};

/// A mesh animation: a rest mesh and P deformed poses with the same vertices.
struct Animation {
  Eigen::MatrixXd rest;   ///< N by 3 rest positions
  Eigen::MatrixXi faces;  ///< F by 3 triangles, 0-based vertex indices (may have 0 rows: a point cloud)
  /// 3P by N deformed positions: column i holds vertex i in every pose, rows 3p..3p+2 are pose p's x, y, z.
  /// (Column per vertex, so that everything the method does per vertex reads contiguous memory.)
  Eigen::MatrixXd poses;
  std::vector<std::string> pose_names;  ///< P names (file stems), used when writing reconstructed poses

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
  /// N by 3: the rig's own rest positions when it was fitted with them (--solve-rest); empty = the animation's.
  Eigen::MatrixXd rest;

  /// The rest positions to skin: the rig's own if it has them, else `given` (the animation's).
  const Eigen::MatrixXd& rest_or(const Eigen::MatrixXd& given) const { return rest.size() > 0 ? rest : given; }
  int num_vertices() const { return static_cast<int>(weights.rows()); }
  int num_handles() const { return static_cast<int>(weights.cols()); }
  int num_poses() const { return static_cast<int>(transforms.rows() / 12); }
  /// The 3x4 transform T_{p,j} of handle j in pose p.
  Eigen::Matrix<double, 3, 4> transform(int p, int j) const {
    Eigen::Matrix<double, 3, 4> t;
    for (int k = 0; k < 3; ++k)
      for (int c = 0; c < 4; ++c) t(k, c) = transforms(12 * p + 4 * k + c, j);
    return t;
  }
};

}  // namespace hyperskin
