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

Eigen::MatrixXd prune_weights(const Eigen::MatrixXd& weights, double threshold, int* pruned) {
  Eigen::MatrixXd out = weights;
  int count = 0;
  for (Eigen::Index i = 0; i < out.rows(); ++i) {
    Eigen::Index largest;
    out.row(i).maxCoeff(&largest);
    for (Eigen::Index j = 0; j < out.cols(); ++j)
      if (out(i, j) != 0 && out(i, j) < threshold && j != largest) out(i, j) = 0, ++count;
    if (out(i, largest) < threshold && out(i, largest) != 0) {  // every entry below the threshold: the largest alone
      for (Eigen::Index j = 0; j < out.cols(); ++j)
        if (j != largest && out(i, j) != 0) out(i, j) = 0, ++count;
    }
    const double sum = out.row(i).sum();
    if (sum > 0) out.row(i) /= sum;
  }
  if (pruned) *pruned = count;
  return out;
}

}  // namespace hyperskin
