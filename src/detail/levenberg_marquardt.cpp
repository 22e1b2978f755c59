#include "levenberg_marquardt.h"

#include <Eigen/Dense>
#include <algorithm>

namespace hyperskin::detail {

bool LevenbergMarquardt::step(const Eigen::MatrixXd& normal, const Eigen::VectorXd& gradient,
                              const std::function<bool(const Eigen::VectorXd&)>& accept) {
  const Eigen::VectorXd diagonal = normal.diagonal();
  const double top = diagonal.size() > 0 ? diagonal.maxCoeff() : 0;
  for (int tries = 0; tries < 8; ++tries, mu_ *= 4) {
    Eigen::MatrixXd damped = normal;
    damped.diagonal() += mu_ * (diagonal.array() + 1e-12 * top).matrix();
    const Eigen::LLT<Eigen::MatrixXd> llt(damped);  // (positive definite once damped; blocked, unlike LDLT)
    if (llt.info() != Eigen::Success) continue;
    const Eigen::VectorXd d = llt.solve(-gradient);
    if (!d.allFinite() || !accept(d)) continue;
    mu_ = std::max(mu_ / 3, 1e-12);
    return true;
  }
  return false;
}

}  // namespace hyperskin::detail
