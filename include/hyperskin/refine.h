#pragma once
/// @file refine.h
/// After Step 3: refinement of the whole rig by block-coordinate descent on the skinning error
///   E(W, T, V) = Σ_i |Σ_j W(i,j) T_j v̄_i − v'_i|²  (+ λ_s Σ_{edges ik} |W(i,:) − W(k,:)|²  with smoothness).
/// Step 3's rig reproduces the flat exactly; leaving the flat lowers the error further. Each pass solves exactly, in
/// turn, for
///   1. the transforms given the weights: one linear least-squares problem (the global step of Step 2), or with
///      `rigid`, one weighted Procrustes problem per handle and pose, handle by handle (as in Dem Bones / SSDR);
///   2. the weights given the transforms: per vertex, a small quadratic program over the simplex (W ≥ 0, rows sum to
///      1), with at most K non-zeros when max_influences = K; with smoothness, vertices are updated colour by colour
///      (a greedy colouring of the mesh graph), so that each update sees its neighbours' latest weights;
///   3. with `solve_rest`, every vertex's rest position given the weights and transforms (a 3 by 3 solve).
/// Every step is an exact minimisation of the same objective (the weight step always includes the current weights'
/// support among its candidates), so no pass can raise it. After each pass an extrapolated state (the pass's change,
/// lengthened by an adaptive factor, projected back onto the constraints) replaces the pass's result when its
/// objective is lower, as in Step 2.
/// With max_influences = K, the first half of the passes place the handles without the limit (a sparse limit
/// from the start locks the handles in early), then the limit applies; each phase is monotone on its own.

#include <hyperskin/progress.h>
#include <hyperskin/types.h>

namespace hyperskin {

struct RefineOptions {
  /// Most passes (with max_influences: both phases together). 0 = no refinement (then max_influences, rigid and
  /// solve_rest must be off). The dense affine refinement stops after a pass or two (Step 3 is already close to its
  /// fixed point); the rigid one uses them all. Range [0, 100000].
  int max_iterations = 100;
  /// Stop when a pass lowers the objective by less than this fraction of itself. Range [0, 1).
  double relative_tolerance = 1e-3;
  /// K: at most K non-zero weights per vertex (engines take 4 or 8). 0 = no limit. Range [0, H]. The first
  /// max_iterations / 2 passes (or fewer, if they converge) run without the limit, to place the handles; then the
  /// weights are limited to K, from the better of the current transforms and rigid motions re-fitted to the clusters
  /// of each vertex's largest weight (affine K=4 on horse-gallop H=30: 1.10 against 3.0 without that start). Measured
  /// on horse-gallop H=30 rigid K=4 after 100 passes: E_RMS 1.165 against 1.27 with the limit from the start (and no
  /// extrapolation); pcow H=18 after 50 passes: 5.41 against 5.68.
  int max_influences = 0;
  /// Every handle transform a rotation plus a translation in every pose. The start is not the polar decomposition of
  /// Step 3's transforms (its corners are extrapolated points of the flat, far from any rigid motion: measured on
  /// horse-gallop H=30, K=4, E_RMS 116 at the start and 9.3 after 30 passes) but the best of three: that, and rigid
  /// motions fitted to clusters of vertices (seeded by each vertex's largest weight, or by farthest-point sampling of
  /// the trajectories and Lloyd iterations), improved by k-means rounds with rigid motions (cluster_rounds): E_RMS 2.0
  /// at the start with dense weights (horse-gallop H=30), 0.67 after 50 dense passes, 1.165 after 50 more with K=4.
  bool rigid = false;
  /// λ ≥ 0, the weight of the Laplacian smoothness term over the mesh edges. λ = 1 makes a jump of 1 in one weight
  /// across one edge cost as much as an E_RMS of 1 at one vertex. Its effect depends on the error level: on a synthetic
  /// tube with E_RMS 8.6, λ = 10 barely changes the weights and λ = 1000 halves their roughness (Σ_edges |ΔW|²) for a 6
  /// % higher error.
  double smoothness = 0;
  /// With rigid: rounds of k-means with rigid motions that place the handles before the refinement (each vertex
  /// joins the handle whose motion fits its trajectory best). Range [0, 100000].
  int cluster_rounds = 20;
  /// Re-estimate the rest positions too (the rig then carries its own rest positions, Rig::rest).
  bool solve_rest = false;
};

struct RefineResult {
  Rig rig;  ///< refined; rig.rest is set when solve_rest
  /// The objective after each pass; entry 0 is the start (for rigid: after projecting onto rotations). Squared
  /// error in the animation's units, plus the smoothness term when λ > 0.
  std::vector<double> history;
  /// With max_influences: the objective after each pass that placed the handles without the limit, entry 0 their
  /// start. Empty otherwise.
  std::vector<double> placement_history;
  int iterations = 0;          ///< passes run
  bool stopped_early = false;  ///< the progress callback asked to stop
};

/// Refines a rig (see the file comment).
/// @param[in] animation  N vertices, F faces (for smoothness), P poses
/// @param[in] start      N by H weights (≥ 0, rows summing to 1), 12P by H transforms; start.rest may be set
/// @param[in] progress   optional; receives one event per pass (error = E_RMS of the reconstruction)
/// @throws Error(InvalidArgument) for options out of range or sizes that disagree.
RefineResult refine_rig(const Animation& animation, const Rig& start, const RefineOptions& options = {},
                        const ProgressCallback& progress = {});

/// The weights given the transforms alone (step 2 of a pass, without smoothness): per vertex the weights with at most
/// max_influences non-zeros (0 = any) minimising the skinning error, starting from (and never worse than) `weights`.
/// @param[in]     rest        N by 3 rest positions
/// @param[in]     poses       3P by N deformed positions
/// @param[in]     transforms  12P by H
/// @param[in,out] weights     N by H, feasible on entry (≥ 0, rows sum to 1)
void solve_weights(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& transforms,
                   int max_influences, Eigen::MatrixXd& weights);

/// The closest rotation to a 3 by 3 matrix (polar decomposition by SVD; det = +1).
Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& m);

}  // namespace hyperskin
