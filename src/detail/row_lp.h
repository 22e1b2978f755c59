#pragma once
/// @file row_lp.h
/// One row LP of Step 3 (Chan et al.'s MVES, simplex.h): the best cᵀy over a row y of the barycentric map X,
/// subject to 0 ≤ ũ_iᵀy ≤ s_i for every point i, solved by cutting planes: solve on a working set (the seed points
/// first), bring in the most violated of all points, and grow the box around the current row whenever the answer
/// touches it. The LPs themselves go to the dense dual simplex (dense_lp.h), with Clp (clp_row_lp.h) as the fallback.

#include <hyperskin/simplex.h>

#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

/// Which solver takes the row LPs: the dense one with Clp as its fallback (what min_volume_simplex uses), or Clp
/// alone (for the tests, which check that both reach the same simplices).
enum class RowLpSolver { dense, clp };

/// Solves one row LP.
/// @param[in]  hom        (d+1) by N homogeneous points [u; 1]
/// @param[in]  upper      N upper bounds s_i (the points' two barycentric coordinates that the row moves, summed)
/// @param[in]  objective  c (d+1), maximised
/// @param[in]  current    the current row (feasible)
/// @param[in]  seed       the first working set
/// @param[out] answer     the optimal row
/// @return false if every solver failed (the caller keeps the current row)
bool solve_row_lp(RowLpSolver solver, const Eigen::MatrixXd& hom, const Eigen::VectorXd& upper,
                  const Eigen::VectorXd& objective, const Eigen::VectorXd& current, const std::vector<int>& seed,
                  Eigen::VectorXd& answer);

/// min_volume_simplex (simplex.h) with the row LPs' solver chosen.
SimplexResult min_volume_simplex_using(RowLpSolver solver, const Eigen::MatrixXd& points,
                                       const SimplexOptions& options, const ProgressCallback& progress);

}  // namespace hyperskin::detail
