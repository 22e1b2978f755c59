#include "lbfgs.h"

#include <Eigen/Cholesky>

namespace hyperskin::detail {
namespace {

double dot(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a.array() * b.array()).sum(); }

}  // namespace

FlatSolver::State Lbfgs::iterate(const FlatSolver::State& s) {
  const Eigen::MatrixXd x = stacked_transforms(s.flat);
  const TransformSystem system = solver_.system(s);
  const Eigen::LLT<Eigen::MatrixXd> llt(system.lhs);
  const Eigen::MatrixXd g = 2.0 * (system.lhs * x - system.rhs);
  if (have_last_) {  // the newest pair, kept if it has positive curvature (else BFGS would lose definiteness)
    Eigen::MatrixXd sv = x - last_x_, yv = g - last_g_;
    const double sy = dot(sv, yv);
    if (sy > 1e-12 * sv.norm() * yv.norm()) {
      s_.push_back(std::move(sv)), y_.push_back(std::move(yv)), rho_.push_back(1.0 / sy);
      if (static_cast<int>(s_.size()) > memory_) s_.erase(s_.begin()), y_.erase(y_.begin()), rho_.erase(rho_.begin());
    }
  }
  last_x_ = x, last_g_ = g, have_last_ = true;
  // Two-loop recursion: r = H g, with H₀ = γ (2S)⁻¹; the direction is −r.
  const int m = static_cast<int>(s_.size());
  Eigen::MatrixXd r = g;
  std::vector<double> alpha(m);
  for (int k = m - 1; k >= 0; --k) {
    alpha[k] = rho_[k] * dot(s_[k], r);
    r -= alpha[k] * y_[k];
  }
  const double gamma = m > 0 ? 1.0 / (rho_[m - 1] * dot(y_[m - 1], 0.5 * llt.solve(y_[m - 1]))) : 1.0;
  r = (0.5 * gamma) * llt.solve(r);
  for (int k = 0; k < m; ++k) r += (alpha[k] - rho_[k] * dot(y_[k], r)) * s_[k];
  const double slope = -dot(g, r);  // directional derivative along −r
  if (m > 0 && slope < 0) {
    double step = 1.0;
    for (int tries = 0; tries < 3; ++tries, step *= 0.5) {
      FlatSolver::State trial = solver_.evaluate(unstacked_transforms(x - step * r), false);
      if (trial.error <= s.error + 1e-4 * step * slope) return trial;
    }
  }
  // The plain global step; the history restarts from it.
  s_.clear(), y_.clear(), rho_.clear();
  Eigen::MatrixXd next = unstacked_transforms(llt.solve(system.rhs));
  if (m > 0) {  // re-condition the flat's points; it moves x along the gauge, so no pair across it
    FlatSolver::normalize(next);
    have_last_ = false;
  }
  return solver_.evaluate(next, false);
}

}  // namespace hyperskin::detail
