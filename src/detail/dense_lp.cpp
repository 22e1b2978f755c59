#include "dense_lp.h"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>

namespace hyperskin::detail {

DenseRowLp::DenseRowLp(const Eigen::VectorXd& objective, const Eigen::VectorXd& centre, double radius)
    : m_(static_cast<int>(objective.size())), c_(objective), centre_(centre) {
  g_.resize(m_, 4 * m_ + 64);
  for (int k = 0; k < m_; ++k) {
    Eigen::VectorXd e = Eigen::VectorXd::Unit(m_, k);
    add(e.data(), centre(k) - radius, centre(k) + radius);
  }
  basic_.resize(m_);
  upper_side_.assign(m_, 0);
  for (int k = 0; k < m_; ++k) {
    basic_[k] = k;
    in_basis_[k] = 1;
    upper_side_[k] = c_(k) > 0;
  }
  refactor();
}

void DenseRowLp::add(const Eigen::MatrixXd& hom, const Eigen::VectorXd& upper, const std::vector<int>& points) {
  for (int i : points) add(hom.col(i).data(), 0.0, upper(i));
}

void DenseRowLp::add(const double* g, double lo, double hi) {
  if (count_ == g_.cols()) g_.conservativeResize(Eigen::NoChange, 2 * g_.cols());
  g_.col(count_) = Eigen::Map<const Eigen::VectorXd>(g, m_);
  lo_.push_back(lo);
  hi_.push_back(hi);
  norm_.push_back(std::max(g_.col(count_).norm(), 1e-300));
  in_basis_.push_back(0);
  ++count_;
}

void DenseRowLp::set_radius(double radius) {
  for (int k = 0; k < m_; ++k) lo_[k] = centre_(k) - radius, hi_[k] = centre_(k) + radius;
  update_primal();  // box constraints in the basis move the vertex
}

bool DenseRowLp::solve() {
  const double tolerance = 1e-11;
  for (int iteration = 0; iteration < 20 * m_ + 2 * count_ + 100; ++iteration) {
    if (++since_refactor_ >= 50) refactor();
    const Eigen::VectorXd values = g_.leftCols(count_).transpose() * y_;
    int enter = -1;
    double worst = tolerance;
    for (int k = 0; k < count_; ++k) {
      if (in_basis_[k]) continue;
      const double v = std::max(lo_[k] - values(k), values(k) - hi_[k]) / norm_[k];
      if (v > worst) worst = v, enter = k;
    }
    if (enter < 0) return true;
    const bool to_upper = values(enter) > hi_[enter];
    const double sigma = to_upper ? 1.0 : -1.0;
    const Eigen::VectorXd alpha = binv_.transpose() * g_.col(enter);  // g_enter = G_Bᵀ α
    // Ratio test on the multipliers μ_p = ±λ_p ≥ 0 (sign by the bound each basic constraint is at), with Harris's
    // two passes: the largest pivot among the (nearly) first multipliers to reach zero.
    auto mu = [&](int p) { return upper_side_[p] ? lambda_(p) : -lambda_(p); };
    auto rate = [&](int p) { return sigma * alpha(p) * (upper_side_[p] ? 1.0 : -1.0); };
    const double pivot_tol = 1e-9 * std::max(alpha.cwiseAbs().maxCoeff(), 1.0);
    double bound = std::numeric_limits<double>::infinity();
    for (int p = 0; p < m_; ++p)
      if (rate(p) > pivot_tol) bound = std::min(bound, (std::max(mu(p), 0.0) + 1e-12) / rate(p));
    if (!std::isfinite(bound)) return false;
    int leave = -1;
    for (int p = 0; p < m_; ++p)
      if (rate(p) > pivot_tol && std::max(mu(p), 0.0) / rate(p) <= bound && (leave < 0 || rate(p) > rate(leave)))
        leave = p;
    const double t = std::max(mu(leave), 0.0) / rate(leave);
    lambda_ -= (sigma * t) * alpha;
    lambda_(leave) = sigma * t;
    // G_B with row `leave` replaced by g_enterᵀ: B⁻¹ ← B⁻¹ − B⁻¹e_p (α − e_p)ᵀ / α_p (Sherman–Morrison).
    const Eigen::VectorXd column = binv_.col(leave);
    Eigen::VectorXd change = alpha;
    change(leave) -= 1.0;
    binv_.noalias() -= column * (change.transpose() / alpha(leave));
    in_basis_[basic_[leave]] = 0;
    in_basis_[enter] = 1;
    basic_[leave] = enter;
    upper_side_[leave] = to_upper;
    update_primal();
  }
  return false;
}

void DenseRowLp::refactor() {
  Eigen::MatrixXd basis(m_, m_);
  for (int p = 0; p < m_; ++p) basis.row(p) = g_.col(basic_[p]).transpose();
  binv_ = basis.partialPivLu().inverse();
  lambda_ = binv_.transpose() * c_;
  since_refactor_ = 0;
  update_primal();
}

void DenseRowLp::update_primal() {
  Eigen::VectorXd bounds(m_);
  for (int p = 0; p < m_; ++p) bounds(p) = upper_side_[p] ? hi_[basic_[p]] : lo_[basic_[p]];
  y_ = binv_ * bounds;
}

}  // namespace hyperskin::detail
