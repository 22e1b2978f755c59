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

#include <hyperskin/options.h>
#include <hyperskin/progress.h>
#include <hyperskin/types.h>

namespace hyperskin {

struct ClosestFlatOptions {
  /// Fraction of vertices (those with the lowest Step-1 residual) whose transforms seed the PCA start. 0 = automatic:
  /// several fractions are tried, and the flat through the rigid motions of clusters of the trajectories (k-means with
  /// rigid motions), and the start with the lowest energy after a few iterations is kept.
  double start_fraction = 0.0;
  /// Iterations run from each candidate start in the automatic choice.
  int start_trial_iterations = 4;
  /// Most iterations (on all vertices; the coarse levels have as many again each). Small problems may go on for up to
  /// 10 times as many more: see no_extra_starts.
  int max_iterations = 300;
  /// Stop when the energy falls by less than this fraction of itself over `tolerance_window` iterations (the default
  /// stops once an iteration gains less than about 0.5 %). Smaller values keep going for a lower error: with few poses
  /// the energy still falls steadily long after the default stops.
  double relative_tolerance = 5e-2;
  int tolerance_window = 10;  ///< see relative_tolerance
  /// L-BFGS (Nocedal 1980) on the energy over this many past iterations, preconditioned by the global step, so that
  /// with no history its step is the alternation's. 0 = the paper's plain alternation of local and global steps.
  int lbfgs_memory = 5;
  /// The authors' energy: weight each vertex by the smallest singular value of its H by H matrix Q_i = A_iᵀA_i (their
  /// ssv:weighted strategy), so that poorly determined vertices count less. These weights change with W, so this
  /// energy is minimised by the plain alternation (lbfgs_memory does not apply). Off by default: the plain energy is
  /// the reconstruction error itself, and reaches a lower one (bench/RESULTS.md). On in the "paper" preset (fit.h).
  bool weight_by_min_singular = false;
  /// Coarse to fine: with more than twice this many vertices, first converge (start choice included) on a subset,
  /// then continue on all of them from that flat. The subset has max(this many, N/10) vertices picked by stratified
  /// sampling, more with few poses (see coarse_vertices), and a coarse level of its own by the same rule, so a huge
  /// mesh goes through several (200 000 → 20 000 → 2000 vertices). 0 = off.
  int subsample_vertices = 2000;
  /// Reduced rows: iterate on the trajectories' top R principal directions (the left singular vectors of the 3P by N
  /// trajectories) instead of their 3P coordinates, R the fewest (at least 4H) whose left-out energy is at most
  /// this fraction squared of what any rig of H handles must leave out (its trajectories span at most 4H
  /// dimensions). The best flat inside their span is at most that energy worse than the full optimum: an E_RMS at
  /// most √(1 + tolerance²) times the full one's (1.00005 at the default). The directions come from the trajectories
  /// of the innermost coarse level's vertices (all of them without a coarse level, a stratified sample of 16384 beyond
  /// that); where that is not all, the energy left out over all vertices may be up to 4·tolerance² (else the full rows
  /// are used): an E_RMS at most √(1 + 4·tolerance²) times the full one's. Only where it can pay:
  /// 8H ≤ 3P ≤ 1024 and R ≤ 3P − 3P/4 (many poses, few dimensions in use: pcow, 204 poses and H = 18, has 612
  /// rows and R = 266). 0 = the full rows.
  double row_tolerance = 0.01;
  /// In the automatic choice (start_fraction 0), only the starts made of rigid motions: the rigid clusters of the
  /// trajectories and the blend structure; the PCA starts only where neither applies or where the trajectories do
  /// not rule out an exact rig (rigid_starts_need_pca, and trajectories that span fewer than 4H dimensions across a
  /// clear gap, as an exact rig's with joints: there the starts from the trajectories missed exact rigs that a PCA
  /// start finds). fit() sets it for a rigid
  /// refinement, which takes from the flat only its rigid points (Refiner::rotations_in_span) and the weights' largest
  /// entries: measured on horse-gallop H=30, pcow H=18 and cat-poses H=25 with `--rigid -K 4`, the same rigs in 0.05
  /// to 0.23 s less, and every exact-rig test passes with it even for dense fits (but horse-gallop's dense fit ends
  /// at E_RMS 0.0987 instead of 0.0933: its best start is a PCA one).
  bool rigid_starts = false;
  /// Stop at the innermost coarse level (subsample_vertices): iterate there only, then project every vertex onto that
  /// flat, with no iterations on the levels above it. fit() sets it for a rigid refinement, which takes from the flat
  /// only a start: measured on horse-gallop H=30, cat-poses H=25 and a 10008-vertex, 175-pose animation H=40 with
  /// `--rigid -K 4` (median of 3, with SimplexOptions::coarse_only), the same rigs with Step 2 0.14, 0.13 and 0.54 s
  /// shorter. Without a coarse level, it changes nothing by itself. (Not for dense fits: their error falls with the
  /// iterations on all vertices, horse-gallop H=30 0.098 → 0.0933.) With rigid_starts as well (a rigid refinement's
  /// Step 2), where the trajectories rule out an exact rig as far as rigid_starts tells (4H < 3P, and no fewer than
  /// 4H dimensions) and the best start is above E_RMS 0.05 (far from any exact rig), there are no iterations at all:
  /// the best start's flat, on every vertex (closest_flat.cpp, kStartsOnlyERms).
  bool coarse_only = false;
  /// Small problems (N·3P·H ≤ 2e6, no coarse level) where no start is exact get more chances in the automatic
  /// choice (fit_closest_flat): on a mesh of several pieces whose every vertex is in a face, where Step 1's transforms
  /// of all vertices are given, a start from the pieces' flats fitted apart (with rigid_starts only where it is
  /// exact); a start from a short rigid refinement of the rigid clusters; a race of the starts past their trial
  /// iterations where the rows are not reduced (the better half goes on for as many iterations again as it has had,
  /// until the better half is two),
  /// and the iterations from the runner-up start as well; and without rigid_starts, where the
  /// iterations and their Gauss–Newton steps end above E_RMS 1e-3 but below 0.5, more iterations under a longer
  /// window (until the energy falls by less than 1 % over 100 of them, at most 10 × max_iterations), where few-pose
  /// exact rigs cross plateaus, then the steps again. This turns them off. (fit() turns it on for a second fit where
  /// the start from the short rigid refinement, or in a rigid fit the pieces' start, won and the rig is not exact,
  /// and keeps the better rig.)
  bool no_extra_starts = false;
};

/// The declarations of ClosestFlatOptions (options.h).
inline constexpr std::array kClosestFlatOptions = {
    declare("start_fraction", &ClosestFlatOptions::start_fraction, OptionGroup::solver, closed(0, 1),
            "Step 2: fraction of best-fitted vertices for the PCA start (0 = try several and a start from rigid "
            "clusters of the trajectories, keep the best)"),
    declare("start_trials", &ClosestFlatOptions::start_trial_iterations, OptionGroup::solver, closed(0, 100),
            "Step 2: iterations run from each candidate start"),
    declare("flat_max_iters", &ClosestFlatOptions::max_iterations, OptionGroup::solver, closed(0, 100000),
            "Step 2: most iterations (small problems whose flat ends near but not at an exact fit: up to 10 times "
            "as many more, see --no-extra-starts)"),
    declare("flat_tol", &ClosestFlatOptions::relative_tolerance, OptionGroup::solver, right_open(0, 1),
            "Step 2: stop when the energy falls by less than this fraction over --flat-window iterations"),
    declare("flat_window", &ClosestFlatOptions::tolerance_window, OptionGroup::solver, closed(1, 100),
            "Step 2: see --flat-tol"),
    declare("lbfgs", &ClosestFlatOptions::lbfgs_memory, OptionGroup::solver, closed(0, 100),
            "Step 2: L-BFGS over this many past iterations (0 = the paper's alternation of local and global steps)"),
    declare("ssv_weight", &ClosestFlatOptions::weight_by_min_singular, OptionGroup::solver, any_value(),
            "Step 2: the authors' energy, each vertex weighted by the smallest singular value of its system "
            "(alternation)"),
    declare("flat_coarse", &ClosestFlatOptions::subsample_vertices, OptionGroup::solver, closed(0),
            "Step 2: with more than twice this many vertices, converge on a subset of at least this many first "
            "(0 = off)"),
    declare("flat_rows", &ClosestFlatOptions::row_tolerance, OptionGroup::solver, closed(0, 1),
            "Step 2: iterate on the trajectories' top principal directions, leaving out at most this fraction squared "
            "of the energy that H handles must leave out (0 = every coordinate of every pose)"),
    declare("rigid_starts", &ClosestFlatOptions::rigid_starts, OptionGroup::solver, any_value(),
            "Step 2: only the starts made of rigid motions (rigid clusters, the trajectories' blend structure; PCA "
            "only where neither applies or the trajectories may be an exact rig's); always with --rigid"),
    declare("flat_coarse_only", &ClosestFlatOptions::coarse_only, OptionGroup::solver, any_value(),
            "Step 2: iterate on the innermost coarse level only, then project every vertex onto its flat; with "
            "--rigid-starts, where 4H < 3P, the trajectories span 4H dimensions and the best start is above E_RMS "
            "0.05, keep that start's flat (no iterations); always with --rigid"),
    declare("no_extra_starts", &ClosestFlatOptions::no_extra_starts, OptionGroup::solver, any_value(),
            "Step 2: on small problems (N x 3P x H <= 2e6) where no start is exact, no start from the mesh's pieces "
            "fitted apart or from a short rigid refinement of the rigid clusters, no race of the starts past their "
            "trial iterations, no iterations from the runner-up start, and no longer iterations where a flat ends "
            "near but not at an exact fit (faster, less robust)"),
};
constexpr const auto& declarations(std::type_identity<ClosestFlatOptions>) { return kClosestFlatOptions; }
static_assert(field_count<ClosestFlatOptions>() == kClosestFlatOptions.size(),
              "every field of ClosestFlatOptions needs a declaration");

struct ClosestFlatResult {
  Eigen::MatrixXd flat;       ///< 12P by H: W, the H points whose affine hull is the flat
  Eigen::MatrixXd coords;     ///< H by N: z_i, every vertex's affine coordinates on the flat (columns sum to 1)
  double squared_error = 0;   ///< Σ_i |V̄_i W z_i − v'_i|² (unweighted)
  int iterations = 0;         ///< local/global iterations run on all vertices (after the start)
  int coarse_iterations = 0;  ///< iterations run on the coarse subset first (see subsample_vertices)
  /// Gauss–Newton steps after the iterations (small problems that the iterations left above E_RMS 1e-3: see
  /// fit_closest_flat); history has an entry for each.
  int newton_steps = 0;
  double start_fraction = 0;  ///< the start fraction used (0 unless a PCA start won)
  /// The start that won: "pca" (of Step 1's transforms), "rigid_clusters" (rigid motions of clusters of the
  /// trajectories), "refined_clusters" (a short rigid refinement from those clusters: small problems only, see
  /// fit_closest_flat), "pieces" (the flats of the mesh's pieces fitted apart: small problems only) or "blend" (the
  /// trajectories' blend structure, detail/flat_start.h), on the coarse level if any.
  std::string start;
  /// Where the trajectories show fewer bones B than handles (an exact skin of B bones spans 4B of their dimensions;
  /// detail::blend_coordinates) and the flat of B affine handles found from them fits every vertex to E_RMS below
  /// 1e-3: B, that flat's E_RMS, and the flat (12P by B, not normalised; kept for the coarse level's caller). Else
  /// 0, 0 and empty. A dense fit of B handles reaches that error (any simplex around the flat's points does): fewer
  /// handles may do.
  int fewer_bones = 0;
  double fewer_bones_e_rms = 0;
  Eigen::MatrixXd bones_flat;
  /// The rows the iterations ran on: 3P, or R < 3P (row_tolerance), and the E_RMS of what those R leave out of
  /// these vertices' trajectories (0 for 3P; squared_error includes it).
  int rows = 0;
  double left_out_e_rms = 0;
  std::vector<double> history;  ///< unweighted squared error after each iteration (and Gauss–Newton step)
  bool stopped_early = false;   ///< the progress callback asked to stop
  /// Called without Step 1's transforms, a start needed them: no flat; call again with them (fit_closest_flat).
  bool needs_vertex_transforms = false;
  /// The k-means of the start from rigid clusters where it ran on all N vertices (no coarse level), else empty.
  RigidClusters rigid_clusters;
};

/// The vertices of the first coarse level (see ClosestFlatOptions::subsample_vertices): max(count', N/10) indices
/// picked by stratified sampling, where count' = max(count, 48·P·H / (3P − H + 1)) so that the level has several times
/// more spare equations than the flat has unknowns; or none if it does not apply (count = 0, N ≤ 2·count', count' <
/// 20·H, or H > 3P: too few equations per vertex).
std::vector<int> coarse_vertices(int num_vertices, int num_poses, int count, int handles);

/// The vertices of the innermost coarse level (the one without a coarse level of its own), as indices into all N:
/// the levels' coarse_vertices() composed; empty if there is no coarse level. Only this level's Step-1 transforms are
/// read (its PCA starts), so Step 1 need run on no others.
std::vector<int> innermost_coarse_vertices(int num_vertices, int num_poses, int count, int handles);

/// Whether Step 2 with rigid_starts (in the automatic choice) runs its PCA starts, which read Step 1's transforms,
/// whatever the trajectories: with 4H ≥ 3P, where H bones' 4H transform columns can make any trajectories, so that
/// nothing rules out an exact rig. (Where 4H < 3P it runs them only if the trajectories span fewer than 4H
/// dimensions, which only Step 2 finds out: then it asks for the transforms, ClosestFlatResult::needs_vertex_transforms.)
inline bool rigid_starts_need_pca(int handles, int poses) { return 4 * handles >= 3 * poses; }

/// Step 2: PCA start from the best-fitted vertices' transforms, then the alternating iteration. On small problems
/// (N·min(H − 1, R − H + 1)·(4H·R)² ≤ 2e9 and 4H·R ≤ 1536, R the rows iterated on: few poses and handles) that the
/// iterations leave above E_RMS 1e-3, Gauss–Newton steps follow (detail/flat_newton.h), as long as each removes 1 % of
/// the energy: with few spare equations per vertex the iterations crawl there. On problems with N·3P·H ≤ 2e6 and no
/// coarse level, where no start is exact (E_RMS < 1e-3): the automatic choice also tries, where neither the PCA starts
/// nor the rigid clusters' are exact, on a mesh of 2 to H pieces (connected components of its faces; every vertex in a
/// face) and where Step 1's transforms of all vertices are given, the flat through the pieces' flats (with rigid_starts
/// only where that flat is exact), each fitted apart with the handles shared out greedily (each to the piece whose flat
/// leaves the largest error; their fits' events go to `progress` with the piece named and no E_RMS); a start from 30
/// passes of the rigid refinement from the rigid clusters; where there are more than 4 starts and the rows are not
/// reduced, a race: the better half of them (rounded up) goes on for as many iterations again as it has had, until the
/// better half is two, the best start and the runner-up; and where the iterations from the best start end above E_RMS
/// 1e-3, they run from the runner-up start too and the lower energy is kept. With coarse_only and rigid_starts (a rigid
/// refinement's Step 2) far from any exact rig, none of these: the best start's flat (see coarse_only).
/// @param[in] animation           N vertices, P poses (the coordinates the rest of the fit uses)
/// @param[in] vertex_transforms   Step 1's 12P by M transforms and M residuals: M = N, or, when the coarse phase
///                                applies, the M vertices that coarse_vertices() or innermost_coarse_vertices()
///                                names, in that order (then Step 1 need not run on the others); or none (12P
///                                or 0 by 0, no residuals) with rigid_starts and start_fraction 0, whose starts come
///                                from the trajectories: where none of them applies (one handle, say), or where the
///                                PCA starts run too (see rigid_starts), the result has needs_vertex_transforms set
///                                and no flat, and Step 1 must run after all
/// @param[in] handles             H ≥ 1
/// @param[in] progress            optional; receives one event per iteration (error = E_RMS)
ClosestFlatResult fit_closest_flat(const Animation& animation, const Eigen::MatrixXd& vertex_transforms,
                                   const Eigen::VectorXd& vertex_errors, int handles,
                                   const ClosestFlatOptions& options = {}, const ProgressCallback& progress = {});
/// The same, taking Step 1's transforms over: they are freed as soon as the start is chosen, before the iterations
/// on all vertices (at 200 000 vertices and 100 poses, the 192 MB of a 20 000-vertex level's transforms were part of
/// the fit's peak memory).
ClosestFlatResult fit_closest_flat(const Animation& animation, Eigen::MatrixXd&& vertex_transforms,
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
