#include "anderson.h"

#include <Eigen/Dense>

namespace hyperskin::detail {

Eigen::VectorXd Anderson::next(const Eigen::VectorXd& x, const Eigen::VectorXd& g) {
  images_.push_back(g);
  residuals_.push_back(g - x);
  if (static_cast<int>(images_.size()) > memory_ + 1) {
    images_.erase(images_.begin());
    residuals_.erase(residuals_.begin());
  }
  const int m = static_cast<int>(images_.size()) - 1;
  if (m < 1) return {};
  Eigen::MatrixXd df(g.size(), m), dg(g.size(), m);
  for (int i = 0; i < m; ++i) {
    df.col(i) = residuals_[i + 1] - residuals_[i];
    dg.col(i) = images_[i + 1] - images_[i];
  }
  // The normal equations of the m-column least squares, with a tiny ridge: successive residuals of a converging
  // iteration are nearly parallel, and the ridge keeps γ finite where ΔF is (numerically) rank-deficient.
  Eigen::MatrixXd normal = df.transpose() * df;
  normal.diagonal().array() += 1e-10 * normal.trace() / m + 1e-300;
  const Eigen::VectorXd gamma = normal.ldlt().solve(df.transpose() * residuals_.back());
  if (!gamma.allFinite()) return {};
  Eigen::VectorXd accelerated = g - dg * gamma;
  if (!accelerated.allFinite()) return {};
  return accelerated;
}

}  // namespace hyperskin::detail
