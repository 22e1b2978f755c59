#pragma once
/// @file skinning_kernel.h
/// The one forward-skinning kernel that skin(), the metrics and the refinement share:
///   v'_{p,i} = Σ_j c_ji · T_{p,j} · v̄_i   for a block of vertices.
/// It blends the 12P vectors first (one matrix product for the whole block), then applies each vertex's blended 3x4
/// per pose to its homogeneous rest position.

#include <Eigen/Core>

namespace hyperskin::detail {

/// @param[in] transforms    12P by H (the Rig layout)
/// @param[in] coefficients  H by count: the block's weights, one column per vertex (W's rows transposed)
/// @param[in] position      position(k): the rest position (3-vector) of the block's k-th vertex
/// @return 3P by count: column k is the block's k-th vertex in every pose (the layout of Animation::poses)
template <class Coefficients, class Position>
Eigen::MatrixXd skin_block(const Eigen::MatrixXd& transforms, const Coefficients& coefficients, Position&& position) {
  const Eigen::Index count = coefficients.cols(), rows = transforms.rows() / 4;  // rows = 3P
  const Eigen::MatrixXd blended = transforms * coefficients;                      // 12P by count
  Eigen::MatrixXd out(rows, count);
  for (Eigen::Index k = 0; k < count; ++k) {
    const Eigen::Vector3d x = position(k);
    const Eigen::Vector4d v(x(0), x(1), x(2), 1.0);
    for (Eigen::Index r = 0; r < rows; ++r) out(r, k) = blended.template block<4, 1>(4 * r, k).dot(v);
  }
  return out;
}

}  // namespace hyperskin::detail
