#include <hyperskin/skinning.h>

#include "detail/parallel.h"

namespace hyperskin {

Eigen::MatrixXd skin(const Eigen::MatrixXd& rest, const Rig& rig) {
  const int n = static_cast<int>(rest.rows()), P = rig.num_poses(), H = rig.num_handles();
  if (rest.cols() != 3 || rig.weights.rows() != n || rig.transforms.cols() != H || rig.transforms.rows() % 12 != 0)
    throw Error(ErrorCode::InvalidArgument, "skin: rest positions, weights and transforms have inconsistent sizes");
  Eigen::MatrixXd out(3 * P, n);
  detail::parallel_blocks(n, 256, [&](int b, int e) {
    // Blend the 12P vectors first (one product per block), then apply each vertex's blended 3x4 per pose.
    const Eigen::MatrixXd blended = rig.transforms * rig.weights.middleRows(b, e - b).transpose();  // 12P by block
    for (int i = b; i < e; ++i) {
      const Eigen::Vector4d v(rest(i, 0), rest(i, 1), rest(i, 2), 1.0);
      for (int r = 0; r < 3 * P; ++r) out(r, i) = blended.block<4, 1>(4 * r, i - b).dot(v);
    }
  });
  return out;
}

}  // namespace hyperskin
