#include <hyperskin/skinning.h>

#include "detail/parallel.h"
#include "detail/skinning_kernel.h"

namespace hyperskin {

Eigen::MatrixXd skin(const Eigen::MatrixXd& rest, const Rig& rig) {
  const int n = static_cast<int>(rest.rows()), P = rig.num_poses(), H = rig.num_handles();
  if (rest.cols() != 3 || rig.weights.rows() != n || rig.transforms.cols() != H || rig.transforms.rows() % 12 != 0)
    throw Error(ErrorCode::InvalidArgument, "skin: rest positions, weights and transforms have inconsistent sizes");
  Eigen::MatrixXd out(3 * P, n);
  detail::parallel_blocks(n, detail::kVertexBlock, [&](int b, int e) {
    out.middleCols(b, e - b) = detail::skin_block(rig.transforms, rig.weights.middleRows(b, e - b).transpose(),
                                                  [&](Eigen::Index k) { return rest.row(b + k).transpose(); });
  });
  return out;
}

}  // namespace hyperskin
