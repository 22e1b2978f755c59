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
/// support among its candidates), so no pass can raise it. Passes are accelerated, never at the cost of monotonicity:
/// where the weights are unlimited and the transforms rigid (and while the handles are placed before a limit K) by
/// Anderson acceleration of the transforms (the weights solved for the accelerated transforms, kept where the
/// objective falls below the last state's, else the pass's own), elsewhere by extrapolation (the pass's change
/// lengthened by an adaptive factor and projected back onto the constraints, kept where it beats the pass).
/// With max_influences = K, the first quarter of the passes place the handles without the limit (a sparse limit
/// from the start locks the handles in early), then the limit applies; each phase is monotone on its own. In the
/// limited phase the K handles of every vertex are chosen on its first 5 passes and every fifth one after them; the
/// passes between keep each vertex's support and solve its weights on it (a choice costs a dozen QPs per vertex;
/// re-solving on the support one small one). After the first 5, the stop compares whole periods: the passes end where
/// the 5 since the last choice lowered the objective by less than 5 × relative_tolerance of itself (the passes that
/// keep the supports converge towards the best rig on them, so one of them gaining little says nothing of the next
/// choice). Measured (median of 3, 2 threads) against every third pass with the stop pass by pass: horse-gallop H=30
/// `--rigid -K 4` E_RMS 1.117 against 1.130, `-K 8` 0.7502 against 0.7526, pcow H=18 `-K 4` 5.257 against 5.351,
/// in 89–113 % of the time (the bench, median of 3: pcow `-K 4` in 124–142 %, its 85 passes against 60).

#include <hyperskin/options.h>
#include <hyperskin/progress.h>
#include <hyperskin/types.h>

namespace hyperskin {

struct RefineOptions {
  /// Most passes (with max_influences: both phases together). 0 = no refinement (then max_influences, rigid,
  /// smoothness and solve_rest must be off). The dense affine refinement stops after a pass or two (Step 3 is already
  /// close to its fixed point); the rigid one mostly uses them all.
  int max_iterations = 100;
  /// Stop when a pass lowers the objective by less than this fraction of itself. The passes also stop (or do not
  /// start) once the objective is that of an exact fit: an RMS distance per coordinate below 1e-9 of the rest pose's
  /// bounding-box diagonal (E_RMS 2e-6).
  double relative_tolerance = 1e-3;
  /// K: at most K non-zero weights per vertex (engines take 4 or 8). 0, or K ≥ H, = no limit. The first
  /// max_iterations / 4 passes (or fewer, if they converge) run without the limit, to place the handles (a limit from
  /// the start locks them in early); then the weights are limited to K, from the better of the current transforms and
  /// rigid motions re-fitted to the clusters of each vertex's largest weight.
  int max_influences = 0;
  /// Every handle transform a rotation plus a translation in every pose. The start is the best of three: rigid points
  /// of Step 3's flat, found from its corners by damped Gauss–Newton (Step 3's corners are extrapolated points of
  /// the flat, often far from any rigid motion; when the animation is rigid, the true bones are rigid points of the
  /// flat), and rigid motions fitted to clusters of vertices (seeded by each vertex's largest weight, or by
  /// farthest-point sampling of the trajectories and Lloyd iterations), improved by k-means rounds with rigid motions
  /// (cluster_rounds).
  bool rigid = false;
  /// λ, the weight of the Laplacian smoothness term over the mesh edges. λ = 1 makes a jump of 1 in one weight across
  /// one edge cost as much as an E_RMS of 1 at one vertex, so its effect depends on the error level (try 10 to 1000).
  double smoothness = 0;
  /// With rigid: rounds of k-means with rigid motions that place the handles before the refinement (each vertex
  /// joins the handle whose motion fits its trajectory best).
  int cluster_rounds = 20;
  /// Re-estimate the rest positions too (the rig then carries its own rest positions, Rig::rest).
  bool solve_rest = false;
  /// On small problems (N·3P·H ≤ 2·10⁶, at most 1200 motion unknowns: 6HP rigid, 12HP affine) where the passes end
  /// short of an exact fit: at most this many Gauss–Newton steps on the transforms and the weights together
  /// (detail/rig_newton.h; damped, each kept only where it lowers the objective; they stop when one gains less than
  /// relative_tolerance, or three together less than 20 %, or 5 % within E_RMS 0.02 of an exact fit). The passes
  /// alternate between the transforms and the weights and crawl where the two are strongly coupled (few poses, several
  /// pieces). Not with smoothness or solve_rest. 0 = none.
  int newton_steps = 60;
  /// fit() only (refine_rig does not read it): an affine fit (not rigid; dense or with max_influences) of a small
  /// problem whose rig is not exact is refined once more from the rigid refinement of Step 3's rig, and the better rig
  /// is kept (an exact rigid rig whose affine fit ended in a poor basin comes back so; fit.cpp: refine_from_rigid).
  /// This turns that off. Not with smoothness or solve_rest.
  bool no_rigid_retry = false;
  /// fit() only: a dense affine fit (not rigid, no max_influences) of a small problem with few poses (4H ≥ 3P,
  /// H < 3P) whose rig is still not exact after the retry above is retried through one handle more (fit.cpp:
  /// through_one_more_handle): where the flat of H + 1 handles (Steps 1 and 2, without the extra starts and with at
  /// most 100 iterations) is at most half the E_RMS of the fit's flat of H, the fit of H + 1 handles with the same
  /// options, and where that is exact (E_RMS below 1e-3), each of its handles left out in turn (the weights
  /// renormalised), one refinement pass from each, and the full refinement from the two best; the better rig is
  /// kept. Where the poses are too few to show the bone count, the fit of H + 1 handles can be exact where that of H
  /// is not, and an exact rig of H can come back from it. This turns that off. Not with smoothness or solve_rest.
  bool no_extra_handle_retry = false;
  /// fit() only: a rigid fit (with or without max_influences) of a small problem with few poses (4H ≥ 3P) whose rig is
  /// not exact, and whose error does not look like noise's (the best half of the vertices carry less than 15 % of it,
  /// or it is below half its flat's E_RMS), is retried from the dense affine fit (fit.cpp: refine_from_affine): the fit
  /// of H handles without rigid and max_influences, with all of Step 2's starts (no rigid_starts, coarse_only or
  /// no_extra_starts; its retry from a rigid rig above, not the searches over handle counts; the other options as
  /// given), and where that is exact (E_RMS below 1e-3), the refinement with the fit's options from its rig; the better
  /// rig is kept. A rigid fit's Step 2 lacks the dense fit's longer iterations (and has its start from the mesh's
  /// pieces only where that is exact), and where the poses are too few to show the bone count its refinement can stall
  /// where the dense fit's rig leads to an exact rigid one. This turns that off. Not with smoothness or solve_rest, nor
  /// with 3P + 1 handles.
  bool no_affine_retry = false;
};

/// The declarations of RefineOptions (options.h).
inline constexpr std::array kRefineOptions = {
    declare("refine_iters", &RefineOptions::max_iterations, OptionGroup::solver, closed(0, 100000),
            "Refinement: most passes after Step 3 (0 = none: Step 3's rig, as in the paper)"),
    declare("refine_tol", &RefineOptions::relative_tolerance, OptionGroup::solver, right_open(0, 1),
            "Refinement: stop when a pass lowers the error by less than this fraction (with a limit K: when the 5 "
            "passes since the supports were last chosen lower it by less than 5 times it)"),
    declare("max_influences", &RefineOptions::max_influences, OptionGroup::engine, closed(0),
            "At most K non-zero weights per vertex (game engines take 4 or 8; 0 or K >= H: no limit)"),
    declare("rigid", &RefineOptions::rigid, OptionGroup::engine, any_value(),
            "Every handle transform a rotation + translation in every pose (what glTF and engines play)"),
    declare("smooth", &RefineOptions::smoothness, OptionGroup::engine, closed(0),
            "Weight of the Laplacian smoothness of the weights over the mesh edges (1 = a weight jump of 1 across an "
            "edge costs an E_RMS of 1 at a vertex; try 10 to 1000)"),
    declare("cluster_rounds", &RefineOptions::cluster_rounds, OptionGroup::solver, closed(0, 100000),
            "Refinement with --rigid: rounds of k-means with rigid motions that place the handles first"),
    declare("solve_rest", &RefineOptions::solve_rest, OptionGroup::engine, any_value(),
            "Re-estimate the rest positions too; the rig then carries its own rest.npy (N x 3)"),
    declare("refine_newton", &RefineOptions::newton_steps, OptionGroup::solver, closed(0, 1000),
            "Refinement on small problems (N x 3P x H <= 2e6, at most 1200 transform unknowns): most Gauss-Newton "
            "steps on the transforms and weights together after the passes, where the fit is not exact (0 = none)"),
    declare("no_rigid_retry", &RefineOptions::no_rigid_retry, OptionGroup::solver, any_value(),
            "Refinement on small problems (N x 3P x H <= 2e6) whose affine rig is not exact: no second refinement "
            "from a rigid rig (faster there, less robust; without --rigid only)"),
    declare("no_extra_handle_retry", &RefineOptions::no_extra_handle_retry, OptionGroup::solver, any_value(),
            "Refinement on small problems (N x 3P x H <= 2e6) with 4H >= 3P whose affine rig is not exact: no retry "
            "through a fit of H + 1 handles with one then left out (faster there, less robust; dense weights only: "
            "without --rigid and -K)"),
    declare("no_affine_retry", &RefineOptions::no_affine_retry, OptionGroup::solver, any_value(),
            "Refinement with --rigid on small problems (N x 3P x H <= 2e6) with 4H >= 3P whose rig is not exact: no "
            "retry from the dense affine fit (faster there, less robust)"),
};
constexpr const auto& declarations(std::type_identity<RefineOptions>) { return kRefineOptions; }
static_assert(field_count<RefineOptions>() == kRefineOptions.size(), "every field of RefineOptions needs a declaration");

/// Checks every option against its declared range, and that rigid, max_influences, smoothness and solve_rest come
/// with refinement passes (max_iterations > 0), since only the refinement applies them.
/// @throws Error::about_options naming the options.
void validate(const RefineOptions& options);

struct RefineResult {
  Rig rig;  ///< refined; rig.rest is set when solve_rest
  /// The objective after each pass; entry 0 is the start (for rigid: after projecting onto rotations). Squared
  /// error in the animation's units, plus the smoothness term when λ > 0.
  std::vector<double> history;
  /// With max_influences: the objective after each pass that placed the handles without the limit, entry 0 their
  /// start. Empty otherwise.
  std::vector<double> placement_history;
  /// The objective after each Gauss–Newton step that followed the passes (RefineOptions::newton_steps).
  std::vector<double> newton_history;
  int iterations = 0;          ///< passes run
  bool stopped_early = false;  ///< the progress callback asked to stop
};

/// Refines a rig (see the file comment).
/// @param[in] animation  N vertices, F faces (for smoothness), P poses
/// @param[in] start      N by H weights (≥ 0, rows summing to 1), 12P by H transforms; start.rest may be set
/// @param[in] progress   optional; receives one event per pass (error = E_RMS of the reconstruction)
/// @param[in] clusters   optional, with rigid: the k-means that the start from spread clusters would run (the same
///                       seeds, options.cluster_rounds rounds; fit() hands over Step 2's), taken over instead. Ignored
///                       where its rounds or sizes differ.
/// @throws Error::about_options for options that validate() refuses; Error(InvalidArgument) for sizes that disagree.
RefineResult refine_rig(const Animation& animation, const Rig& start, const RefineOptions& options = {},
                        const ProgressCallback& progress = {}, const RigidClusters* clusters = nullptr);

/// The weights given the transforms alone (step 2 of a pass, without smoothness): per vertex the weights with at most
/// max_influences non-zeros (0 = any) minimising the skinning error, starting from (and never worse than) `weights`.
/// @param[in]     rest        N by 3 rest positions
/// @param[in]     poses       3P by N deformed positions
/// @param[in]     transforms  12P by H
/// @param[in,out] weights     N by H, feasible on entry (≥ 0, rows sum to 1)
void solve_weights(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& transforms,
                   int max_influences, Eigen::MatrixXd& weights);

/// The affine transforms given the weights alone (step 1 of a pass, without rigid): the least-squares transforms for
/// these weights (solved about the rest pose's bounding-box centre, so that coordinates far from the origin stay well
/// conditioned).
/// @param[in] rest     N by 3 rest positions
/// @param[in] poses    3P by N deformed positions
/// @param[in] weights  N by H
/// @return 12P by H transforms (the Rig layout)
Eigen::MatrixXd solve_transforms(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses,
                                 const Eigen::MatrixXd& weights);

/// The closest rotation to a 3 by 3 matrix (its polar factor by Newton's iteration where det > 0, else by SVD;
/// det = +1).
Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& m);

}  // namespace hyperskin
