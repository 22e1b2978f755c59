#pragma once
/// @file dense_lp.h
/// Step 3's row LPs with a dense dual simplex method of our own: maximise cᵀy over y ∈ R^m subject to
/// lo_k ≤ g_kᵀy ≤ hi_k, where the first m constraints are a box around a feasible point. m is small (H) and the
/// constraints are few (a working set), so the basis is kept as the explicit inverse of the m by m matrix of its m
/// active constraints: one iteration is O(m² + m·K) for K constraints, far less than a general sparse LP solver's
/// overhead on problems this small. Starting from the box, every basis is dual feasible; each iteration brings in the
/// most violated constraint (dual simplex), so constraints added later keep the basis dual feasible and the solve
/// continues where it stopped (cutting planes, row_lp.h).

#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

class DenseRowLp {
 public:
  /// @param[in] objective  c (m)
  /// @param[in] centre     the box centre (a feasible point), radius its half-width
  DenseRowLp(const Eigen::VectorXd& objective, const Eigen::VectorXd& centre, double radius);

  /// Adds 0 ≤ hom.col(i)ᵀy ≤ upper(i) for every listed point.
  void add(const Eigen::MatrixXd& hom, const Eigen::VectorXd& upper, const std::vector<int>& points);

  /// Adds the constraint lo ≤ gᵀy ≤ hi (g: m values).
  void add(const double* g, double lo, double hi);

  /// Moves the box (the first m constraints) to half-width `radius` around the centre.
  void set_radius(double radius);

  /// Dual simplex iterations until every constraint holds (to 1e-11 of its normal's length). False if it fails (no
  /// limiting multiplier: the constraints look infeasible, which rounding alone can cause, or too many iterations).
  bool solve();

  Eigen::VectorXd solution() const { return y_; }

 private:
  /// B⁻¹ from scratch, and the multipliers and primal point from it (rounding in the updates does not accumulate).
  void refactor();
  void update_primal();

  int m_, count_ = 0, since_refactor_ = 0;
  Eigen::VectorXd c_, centre_, lambda_, y_;
  Eigen::MatrixXd g_, binv_;  // constraints (m by capacity, one per column); B⁻¹
  std::vector<double> lo_, hi_, norm_;
  std::vector<char> in_basis_, upper_side_;  // per constraint; per basis position: at its upper bound
  std::vector<int> basic_;                   // the constraint at each basis position
};

}  // namespace hyperskin::detail
