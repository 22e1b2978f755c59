#pragma once
/// @file row_lp.h
/// One row LP of Step 3 (Chan et al.'s MVES, simplex.h): the best cᵀy over a row y of the barycentric map X,
/// subject to 0 ≤ ũ_iᵀy ≤ s_i for every point i, solved by cutting planes: solve on a working set (the seed points
/// first), bring in the most violated points (of the nearest to the moving facets, when the caller names them, and of
/// all points once those hold), and grow the box around the current row whenever the answer touches it. The LPs themselves go to the dense dual simplex (dense_lp.h), with Clp (clp_row_lp.h) as the fallback.

#include <hyperskin/simplex.h>

#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

/// Which solver takes the row LPs: the dense one with Clp as its fallback (what min_volume_simplex uses), or Clp
/// alone (for the tests, which check that both reach the same simplices).
enum class RowLpSolver { dense, clp };

/// Points per parallel block where the simplex's code goes over all N points (at 200 000 points, each such pass
/// reads 66 MB: it is memory-bound, and two threads read faster than one).
constexpr int kPointBlock = 16384;

/// The points' constraints as the cutting planes see them.
struct RowConstraints {
  const Eigen::MatrixXd& hom;    ///< (d+1) by N homogeneous points ũ_i = [u_i; 1]
  const Eigen::VectorXd& upper;  ///< N upper bounds s_i (the two barycentric coordinates that the row moves, summed)
  /// Groups of points checked in turn in every round, each only once none in the groups before it is violated, and
  /// all N last (nested sets of the points nearest to the two facets that move: the ones an answer violates first).
  /// Empty: all N every round.
  const std::vector<std::vector<int>>& nearest;
};

/// Solves one row LP (see the file comment): 0 ≤ ũ_iᵀy ≤ s_i for every point.
/// @param[in]  objective  c (d+1), maximised
/// @param[in]  current    the current row (feasible)
/// @param[in]  seed       the first working set
/// @param[out] answer     the optimal row
/// @return false if every solver failed (the caller keeps the current row)
bool solve_row_lp(RowLpSolver solver, const RowConstraints& constraints, const Eigen::VectorXd& objective,
                  const Eigen::VectorXd& current, const std::vector<int>& seed, Eigen::VectorXd& answer);

/// min_volume_simplex (simplex.h) with the row LPs' solver chosen.
SimplexResult min_volume_simplex_using(RowLpSolver solver, const Eigen::MatrixXd& points,
                                       const SimplexOptions& options, const ProgressCallback& progress);
/// The same for points given in homogeneous form: hom is (d+1) by N, [points; 1] (its last row all ones).
SimplexResult min_volume_simplex_of(RowLpSolver solver, const Eigen::MatrixXd& hom, const SimplexOptions& options,
                                    const ProgressCallback& progress);

}  // namespace hyperskin::detail
