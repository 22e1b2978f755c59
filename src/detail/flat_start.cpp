#include "flat_start.h"

#include <Eigen/Dense>
#include <algorithm>
#include <random>

#include "parallel.h"
#include "skinning_systems.h"

namespace hyperskin::detail {

Eigen::MatrixXd principal_directions(const Eigen::MatrixXd& data, int rank) {
  const int dim = static_cast<int>(data.rows()), n = static_cast<int>(data.cols());
  const int width = std::min({rank + 10, dim, n});
  std::mt19937 rng(12345);
  std::normal_distribution<double> gauss;
  Eigen::MatrixXd omega(n, width);
  for (int k = 0; k < omega.size(); ++k) omega.data()[k] = gauss(rng);
  // Y = data · omega, computed in fixed row blocks; then alternate Y ← data · (dataᵀ · Y) with re-orthonormalisation.
  auto times_data = [&](const Eigen::MatrixXd& x) {  // data (dim by n) · x (n by w)
    Eigen::MatrixXd y(dim, x.cols());
    parallel_blocks(dim, 64,
                            [&](int b, int e) { y.middleRows(b, e - b).noalias() = data.middleRows(b, e - b) * x; });
    return y;
  };
  auto times_data_t = [&](const Eigen::MatrixXd& y) {  // dataᵀ (n by dim) · y (dim by w)
    Eigen::MatrixXd x(n, y.cols());
    parallel_blocks(
        n, kVertexBlock, [&](int b, int e) { x.middleRows(b, e - b).noalias() = data.middleCols(b, e - b).transpose() * y; });
    return x;
  };
  auto orthonormal = [](const Eigen::MatrixXd& y) {
    Eigen::HouseholderQR<Eigen::MatrixXd> qr(y);
    return Eigen::MatrixXd(qr.householderQ() * Eigen::MatrixXd::Identity(y.rows(), y.cols()));
  };
  Eigen::MatrixXd basis = orthonormal(times_data(omega));
  for (int it = 0; it < 4; ++it) basis = orthonormal(times_data(times_data_t(basis)));
  // Rayleigh–Ritz: the small matrix basisᵀ·data·dataᵀ·basis gives the directions within the basis.
  const Eigen::MatrixXd projected = times_data_t(basis);  // n by width
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(projected.transpose() * projected);
  const Eigen::MatrixXd rotated = basis * eig.eigenvectors().rowwise().reverse();  // largest first
  return rotated.leftCols(std::min(rank, width));
}

Eigen::MatrixXd pca_start(const Eigen::MatrixXd& transforms, const std::vector<int>& order, int count, int handles) {
  Eigen::MatrixXd kept(transforms.rows(), count);
  for (int k = 0; k < count; ++k) kept.col(k) = transforms.col(order[k]);
  const Eigen::VectorXd mean = kept.rowwise().mean();
  kept.colwise() -= mean;
  Eigen::MatrixXd flat = mean.replicate(1, handles);
  if (handles > 1) {
    const Eigen::MatrixXd dirs = principal_directions(kept, handles - 1);
    for (int j = 0; j < dirs.cols(); ++j) flat.col(j + 1) += dirs.col(j);
  }
  return flat;
}

}  // namespace hyperskin::detail
