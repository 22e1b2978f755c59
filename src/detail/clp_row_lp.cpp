#include "clp_row_lp.h"

namespace hyperskin::detail {

ClpRowLp::ClpRowLp(const Eigen::VectorXd& objective, const Eigen::VectorXd& centre, double radius)
    : m_(static_cast<int>(objective.size())), centre_(centre) {
  lp_.setLogLevel(0);
  lp_.setPrimalTolerance(1e-10);
  std::vector<double> col_lo(m_), col_hi(m_), obj(objective.data(), objective.data() + m_);
  for (int k = 0; k < m_; ++k) col_lo[k] = centre(k) - radius, col_hi[k] = centre(k) + radius;
  std::vector<CoinBigIndex> starts(m_ + 1, 0);
  lp_.loadProblem(m_, 0, starts.data(), nullptr, nullptr, col_lo.data(), col_hi.data(), obj.data(), nullptr, nullptr);
  lp_.setOptimizationDirection(-1);  // Clp: 1 minimises, −1 maximises
}

void ClpRowLp::add(const Eigen::MatrixXd& hom, const Eigen::VectorXd& upper, const std::vector<int>& points) {
  std::vector<double> lo(points.size(), 0.0), hi, values;
  std::vector<int> columns;
  std::vector<CoinBigIndex> row_starts = {0};
  for (int i : points) {
    hi.push_back(upper(i));
    for (int k = 0; k < m_; ++k) columns.push_back(k), values.push_back(hom(k, i));
    row_starts.push_back(static_cast<CoinBigIndex>(columns.size()));
  }
  lp_.addRows(static_cast<int>(lo.size()), lo.data(), hi.data(), row_starts.data(), columns.data(), values.data());
}

void ClpRowLp::set_radius(double radius) {
  for (int k = 0; k < m_; ++k) lp_.setColumnBounds(k, centre_(k) - radius, centre_(k) + radius);
}

bool ClpRowLp::solve() {
  // From the slack basis every time, not warm from the last round's, and at most 20 iterations per row and column.
  // Warm, the dual simplex aborted the process on an assertion (dualTolerance_ < 1e10 in
  // ClpSimplex::checkBothSolutions; an exact rig of 4 pieces, 9 bones and 4 poses, ExactRig tests; either change
  // alone avoids it there), and on a degenerate round (an exact rig's flat, most points on the facets) it cycled for
  // a million iterations (8 s). A round that stops at the cap fails, as an infeasible one does, and the row keeps
  // its place. Clp is the fallback of the dense row LPs (row_lp.h), so its rounds are few.
  lp_.allSlackBasis(true);
  lp_.setMaximumIterations(20 * (lp_.numberRows() + m_) + 100);
  lp_.dual();
  return lp_.status() == 0;
}

}  // namespace hyperskin::detail
