#pragma once
/// @file simplex.h
/// Step 3 of the method: the minimum-volume simplex enclosing the vertices' points on the flat. Its corners are the
/// handles, the points' barycentric coordinates the weights (≥ 0, summing to 1).
///
/// Solver: the cyclic row-wise linear programs of Chan, Chi, Huang, Ma (IEEE TSP 2009, "MVES"): with the simplex
/// written as barycentric map w = X [u; 1], |det X| is linear in each row of X, so maximising it over one row with
/// the others fixed is a linear program with d + 1 unknowns and one two-sided constraint per point. Each LP runs on a
/// small working set of the points nearest the facets it moves (cutting planes: a point violated by the LP's answer
/// joins the set and the LP is re-solved), so the cost grows with N only through O(N·d) feasibility checks.
/// The LPs are solved with a dense dual simplex method of our own (they have only H unknowns), with COIN-OR Clp as
/// the fallback wherever it fails.

#include <hyperskin/options.h>
#include <hyperskin/progress.h>
#include <hyperskin/types.h>

namespace hyperskin {

struct SimplexOptions {
  /// Most sweeps over all rows. The error does not depend on it (any enclosing simplex reproduces the flat); more
  /// sweeps only shrink the simplex, i.e. make the weights sparser. For H ≤ joint_max_handles the joint steps finish
  /// the job.
  int max_sweeps = 3;
  /// Stop when a sweep shrinks the volume by less than this fraction.
  double relative_tolerance = 1e-3;
  /// Points per facet in the initial working set of each LP (the nearest to the facet).
  int working_set = 64;
  /// Most joint steps after the sweeps: sequential LPs over all facets at once, which escape the points where the
  /// two-facet row LPs stall (on the cylinder's true weights the sweeps alone stop at 1.01 × the true volume, the
  /// joint steps reach it). Each is an LP with H² unknowns, so they run only for H ≤ joint_max_handles. 0 = none.
  int joint_steps = 50;
  /// Largest H for which the joint steps run (one step takes a hundredth of a second at H = 4, but tens of seconds
  /// at H = 30).
  int joint_max_handles = 12;
  /// Coarse to fine: with more than twice this many points, start from the minimum-volume simplex of max(this many,
  /// N/10) points spread over the index range (grown to enclose all), found the same way (so 200 000 points go
  /// through 20 000 and 2000). 0 = off.
  int subsample_points = 2000;
  /// Stop at the innermost coarse level (subsample_points): its simplex, grown to enclose every point, with no sweeps
  /// or joint steps on the levels above it (any enclosing simplex reproduces the flat; it is only less sparse). fit()
  /// sets it for a rigid refinement, which takes from Step 3 only a start (see ClosestFlatOptions::coarse_only): Step 3
  /// 0.11, 0.05 and 0.21 s shorter there. No effect without a coarse level. (Not for dense fits: on horse-gallop H=30
  /// the same error, but the mean largest weight 0.314 instead of 0.355.)
  bool coarse_only = false;
};

/// The declarations of SimplexOptions (options.h).
inline constexpr std::array kSimplexOptions = {
    declare("simplex_max_sweeps", &SimplexOptions::max_sweeps, OptionGroup::solver, closed(0, 100000),
            "Step 3: most sweeps of the row LPs"),
    declare("simplex_tol", &SimplexOptions::relative_tolerance, OptionGroup::solver, open(0, 1),
            "Step 3: stop when a sweep shrinks the volume by less than this fraction"),
    declare("simplex_working_set", &SimplexOptions::working_set, OptionGroup::solver, closed(1),
            "Step 3: points per facet in each row LP's first working set"),
    declare("simplex_joint_steps", &SimplexOptions::joint_steps, OptionGroup::solver, closed(0, 100000),
            "Step 3: most joint LP steps over all facets after the sweeps (0 = none)"),
    declare("simplex_joint_max_handles", &SimplexOptions::joint_max_handles, OptionGroup::solver, closed(2),
            "Step 3: the joint steps run only for H up to this (each costs seconds at H = 30)"),
    declare("simplex_coarse", &SimplexOptions::subsample_points, OptionGroup::solver, closed(0),
            "Step 3: with more than twice this many vertices, start from the simplex of a subset (0 = off)"),
    declare("simplex_coarse_only", &SimplexOptions::coarse_only, OptionGroup::solver, any_value(),
            "Step 3: the innermost coarse level's simplex, grown to enclose every vertex, with no sweeps on all of "
            "them; always with --rigid"),
};
constexpr const auto& declarations(std::type_identity<SimplexOptions>) { return kSimplexOptions; }
static_assert(field_count<SimplexOptions>() == kSimplexOptions.size(),
              "every field of SimplexOptions needs a declaration");

struct SimplexResult {
  Eigen::MatrixXd corners;          ///< d by (d+1): the simplex corners
  Eigen::MatrixXd weights;          ///< N by (d+1): barycentric coordinates of the points (≥ 0, rows sum to 1)
  int sweeps = 0;                   ///< sweeps run
  int joint_steps = 0;              ///< joint steps accepted
  double initial_volume_ratio = 1;  ///< volume of the final simplex / volume of the starting simplex
};

/// Minimum-volume simplex enclosing the points.
/// @param[in] points  d by N, d ≥ 1, the points must span R^d (affinely)
/// @throws Error(InvalidInput) if the points do not span R^d.
SimplexResult min_volume_simplex(const Eigen::MatrixXd& points, const SimplexOptions& options = {},
                                 const ProgressCallback& progress = {});

/// Step 3 on the result of Step 2: the handles and weights of the minimum-volume simplex around the vertices'
/// affine coordinates on the flat.
/// @param[in] flat    12P by H: the flat's H points (columns)
/// @param[in] coords  H by N: the vertices' affine coordinates (columns sum to 1)
/// @return Rig with N by H weights and 12P by H transforms. Where the points span fewer than H − 1 dimensions the
///         spare handles get zero weight everywhere.
Rig simplex_rig(const Eigen::MatrixXd& flat, const Eigen::MatrixXd& coords, const SimplexOptions& options = {},
                const ProgressCallback& progress = {});

}  // namespace hyperskin
