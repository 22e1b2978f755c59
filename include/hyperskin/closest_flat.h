#pragma once
/// @file closest_flat.h
/// Step 2 of the method: the (H−1)-dimensional flat in R^{12P} closest to every vertex's 3P-dimensional flat of
/// transforms that map its rest position to its deformed positions.
///
/// The flat is the affine hull of H points, the columns of W (12P by H). A vertex with affine coordinates z_i
/// (1ᵀz_i = 1) on the flat has transform W z_i, and the energy is the skinning error with unconstrained weights:
///   E(W, z) = Σ_i ω_i |V̄_i W z_i − v'_i|²,   V̄_i = I_{3P} ⊗ v̄_iᵀ  (3P by 12P),   v'_i ∈ R^{3P}.
/// The paper minimises it by alternating the exact local step (every z_i by a KKT solve) and the exact global step (W
/// from one 4H by 4H system with 3P right-hand sides). By default hyperskin instead minimises the variable-projection
/// energy E(W) = min_z E(W, z) by L-BFGS: every iteration still costs one local step and one global-step assembly (its
/// gradient), but it learns the curvature that couples W and z, which the alternation crawls along.

#include <hyperskin/progress.h>
#include <hyperskin/types.h>

namespace hyperskin {

struct ClosestFlatOptions {
  /// Fraction of vertices (those with the lowest Step-1 residual) whose transforms seed the PCA start. 0 = automatic:
  /// several fractions are tried and the start with the lowest energy after a few iterations is kept. Range [0, 1].
  double start_fraction = 0.0;
  /// Iterations run from each candidate start in the automatic choice. Range [0, 100].
  int start_trial_iterations = 4;
  /// Most local/global iterations. Range [0, 100000].
  int max_iterations = 300;
  /// Stop when the energy falls by less than this fraction of itself over `tolerance_window` iterations (the default
  /// stops once an iteration gains less than about 0.5 %). Smaller values keep going for a lower error: with L-BFGS
  /// the energy still falls steadily long after this on meshes with few poses (cat-poses H=25: E_RMS 0.045 at the
  /// default in 0.7 s of Step 2, 0.037 at 2e-2 in 1.2 s), where the alternation had long stalled.
  double relative_tolerance = 5e-2;
  int tolerance_window = 10;  ///< see relative_tolerance. Range [1, 100].
  /// Weight each vertex by the smallest singular value of its H by H matrix Q_i = A_iᵀA_i (the authors' ssv:weighted
  /// strategy), so that poorly determined vertices count less while the flat is far off. Off by default: measured on
  /// horse-gallop H=30 (E_RMS 0.105 unweighted vs 0.115 weighted after 150 iterations) and cat-poses H=25 (0.098 vs
  /// 0.130 after 100), the plain energy converges faster to a lower error.
  bool weight_by_min_singular = false;
  /// With weight_by_min_singular: after the weighted iteration converges, continue with ω_i = 1 (the true
  /// reconstruction error) until it converges too.
  bool unweighted_finish = true;
  /// Re-normalise W's columns to unit distance from their centroid after every global step (keeps it conditioned).
  bool normalize_columns = true;
  /// L-BFGS (Nocedal 1980) on the unweighted energy over this many past iterations, preconditioned by the global
  /// step, so that with no history its step is the alternation's. 0 = the alternation (with `extrapolate` or
  /// `anderson_depth`), which the weighted phase always uses. Measured against the extrapolated alternation (E_RMS of
  /// the rig, both at relative_tolerance 2e-2): horse-gallop H=30 0.086 against 0.109, cat-poses H=25 0.037 against
  /// 0.080, pcow H=18 2.034 against 2.088. Range [0, 100].
  int lbfgs_memory = 5;
  /// With lbfgs_memory = 0: try a longer step W_old + s·(W_new − W_old) (s > 1, adapted) after every global step;
  /// keep it if it lowers the energy. Same fixed points as the plain alternation, many fewer iterations.
  bool extrapolate = true;
  /// With lbfgs_memory = 0: Anderson acceleration (Walker and Ni 2011) over this many past iterations, instead of the
  /// extrapolation. Each iteration tries the combination of the last global steps that best cancels their changes, and
  /// keeps it only if it lowers the energy (else the plain step, and the history restarts). 0 = off (then
  /// `extrapolate` applies). Measured with depth 6 against the extrapolation (E_RMS of the rig, previous release) it
  /// gives horse-gallop H=30 0.0945 against 0.1091 and pcow H=18 2.051 against 2.088, but cat-poses H=25 0.141
  /// against 0.092, horse-gallop H=10 2.022 against 1.977 and the cube H=8 0.074 against 0.0011. Range [0, 50].
  int anderson_depth = 0;
  /// Coarse to fine: with more than twice this many vertices, first converge (start choice included) on a subset,
  /// then continue on all of them from that flat. The subset has max(this many, N/10) vertices picked by stratified
  /// sampling, more with few poses (see coarse_vertices), and a coarse level of its own by the same rule, so a huge
  /// mesh goes through several (200 000 → 20 000 → 2000 vertices). 0 = off. Range [0, inf).
  int subsample_vertices = 2000;
};

struct ClosestFlatResult {
  Eigen::MatrixXd flat;         ///< 12P by H: W, the H points whose affine hull is the flat
  Eigen::MatrixXd coords;       ///< H by N: z_i, every vertex's affine coordinates on the flat (columns sum to 1)
  double squared_error = 0;     ///< Σ_i |V̄_i W z_i − v'_i|² (unweighted)
  int iterations = 0;           ///< local/global iterations run on all vertices (after the start)
  int coarse_iterations = 0;    ///< iterations run on the coarse subset first (see subsample_vertices)
  double start_fraction = 0;    ///< the start fraction used
  std::vector<double> history;  ///< unweighted squared error after each iteration
  bool stopped_early = false;   ///< the progress callback asked to stop
};

/// The vertices of the first coarse level (see ClosestFlatOptions::subsample_vertices): max(count', N/10) indices
/// picked by stratified sampling, where count' = max(count, 48·P·H / (3P − H + 1)) so that the level has several times
/// more spare equations than the flat has unknowns; or none if it does not apply (count = 0, N ≤ 2·count', count' <
/// 20·H, or H > 3P: too few equations per vertex).
std::vector<int> coarse_vertices(int num_vertices, int num_poses, int count, int handles);

/// Step 2: PCA start from the best-fitted vertices' transforms, then the alternating iteration.
/// @param[in] animation           N vertices, P poses (the coordinates the rest of the fit uses)
/// @param[in] vertex_transforms   Step 1's 12P by M transforms and M residuals: M = N, or, when the coarse phase
///                                applies, M = N or the M vertices that coarse_vertices() names (then
///                                Step 1 need not run on the others)
/// @param[in] handles             H ≥ 1
/// @param[in] progress            optional; receives one event per iteration (error = E_RMS)
ClosestFlatResult fit_closest_flat(const Animation& animation, const Eigen::MatrixXd& vertex_transforms,
                                   const Eigen::VectorXd& vertex_errors, int handles,
                                   const ClosestFlatOptions& options = {}, const ProgressCallback& progress = {});

/// The local step alone: every vertex's optimal affine coordinates on the flat W and its squared error.
/// @param[in]  animation  N vertices, P poses
/// @param[in]  flat       12P by H
/// @param[out] coords     H by N
/// @param[out] errors     N squared errors |V̄_i W z_i − v'_i|²
void project_onto_flat(const Animation& animation, const Eigen::MatrixXd& flat, Eigen::MatrixXd& coords,
                       Eigen::VectorXd& errors);

}  // namespace hyperskin
