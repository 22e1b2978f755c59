#include "row_lp.h"

#include <algorithm>
#include <cmath>

#include "clp_row_lp.h"
#include "dense_lp.h"
#include "parallel.h"

namespace hyperskin::detail {
namespace {

/// The cutting-plane loop around either solver (Lp: DenseRowLp or ClpRowLp).
template <class Lp>
bool cutting_planes(const RowConstraints& constraints, const Eigen::VectorXd& objective, const Eigen::VectorXd& current,
                    const std::vector<int>& seed, Eigen::VectorXd& answer) {
  const Eigen::MatrixXd& hom = constraints.hom;
  const Eigen::VectorXd& upper = constraints.upper;
  const int m = static_cast<int>(hom.rows()), n = static_cast<int>(hom.cols());
  double radius = 10.0 * (current.cwiseAbs().maxCoeff() + 1.0);
  Lp lp(objective, current, radius);
  std::vector<char> in_set(n, 0);
  auto add = [&](const std::vector<int>& points) {  // the points not yet in the working set; false if none
    std::vector<int> fresh;
    for (int i : points)
      if (!in_set[i]) in_set[i] = 1, fresh.push_back(i);
    if (!fresh.empty()) lp.add(hom, upper, fresh);
    return !fresh.empty();
  };
  add(seed);
  const double tolerance = 1e-9;
  for (int round = 0; round < 200; ++round) {
    if (!lp.solve()) return false;
    answer = lp.solution();
    // The points nearest to the facets first, group by group; all of them once those hold (at 200 000 points a pass
    // over all of them in every round cost 10 of Step 3's 15 s, and one over the nearest tenth 4.7 of 8.5 s).
    std::vector<std::pair<double, int>> violated;
    auto check = [&](int i, double value) {
      const double v = std::max(-value, value - upper(i));
      if (v > tolerance) violated.emplace_back(-v, i);
    };
    for (const std::vector<int>& group : constraints.nearest) {
      for (int i : group) check(i, hom.col(i).dot(answer));
      if (!violated.empty()) break;
    }
    if (violated.empty()) {
      Eigen::VectorXd values(n);
      parallel_blocks(n, kPointBlock, [&](int b, int e) {
        values.segment(b, e - b).noalias() = hom.middleCols(b, e - b).transpose() * answer;
      });
      for (int i = 0; i < n; ++i) check(i, values(i));
    }
    const bool at_box = ((answer - current).cwiseAbs().array() >= radius * (1 - 1e-9)).any();
    if (violated.empty() && !at_box) return true;
    if (!violated.empty()) {
      const size_t take = std::min<size_t>(violated.size(), std::max(2 * m, 32));
      std::partial_sort(violated.begin(), violated.begin() + take, violated.end());
      std::vector<int> worst;
      for (size_t t = 0; t < take; ++t) worst.push_back(violated[t].second);
      if (!add(worst) && !at_box) return true;  // only solver-tolerance violations of points already in the set
    }
    if (at_box) {
      radius *= 10;
      lp.set_radius(radius);
    }
  }
  return false;
}

}  // namespace

bool solve_row_lp(RowLpSolver solver, const RowConstraints& constraints, const Eigen::VectorXd& objective,
                  const Eigen::VectorXd& current, const std::vector<int>& seed, Eigen::VectorXd& answer) {
  // The dense solver, with Clp as the fallback should it fail (it has not on the shared datasets).
  return (solver == RowLpSolver::dense && cutting_planes<DenseRowLp>(constraints, objective, current, seed, answer)) ||
         cutting_planes<ClpRowLp>(constraints, objective, current, seed, answer);
}

}  // namespace hyperskin::detail
