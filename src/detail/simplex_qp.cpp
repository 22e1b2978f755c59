#include "simplex_qp.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <limits>
#include <numeric>

namespace hyperskin::detail {

double qp_value(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, const Eigen::VectorXd& w) {
  double value = 0;
  for (int a = 0; a < w.size(); ++a) {
    if (w(a) == 0) continue;
    double row = 0;
    for (int b = 0; b < w.size(); ++b)
      if (w(b) != 0) row += q(b, a) * w(b);
    value += w(a) * (row - 2 * l(a));
  }
  return value;
}

double simplex_qp(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, const std::vector<int>& allowed,
                  Eigen::VectorXd& w) {
  const Eigen::VectorXd start = w;
  const double start_value = qp_value(q, l, w);
  const double scale = q.diagonal().maxCoeff() + l.cwiseAbs().maxCoeff() + 1e-300;
  const double tolerance = 1e-11 * scale;
  std::vector<int> free;
  for (int j : allowed)
    if (w(j) > 0) free.push_back(j);
  Eigen::MatrixXd qf;
  Eigen::MatrixXd rhs;
  Eigen::VectorXd y;
  const int max_iterations = 3 * static_cast<int>(allowed.size()) + 10;
  for (int iteration = 0; iteration < max_iterations && !free.empty(); ++iteration) {
    // The equality-constrained minimiser on the free set: y = Q_F⁻¹(ℓ_F − λ1) with 1ᵀy = 1.
    const int m = static_cast<int>(free.size());
    double lambda;
    if (m == 1) {  // the constraint alone fixes the single free weight (a solve would only add rounding)
      y.setOnes(1);
      lambda = l(free[0]) - q(free[0], free[0]);
    } else {
      qf.resize(m, m);
      rhs.resize(m, 2);
      for (int a = 0; a < m; ++a) {
        for (int b = 0; b < m; ++b) qf(a, b) = q(free[a], free[b]);
        rhs(a, 0) = l(free[a]);
        rhs(a, 1) = 1.0;
      }
      qf.diagonal().array() += 1e-12 * qf.trace() / m + 1e-300;
      Eigen::LLT<Eigen::MatrixXd> llt(qf);
      llt.solveInPlace(rhs);
      lambda = (rhs.col(0).sum() - 1.0) / rhs.col(1).sum();
      y = rhs.col(0) - lambda * rhs.col(1);
    }
    if (y.minCoeff() >= 0) {
      for (int a = 0; a < m; ++a) w(free[a]) = y(a);
      // Optimal unless some zero weight has a negative multiplier ν_j = (Qw − ℓ)_j + λ: release the most negative.
      int entering = -1;
      double most_negative = -tolerance;
      for (int j : allowed) {
        if (w(j) > 0 || std::find(free.begin(), free.end(), j) != free.end()) continue;
        double g = -l(j) + lambda;
        for (int k : free) g += q(j, k) * w(k);
        if (g < most_negative) {
          most_negative = g;
          entering = j;
        }
      }
      if (entering < 0) break;
      free.push_back(entering);
    } else {
      // Step towards y until the first weight reaches zero; that weight leaves the free set.
      double alpha = 1.0;
      int blocking = -1;
      for (int a = 0; a < m; ++a) {
        if (y(a) >= 0) continue;
        const double wa = w(free[a]);
        const double t = wa / (wa - y(a));
        if (t < alpha) {
          alpha = t;
          blocking = a;
        }
      }
      for (int a = 0; a < m; ++a) w(free[a]) += alpha * (y(a) - w(free[a]));
      std::vector<int> kept;
      for (int a = 0; a < m; ++a) {
        if (a == blocking || w(free[a]) <= 0)
          w(free[a]) = 0;
        else
          kept.push_back(free[a]);
      }
      free.swap(kept);
    }
  }
  // Rounding in a nearly singular Q_F can drive every weight to zero (found by fuzz_fit): that is not feasible.
  const double total = w.sum();
  if (total > 0) w /= total;
  const double value = qp_value(q, l, w);
  if (!(total > 0) || !(value <= start_value) || !w.allFinite() || w.minCoeff() < 0) {
    w = start;
    return start_value;
  }
  return value;
}

void solve_vertex_weights(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, int max_influences, std::vector<int>& all,
                          Eigen::VectorXd& w) {
  const int H = static_cast<int>(w.size());
  auto support = [](const Eigen::VectorXd& x) {
    std::vector<int> s;
    for (int j = 0; j < x.size(); ++j)
      if (x(j) > 0) s.push_back(j);
    return s;
  };
  const std::vector<int> current_support = support(w);
  Eigen::VectorXd dense = w;
  simplex_qp(q, l, all, dense);
  if (max_influences <= 0 || static_cast<int>(support(dense).size()) <= max_influences) {
    w = dense;
    return;
  }
  const int K = max_influences;
  Eigen::VectorXd best;
  double best_value = std::numeric_limits<double>::infinity();
  auto consider = [&](const Eigen::VectorXd& x, double value) {
    if (value < best_value) {
      best_value = value;
      best = x;
    }
  };
  if (static_cast<int>(current_support.size()) <= K) {
    Eigen::VectorXd x = w;
    consider(x, simplex_qp(q, l, current_support, x));
  }
  std::vector<int> ranked(H);
  std::iota(ranked.begin(), ranked.end(), 0);
  std::stable_sort(ranked.begin(), ranked.end(), [&](int a, int b) { return dense(a) > dense(b); });
  {
    std::vector<int> top(ranked.begin(), ranked.begin() + K);
    Eigen::VectorXd x = Eigen::VectorXd::Zero(H);
    x(top[0]) = 1.0;
    consider(x, simplex_qp(q, l, top, x));
  }
  {
    const std::vector<int> pool(ranked.begin(), ranked.begin() + std::min(H, 2 * K));
    std::vector<int> chosen;
    Eigen::VectorXd x = Eigen::VectorXd::Zero(H);
    for (int step = 0; step < K; ++step) {
      int pick = -1;
      double pick_value = std::numeric_limits<double>::infinity();
      Eigen::VectorXd pick_x;
      for (int j : pool) {
        if (std::find(chosen.begin(), chosen.end(), j) != chosen.end()) continue;
        std::vector<int> trial = chosen;
        trial.push_back(j);
        Eigen::VectorXd xt = x;
        if (chosen.empty()) xt(j) = 1.0;
        const double v = simplex_qp(q, l, trial, xt);
        if (v < pick_value) {
          pick_value = v;
          pick = j;
          pick_x = xt;
        }
      }
      if (pick < 0) break;
      chosen.push_back(pick);
      x = pick_x;
    }
    consider(x, qp_value(q, l, x));
  }
  w = best;
}

}  // namespace hyperskin::detail
