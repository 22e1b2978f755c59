#include "joint_polish.h"

#include <ClpSimplex.hpp>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

namespace hyperskin::detail {

int polish_jointly(Eigen::MatrixXd& x, const Eigen::MatrixXd& hom, int max_steps, double tolerance, int working,
                   const std::function<bool(int, double)>& report) {
  const int m = static_cast<int>(x.rows()), d = m - 1, n = static_cast<int>(hom.cols());
  // Δ(k, b) for every row k (index k·m + b), with Σ_k Δ(k, ·) = 0 as m equality rows so that the coordinates keep
  // summing to 1. (Eliminating the last row instead would make its constraints dense.)
  const int vars = m * m;
  double radius = 0.05 * x.cwiseAbs().maxCoeff();
  int accepted = 0;
  for (int step = 0; step < max_steps && radius > 1e-12; ++step) {
    const Eigen::MatrixXd w = x * hom;
    const Eigen::MatrixXd x_inv = x.inverse();
    // d log|det X| = tr(X⁻¹ Δ).
    std::vector<double> obj(vars), lo(vars, -radius), hi(vars, radius);
    for (int k = 0; k < m; ++k)
      for (int b = 0; b < m; ++b) obj[k * m + b] = x_inv(b, k);
    ClpSimplex lp;
    lp.setLogLevel(0);
    lp.setPrimalTolerance(1e-10);
    std::vector<CoinBigIndex> starts(vars + 1, 0);
    lp.loadProblem(vars, 0, starts.data(), nullptr, nullptr, lo.data(), hi.data(), obj.data(), nullptr, nullptr);
    lp.setOptimizationDirection(-1);
    {
      std::vector<double> zeros(m, 0.0), values(static_cast<size_t>(m) * m, 1.0);
      std::vector<int> columns;
      std::vector<CoinBigIndex> row_starts = {0};
      for (int b = 0; b < m; ++b) {
        for (int k = 0; k < m; ++k) columns.push_back(k * m + b);
        row_starts.push_back(static_cast<CoinBigIndex>(columns.size()));
      }
      lp.addRows(m, zeros.data(), zeros.data(), row_starts.data(), columns.data(), values.data());
    }
    // Constraint (k, i): barycentric coordinate k of point i stays ≥ 0 after the step.
    std::vector<char> in_set(static_cast<size_t>(m) * n, 0);
    auto add = [&](const std::vector<std::pair<int, int>>& pairs) {
      std::vector<double> rlo, rhi, values;
      std::vector<int> columns;
      std::vector<CoinBigIndex> row_starts = {0};
      for (auto [k, i] : pairs) {
        if (in_set[static_cast<size_t>(k) * n + i]) continue;
        in_set[static_cast<size_t>(k) * n + i] = 1;
        rlo.push_back(-w(k, i));
        rhi.push_back(COIN_DBL_MAX);
        for (int b = 0; b < m; ++b) columns.push_back(k * m + b), values.push_back(hom(b, i));
        row_starts.push_back(static_cast<CoinBigIndex>(columns.size()));
      }
      if (!rlo.empty())
        lp.addRows(static_cast<int>(rlo.size()), rlo.data(), rhi.data(), row_starts.data(), columns.data(),
                   values.data());
      return !rlo.empty();
    };
    std::vector<std::pair<int, int>> seed;
    const int take = std::min(n, working);
    std::vector<int> idx(n);
    for (int k = 0; k < m; ++k) {
      std::iota(idx.begin(), idx.end(), 0);
      std::partial_sort(idx.begin(), idx.begin() + take, idx.end(), [&](int a, int b) { return w(k, a) < w(k, b); });
      for (int t = 0; t < take; ++t) seed.emplace_back(k, idx[t]);
    }
    add(seed);
    Eigen::MatrixXd delta = Eigen::MatrixXd::Zero(m, m);
    bool solved = false;
    for (int round = 0; round < 100; ++round) {
      // (At most 20 iterations per row and column, as ClpRowLp: a degenerate LP can make the simplex cycle.)
      lp.setMaximumIterations(20 * (lp.numberRows() + vars) + 100);
      lp.primal();
      if (lp.status() != 0) break;
      const double* sol = lp.primalColumnSolution();
      for (int k = 0; k < m; ++k)
        for (int b = 0; b < m; ++b) delta(k, b) = sol[k * m + b];
      delta.row(d) = -delta.topRows(d).colwise().sum();  // exact Σ_k Δ(k, ·) = 0 despite Clp's tolerance
      const Eigen::MatrixXd moved = w + delta * hom;
      std::vector<std::pair<double, std::pair<int, int>>> violated;
      for (int i = 0; i < n; ++i)
        for (int k = 0; k < m; ++k)
          if (moved(k, i) < -1e-9) violated.push_back({moved(k, i), {k, i}});
      if (violated.empty()) {
        solved = true;
        break;
      }
      const size_t keep = std::min<size_t>(violated.size(), 4 * m);
      std::partial_sort(violated.begin(), violated.begin() + keep, violated.end());
      std::vector<std::pair<int, int>> more;
      for (size_t t = 0; t < keep; ++t) more.push_back(violated[t].second);
      if (!add(more)) {
        solved = true;  // only rows already in the set, violated within Clp's tolerance
        break;
      }
    }
    if (!solved) break;
    // Line search on the true objective (the feasible set is convex, so every shorter step stays feasible).
    const double current = std::log(std::abs(x.topLeftCorner(d, d).determinant()));
    double t = 1.0, gained = 0;
    for (; t > 1e-3; t /= 2) {
      const Eigen::MatrixXd trial = x + t * delta;
      gained = std::log(std::abs(trial.topLeftCorner(d, d).determinant())) - current;
      if (gained > 0) {
        x = trial;
        ++accepted;
        break;
      }
    }
    if (gained <= 0) {
      radius /= 4;
      continue;
    }
    radius = t == 1.0 ? radius * 2 : radius * t;
    if (report && !report(step + 1, gained)) break;
    if (gained < tolerance) break;
  }
  return accepted;
}

}  // namespace hyperskin::detail
