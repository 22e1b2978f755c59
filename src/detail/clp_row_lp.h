#pragma once
/// @file clp_row_lp.h
/// Step 3's row LPs with COIN-OR Clp: the fallback wherever the dense solver (dense_lp.h) fails, with the same
/// interface for cutting_planes (row_lp.h): maximise cᵀy over y ∈ R^m subject to a box around a feasible point and the
/// rows that add() brings in.

#include <ClpSimplex.hpp>
#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

class ClpRowLp {
 public:
  /// @param[in] objective  c (m)
  /// @param[in] centre     the box centre (a feasible point), radius its half-width
  ClpRowLp(const Eigen::VectorXd& objective, const Eigen::VectorXd& centre, double radius);

  /// Adds 0 ≤ hom.col(i)ᵀy ≤ upper(i) for every listed point, in one batch.
  void add(const Eigen::MatrixXd& hom, const Eigen::VectorXd& upper, const std::vector<int>& points);

  /// Moves the box to half-width `radius` around the centre.
  void set_radius(double radius);

  /// Clp's dual simplex; false unless it reports an optimum.
  bool solve();

  Eigen::VectorXd solution() const { return Eigen::Map<const Eigen::VectorXd>(lp_.getColSolution(), m_); }

 private:
  ClpSimplex lp_;
  int m_;
  Eigen::VectorXd centre_;
};

}  // namespace hyperskin::detail
