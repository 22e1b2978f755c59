// Step 2: the driver. It picks the start (a coarse level, or the best of several PCA starts) and iterates until the
// energy stalls; the half-steps are in detail/flat_solver, the default optimiser in detail/lbfgs, the PCA in
// detail/flat_start.
#include <hyperskin/closest_flat.h>
#include <hyperskin/metrics.h>
#include <hyperskin/refine.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <optional>

#include "detail/flat_newton.h"
#include "detail/flat_solver.h"
#include "detail/flat_start.h"
#include "detail/lbfgs.h"
#include "detail/mesh_graph.h"
#include "detail/refine_use.h"
#include "detail/rigid_clustering.h"
#include "detail/sampling.h"
#include "detail/small_problem.h"

namespace hyperskin {
namespace {

using detail::FlatSolver;
using State = FlatSolver::State;

/// Coarse to fine: each coarse level has 1/kCoarseRatio of the vertices of the level above it (and at least
/// ClosestFlatOptions::subsample_vertices), so a huge mesh goes through several levels (200 000 → 20 000 → 2000).
constexpr int kCoarseRatio = 10;

/// Rounds of k-means with rigid motions for the start from clusters (as RefineOptions::cluster_rounds' default).
constexpr int kClusterRounds = 20;

/// E_RMS below which the start from the blend structure of fewer bones than handles is kept (the bar for an exact rig
/// recovered).
constexpr double kExactStart = 1e-3;

/// A rigid refinement's Step 2 (rigid_starts with coarse_only, as fit() sets them) keeps the best start's flat, with
/// no iterations, where that start is above this E_RMS (far from any exact rig) and the trajectories rule out an exact
/// rig as far as rigid_starts tells (4H < 3P and no fewer than 4H dimensions; elsewhere the PCA starts run too). The
/// refinement takes from the flat only two of its three starts (the flat's rigid points, and the largest weights of
/// Step 3's simplex around it); the third, spread clusters of the trajectories, does not read the flat and wins on
/// the shared animations with or without the iterations. An exact rig's best start is near exact: of the 682 calls
/// with 4H < 3P in `hyperskin_bench --exact-rigs 300`, seeds 1–3, 679 were at most E_RMS 7.2e-4 and 3 above this bar
/// (up to 38.6), and all 2029 fits end as before. Without the bar (no iterations wherever 4H < 3P) 98 rigid fits
/// there ended otherwise (73 higher), up to E_RMS 4.7e-4 from 1.8e-5; without 4H < 3P as well (every rigid fit above
/// the bar), 3 missed 1e-3 in seed 1 alone. Measured (bench, median of 3, the same E_RMS to 5 digits): Step 2 of
/// horse-gallop H=30 `--rigid -K 4` 0.48 → 0.12 s (its coarse level's best start at E_RMS 0.22), pcow H=18
/// 0.46 → 0.34 s (2.35).
constexpr double kStartsOnlyERms = 0.05;

/// Gauss–Newton steps after the iterations (detail/flat_newton.h), on small problems only: where one step's normal
/// matrix costs at most kNewtonStepWork multiply-adds (newton_work) and has at most kNewtonUnknowns rows (18 MB), at
/// most kNewtonSteps of them and kNewtonWork multiply-adds in all; each step must remove at least a fraction
/// kNewtonGain of the energy for the next one to run.
constexpr double kNewtonStepWork = 2e9, kNewtonWork = 3e10;
constexpr int kNewtonUnknowns = 1536;
constexpr int kNewtonSteps = 100;
constexpr double kNewtonGain = 0.01;

/// Small problems (detail::small_problem) where no start is exact get more chances, as few-pose exact rigs of several
/// pieces needed (`hyperskin_bench --exact-rigs`): on a mesh of several pieces, the start from the pieces fitted apart
/// (pieces_flat; in a rigid fit only where it is exact); a start from kRefinedPasses passes of the rigid refinement
/// from the rigid clusters (refine_rig: blended weights, which the clusters' k-means lacks); a race of the starts past
/// their trial iterations (pca_start); and the main iteration from the runner-up start as well as from the best one,
/// keeping the lower final energy (the few trial iterations had picked a start that ended far above another).
constexpr int kRefinedPasses = 30;
/// That start's most Gauss–Newton steps (RefineOptions::newton_steps; Step 2's own steps go on from it).
constexpr int kRefinedNewtonSteps = 30;
/// On those small problems, in an affine fit (not ClosestFlatOptions::rigid_starts), where the iterations and their
/// Gauss–Newton steps end above an exact fit but below E_RMS kLongERms, the iterations go on from the best flat under a
/// longer window, until the energy falls by less than kLongTolerance over kLongWindow of them (at most
/// kLongIterationsFactor × max_iterations more), and the steps follow again. Few-pose exact rigs cross plateaus there.
/// Random exact rigs (`hyperskin_bench --exact-rigs 300`, seeds 1–3): seed 3 #197 (4 pieces, 8 affine bones, 6 poses)
/// was stopped at E_RMS 0.31 after 100 iterations, sat near 0.27 from iteration 300 to 500 and fell to 1.5e-4 by 800;
/// its fit ends at 1.9e-6 instead of 0.29, seed 1 #67 at 1.4e-5 instead of 0.0042, and the dense misses fall from 10 to
/// 8 (none new), for the same total time (172 s against 175). (A first version in place of the tolerance's stop, at 5 %
/// over 100: only seed 1 #67.) A noisy flat sits far above kLongERms (`hyperskin example --noise 0.002`: 3.0–3.4), and
/// a noise-free one at the floor; near-exact low-noise ones pay (noise 0.0002: 0.34 and 0.32 at H = 6 and 10, 0.10 and
/// 0.33 s → 0.15 and 0.77 s, for 0.3 % and 5.7 % lower errors).
constexpr int kLongWindow = 100;
constexpr double kLongTolerance = 0.01;
constexpr int kLongIterationsFactor = 10;
constexpr double kLongERms = 0.5;

/// One iteration of the method `options` chooses: L-BFGS on the plain energy, or the paper's alternation (the global
/// step, normalised, then the local step), which the weighted energy always uses.
class Iteration {
 public:
  Iteration(const FlatSolver& solver, const ClosestFlatOptions& options)
      : solver_(solver),
        lbfgs_(solver, std::max(options.lbfgs_memory, 1)),
        use_lbfgs_(options.lbfgs_memory > 0 && !options.weight_by_min_singular) {}

  State operator()(const State& s) {
    if (use_lbfgs_) return lbfgs_.iterate(s);
    Eigen::MatrixXd next = solver_.global_step(s);
    FlatSolver::normalize(next);
    return solver_.evaluate(next, s.weighted);
  }

 private:
  const FlatSolver& solver_;
  detail::Lbfgs lbfgs_;
  bool use_lbfgs_;
};

/// The flat of the blend structure of `bones` bones (detail::blend_coordinates), widened to H − 1 dimensions by the
/// first H − bones handles of `widening` (12P by H, another start's flat). Any flat that holds the bones' flat fits an
/// exact rig of them exactly, but from the other starts Step 2 converged to flats that do not hold the bones, and the
/// rigid refinement then missed them (57 of 90 fits of exact rigs of 5 kinds with 1 or 3 handles more than bones
/// above E_RMS 1e-3, none from this start). Empty where the bones' blend structure gives no coordinates.
/// `bones_flat` becomes the bones' own flat (12P by bones, before the widening), or empty.
Eigen::MatrixXd fewer_bones_flat(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, bool homogeneous_row,
                                 int bones, const Eigen::MatrixXd& widening, Eigen::MatrixXd& bones_flat) {
  bones_flat.resize(0, 0);
  const int handles = static_cast<int>(widening.cols());
  if (bones >= handles) return {};
  const Eigen::MatrixXd coords = detail::blend_coordinates(vbar, poses, bones, homogeneous_row).coords;
  if (coords.size() == 0) return {};
  bones_flat = detail::solve_transforms(vbar, poses, coords, Eigen::VectorXd());
  if (!bones_flat.allFinite()) {
    bones_flat.resize(0, 0);
    return {};
  }
  Eigen::MatrixXd flat(widening.rows(), handles);
  flat.leftCols(bones) = bones_flat;
  flat.rightCols(handles - bones) = widening.leftCols(handles - bones);
  FlatSolver::normalize(flat);
  if (!flat.allFinite()) return {};
  return flat;
}

/// The flat through the flats of the mesh's pieces (its connected components, 2 ≤ C ≤ H of them), each fitted apart:
/// every piece starts with one handle (its best affine motion), and each of the other H − C handles goes in turn to
/// the piece whose flat leaves the largest squared error, which Step 2 then fits alone with one handle more (without
/// the extra starts; ClosestFlatOptions::no_extra_starts). An exact rig whose pieces each have bones of their own is
/// exact on each piece's flat, and so on the flat through them (it holds every piece's), where Step 2 on the whole
/// mesh had ended in poor basins with few poses. 12P by H (not normalised), or empty where no piece can take a handle
/// more or `progress` asked to stop.
/// @param[in] vertex_transforms, vertex_errors  Step 1's of all N vertices
/// @param[in] piece                             each vertex's component, in [0, pieces)
/// @param[in] progress                          receives the pieces' fits' events (their messages prefixed)
Eigen::MatrixXd pieces_flat(const Animation& animation, const Eigen::MatrixXd& vertex_transforms,
                            const Eigen::VectorXd& vertex_errors, int handles, ClosestFlatOptions options,
                            const std::vector<int>& piece, int pieces, const ProgressCallback& progress) {
  const int n = animation.num_vertices(), P = animation.num_poses();
  options.no_extra_starts = true;
  std::vector<Animation> parts(pieces);
  std::vector<Eigen::MatrixXd> transforms(pieces);
  std::vector<Eigen::VectorXd> errors(pieces);
  {
    std::vector<std::vector<int>> members(pieces);
    for (int i = 0; i < n; ++i) members[piece[i]].push_back(i);
    for (int c = 0; c < pieces; ++c) {
      const int m = static_cast<int>(members[c].size());
      parts[c].rest.resize(m, 3);
      parts[c].poses.resize(animation.poses.rows(), m);
      transforms[c].resize(12 * P, m);
      errors[c].resize(m);
      for (int k = 0; k < m; ++k) {
        const int i = members[c][k];
        parts[c].rest.row(k) = animation.rest.row(i);
        parts[c].poses.col(k) = animation.poses.col(i);
        transforms[c].col(k) = vertex_transforms.col(i);
        errors[c](k) = vertex_errors(i);
      }
    }
  }
  // One handle per piece: its affine motion by least squares (Step 2's flat of one point, which needs no start).
  std::vector<Eigen::MatrixXd> flats(pieces);
  std::vector<double> left(pieces);  // the squared error each piece's flat leaves; −1: it takes no more handles
  for (int c = 0; c < pieces; ++c) {
    const Animation& part = parts[c];
    const int m = part.num_vertices();
    Eigen::MatrixXd vbar(4, m);
    vbar.topRows(3) = part.rest.transpose();
    vbar.row(3).setOnes();
    flats[c] = detail::solve_transforms(vbar, part.poses, Eigen::MatrixXd::Ones(1, m), Eigen::VectorXd());
    if (!flats[c].allFinite()) return {};
    const FlatSolver one(part, 1);
    left[c] = one.evaluate(one.to_rows(flats[c]), false).error;
  }
  for (int added = pieces; added < handles; ++added) {
    const int c = static_cast<int>(std::max_element(left.begin(), left.end()) - left.begin());
    if (!(left[c] >= 0)) return {};
    const int count = static_cast<int>(flats[c].cols()) + 1;
    const std::string prefix = "piece " + std::to_string(c + 1) + " of " + std::to_string(pieces) + " with " +
                               std::to_string(count) + " handles: ";
    auto relay = [&](const Progress& event) {  // (the pieces' E_RMS is of their own diagonals: left out)
      Progress e = event;
      e.message = prefix + event.message;
      e.error = -1.0;
      return !progress || progress(e);
    };
    ClosestFlatResult fitted;
    try {
      fitted = fit_closest_flat(parts[c], transforms[c], errors[c], count, options, relay);
    } catch (const Error&) {  // (too few vertices for that many handles, say: the piece takes no more)
    }
    if (fitted.stopped_early) return {};
    if (fitted.flat.cols() != count || !fitted.flat.allFinite()) {
      left[c] = -1;
      --added;
      continue;
    }
    flats[c] = std::move(fitted.flat);
    left[c] = fitted.squared_error;
  }
  Eigen::MatrixXd flat(12 * P, handles);
  for (int c = 0, at = 0; c < pieces; at += static_cast<int>(flats[c].cols()), ++c)
    flat.middleCols(at, flats[c].cols()) = flats[c];
  return flat;
}

/// Reduced rows (ClosestFlatOptions::row_tolerance), chosen on the top level and handed down the coarse levels: the
/// basis, the energy that the top min(4H, 3P) directions leave out (no skinning with H handles fits the trajectories
/// better: its trajectories span at most 4H dimensions), and the Gram matrix it came from, of the innermost level's
/// vertices (where the starts run: its blend start reuses the eigenvectors).
struct RowReduction {
  Eigen::MatrixXd basis;  // 3P by R, or empty: the full rows
  double bound = 0;       // that energy, over the vertices the Gram matrix summed
  std::optional<detail::TrajectoryGram> gram;
  int gram_level = 0;  // the vertices of the level whose trajectories the Gram matrix sums (before its sampling)
};

/// The fewest R ≥ min(4H, 3P) top eigenvectors of the trajectories' Gram matrix that leave out at most tolerance²
/// times RowReduction::bound; none where R > 3P − 3P/4 (too few rows saved to pay for the conversions). Computes
/// the eigenvectors where it keeps some.
void choose_rows(RowReduction& reduction, int handles, double tolerance) {
  detail::TrajectoryGram& gram = *reduction.gram;
  const int rows = static_cast<int>(gram.values.size()), least = std::min(4 * handles, rows);
  std::vector<double> smallest(rows + 1, 0.0);  // smallest[k]: the sum of the k smallest eigenvalues
  for (int k = 0; k < rows; ++k) smallest[k + 1] = smallest[k] + std::max(gram.values(k), 0.0);
  reduction.bound = smallest[rows - least];
  int kept = least;
  while (kept < rows && smallest[rows - kept] > tolerance * tolerance * reduction.bound) ++kept;
  if (kept <= rows - rows / 4) {
    detail::add_eigenvectors(gram);
    reduction.basis = gram.vectors.rightCols(kept);
  }
}

/// What the start gives the main iteration.
struct Start {
  State state;
  double fraction = 0;        // the start fraction used
  int coarse_iterations = 0;  // iterations run on the coarse level, if any
  std::string kind;           // ClosestFlatResult::start
  Eigen::MatrixXd bones_flat;  // the flat of fewer bones than handles that fits (see ClosestFlatResult::fewer_bones)
};

}  // namespace

void project_onto_flat(const Animation& animation, const Eigen::MatrixXd& flat, Eigen::MatrixXd& coords,
                       Eigen::VectorXd& errors) {
  FlatSolver solver(animation, static_cast<int>(flat.cols()));
  State s = solver.evaluate(flat, false);
  coords = std::move(s.coords);
  errors = std::move(s.errors);
}

std::vector<int> coarse_vertices(int num_vertices, int num_poses, int count, int handles) {
  std::vector<int> picked;
  if (count <= 0) return picked;
  // The coarse level must determine the flat, not just fit its own vertices: its vertices' equations left over after
  // their own coordinates (3P − (H − 1) each) should outnumber the flat's 12P·H unknowns several times. With few
  // poses that takes more than `count` vertices (cat-poses, 9 poses and H = 25: 3 equations left per vertex, so
  // 3600 vertices; at 2000 the coarse flat gave E_RMS 0.082 on its own vertices but 0.121 on all of them).
  const long long spare = 3LL * num_poses - (handles - 1);
  if (spare <= 0) return picked;
  const long long needed = 4LL * 12 * num_poses * handles / spare;
  count = static_cast<int>(std::min<long long>(std::max<long long>(count, needed), num_vertices));
  if (num_vertices <= 2 * count || count < 20 * handles) return picked;
  count = std::max(count, num_vertices / kCoarseRatio);  // a level has at most kCoarseRatio times the next one's
  return detail::stratified_sample(num_vertices, count);
}

std::vector<int> innermost_coarse_vertices(int num_vertices, int num_poses, int count, int handles) {
  std::vector<int> level = coarse_vertices(num_vertices, num_poses, count, handles);
  while (!level.empty()) {
    const std::vector<int> next = coarse_vertices(static_cast<int>(level.size()), num_poses, count, handles);
    if (next.empty()) break;
    std::vector<int> composed(next.size());
    for (size_t k = 0; k < next.size(); ++k) composed[k] = level[next[k]];
    level = std::move(composed);
  }
  return level;
}

namespace {

/// fit_closest_flat; `release`, if not null, is vertex_transforms itself, to be freed once the start is chosen.
/// `reduction`: the reduced rows that the top level chose, or null on the top level.
ClosestFlatResult closest_flat(const Animation& animation, const Eigen::MatrixXd& vertex_transforms,
                               Eigen::MatrixXd* release, const Eigen::VectorXd& vertex_errors, int handles,
                               const ClosestFlatOptions& options, const ProgressCallback& progress,
                               const RowReduction* reduction) {
  const int n = animation.num_vertices(), P = animation.num_poses();
  validate_declared(options);
  if (handles < 1) throw Error::about_options("{handles} must be at least 1 (got " + std::to_string(handles) + ")");
  const std::vector<int> picked = coarse_vertices(n, P, options.subsample_vertices, handles);
  // Step 1's transforms: of every vertex, of this level's coarse vertices (coarse_only), or of the innermost level's
  // (innermost_only: handed down the levels as they are).
  const Eigen::Index m = vertex_transforms.cols();
  // None given (no columns and no residuals): only the starts from the trajectories can run.
  const bool unavailable = m == 0 && vertex_errors.size() == 0;
  const bool coarse_only = !picked.empty() && m == static_cast<Eigen::Index>(picked.size());
  const bool innermost_only =
      !picked.empty() && !coarse_only && m != n &&
      m == static_cast<Eigen::Index>(innermost_coarse_vertices(n, P, options.subsample_vertices, handles).size());
  if (!unavailable && (vertex_transforms.rows() != 12 * P || (m != n && !coarse_only && !innermost_only) ||
                       vertex_errors.size() != m))
    throw Error(ErrorCode::InvalidArgument, "fit_closest_flat: the vertex transforms do not match the animation");
  ClosestFlatResult result;
  if (unavailable && !(options.start_fraction == 0 && options.rigid_starts)) {  // PCA would run first: ask now
    result.needs_vertex_transforms = true;
    return result;
  }

  const auto started = std::chrono::steady_clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count(); };
  const double diag = bounding_box_diagonal(animation.rest);
  auto e_rms = [&](double squared) { return e_rms_from_squared_error(squared, n, P, diag); };

  bool stop = false;
  bool needs_transforms = false;  // a start needed Step 1's transforms, which were not given
  auto report = [&](const std::string& message, int iteration, double squared) {
    if (progress && !progress(Progress{"closest_flat", message, iteration, e_rms(squared), seconds()})) stop = true;
  };
  // Reduced rows, chosen on the top level from the Gram matrix of the innermost level's trajectories (all of them
  // without a coarse level; a stratified sample of the rest). Only where R can fall well below 3P: 3P ≥ 8H (R ≥
  // 4H), and 3P ≤ 1024 (the eigensolve of a 3P by 3P matrix: 0.1–0.3 s at 612).
  const int pose_rows = 3 * P;
  RowReduction own;
  if (!reduction && options.row_tolerance > 0 && pose_rows >= 8 * handles && pose_rows <= 1024 &&
      n >= 5 * handles) {
    const std::vector<int> innermost = picked.empty()
                                           ? std::vector<int>()
                                           : innermost_coarse_vertices(n, P, options.subsample_vertices, handles);
    own.gram = detail::trajectory_gram(animation.poses, innermost);
    own.gram_level = innermost.empty() ? n : static_cast<int>(innermost.size());
    choose_rows(own, handles, options.row_tolerance);
  }
  // The energy left out, over all vertices: above a sampled Gram matrix's bound (scaled) by more than 4·tolerance²,
  // the sample did not show every direction: the full rows instead.
  FlatSolver solver = [&] {
    FlatSolver reduced(animation, handles, reduction ? reduction->basis : own.basis);
    if (reduction || !reduced.reduced()) return reduced;
    const double left_out = std::max(reduced.left_out_energy(), 0.0);
    const double tolerance = options.row_tolerance;
    if (own.gram->sampled < n && left_out > 4 * tolerance * tolerance * own.bound * n / own.gram->sampled) {
      own.basis = Eigen::MatrixXd();
      return FlatSolver(animation, handles);
    }
    report("kept " + std::to_string(own.basis.cols()) + " of the trajectories' " + std::to_string(pose_rows) +
               " principal directions; the others hold",
           -1, left_out);
    return reduced;
  }();
  const RowReduction& rows = reduction ? *reduction : own;
  result.rows = solver.reduced() ? static_cast<int>(rows.basis.cols()) : pose_rows;
  if (solver.reduced()) result.left_out_e_rms = e_rms(std::max(solver.left_out_energy(), 0.0));
  // The Gram matrix, where it is this level's (for the blend start).
  const detail::TrajectoryGram* level_gram = rows.gram && rows.gram_level == n ? &*rows.gram : nullptr;
  const bool weighted = options.weight_by_min_singular;

  // The start: from a coarse level, or the best of the PCA starts. On small problems the runner-up is kept too.
  const bool small = !options.no_extra_starts && !reduction && picked.empty() && detail::small_problem(n, P, handles);
  std::optional<Start> second;  // (only where small)
  auto coarse_start = [&]() -> Start {
    // Converge on a spread subset of the vertices first (the flat depends on the shape of the whole cloud of
    // transforms, which a few thousand vertices already show), then finish on all of them from there. The subset has
    // its own coarse level if it is large enough.
    const int count = static_cast<int>(picked.size());
    Animation sub;
    sub.rest.resize(count, 3);
    sub.poses.resize(animation.poses.rows(), count);
    // The subset's Step-1 transforms: when Step 1 computed only those (coarse_only) or only the innermost level's,
    // they are used as they are (a copy was 192 MB of the peak at 200 000 vertices, 100 poses, a 20 000-vertex level).
    const bool as_given = coarse_only || innermost_only || unavailable;
    Eigen::MatrixXd gathered;
    Eigen::VectorXd sub_errors = as_given ? vertex_errors : Eigen::VectorXd(count);
    if (!as_given) gathered.resize(vertex_transforms.rows(), count);
    for (int k = 0; k < count; ++k) {
      sub.rest.row(k) = animation.rest.row(picked[k]);
      sub.poses.col(k) = animation.poses.col(picked[k]);
      if (!as_given) gathered.col(k) = vertex_transforms.col(picked[k]), sub_errors(k) = vertex_errors(picked[k]);
    }
    const Eigen::MatrixXd& sub_transforms = as_given ? vertex_transforms : gathered;
    auto coarse_progress = [&](const Progress& event) {
      Progress e = event;
      e.message = "coarse (" + std::to_string(count) + " vertices) " + e.message;
      e.seconds = seconds();
      const bool go = !progress || progress(e);
      if (!go) stop = true;
      return go;
    };
    const ClosestFlatResult coarse =
        closest_flat(sub, sub_transforms, nullptr, sub_errors, handles, options, coarse_progress, &rows);
    Start start{{}, coarse.start_fraction, coarse.iterations, coarse.start, coarse.bones_flat};
    Eigen::MatrixXd flat = coarse.flat;
    if (coarse.needs_vertex_transforms || (unavailable && !flat.allFinite())) {
      needs_transforms = true;
      return Start();
    }
    if (!flat.allFinite()) {  // a safety net: start from the PCA of the coarse vertices' transforms instead
      const int known = static_cast<int>(sub_errors.size());
      std::vector<int> order(known);
      std::iota(order.begin(), order.end(), 0);
      std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return sub_errors(a) < sub_errors(b); });
      flat = detail::pca_start(sub_transforms, order, std::max(known / 2, std::min(known, handles)), handles);
      start.kind = "pca";
    }
    gathered = Eigen::MatrixXd();
    if (release) *release = Eigen::MatrixXd();  // before the first local step on all vertices
    start.state = solver.evaluate(solver.to_rows(flat), weighted);
    report("coarse flat on all vertices", -1, start.state.error);
    return start;
  };
  bool fewer_dimensions = false;  // the trajectories span fewer than 4H dimensions (the blend starts find out)
  auto pca_start = [&]() -> Start {
    // PCA of the best-fitted fraction of the vertices; automatic = the best of several after a few iterations.
    std::vector<int> order(vertex_errors.size());  // vertices by increasing Step-1 residual
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return vertex_errors(a) < vertex_errors(b); });
    std::vector<double> fractions = {options.start_fraction};
    if (options.start_fraction == 0) fractions = {0.25, 0.5, 0.75};
    const bool automatic = fractions.size() > 1;
    const int trials = automatic ? options.start_trial_iterations : 0;
    Start best;
    Eigen::MatrixXd fewer_bones_fit;  // the bones' own flat, where the start of fewer bones was tried
    std::vector<Start> pool;          // on small problems, every start after its trial iterations (the race below)
    // A start is kept if it is the best after the trial iterations.
    auto try_start = [&](State s, double fraction, const char* kind, const std::string& name) {
      Iteration iterate(solver, options);
      for (int it = 0; it < trials; ++it) s = iterate(s);
      report(name, -1, s.error);
      if (small && trials > 0) pool.push_back(Start{s, fraction, 0, kind, {}});
      if (best.state.flat.size() == 0 || s.error < best.state.error) {
        if (small && best.state.flat.size() > 0) second = std::move(best);
        best = {std::move(s), fraction, 0, kind, {}};
      } else if (small && (!second || s.error < second->state.error)) {
        second = Start{std::move(s), fraction, 0, kind, {}};
      }
    };
    auto pca_starts = [&] {
      if (unavailable) {
        needs_transforms = true;
        return;
      }
      for (double fraction : fractions) {
        if (stop && best.state.flat.size() > 0) break;
        const int count = std::clamp(static_cast<int>(std::ceil(fraction * n)), std::min(n, handles), n);
        try_start(
            solver.evaluate(solver.to_rows(detail::pca_start(vertex_transforms, order, count, handles)), weighted),
            fraction, "pca",
            "start from the best " + std::to_string(static_cast<int>(std::lround(fraction * 100))) + "% of vertices");
      }
    };
    // With rigid_starts the PCA starts run only where the others below gave none.
    if (!(automatic && options.rigid_starts)) pca_starts();
    // And the flat through rigid motions of clusters of the trajectories (k-means with rigid motions, as the rigid
    // refinement starts): PCA misses a bone whose motion differs from another's in a few poses only (a tube whose
    // last bone follows its parent in 27 of 30 poses: 11 of 40 seeds ended at E_RMS 1.3–3.2, none with this start;
    // it also wins on pcow and cat-poses, whose final E_RMS fall 1 % and 7 %).
    if (automatic && handles > 1 && n >= handles && !stop) {
      Eigen::MatrixXd vbar(4, n);
      vbar.topRows(3) = animation.rest.transpose();
      vbar.row(3).setOnes();
      std::vector<int> label = detail::trajectory_clusters(vbar, animation.poses, handles);
      // A handle that no cluster fits keeps the best start's transforms, or (none yet) the rest pose's.
      Eigen::MatrixXd motions = Eigen::MatrixXd::Zero(12 * P, handles);
      if (best.state.flat.size() > 0)
        motions = solver.to_poses(best.state.flat);
      else
        for (int p = 0; p < P; ++p)
          for (int j = 0; j < handles; ++j) set_transform_at(motions, p, j, Eigen::Matrix3d::Identity());
      detail::rigid_kmeans(vbar, animation.poses, kClusterRounds, nullptr, label, motions);
      if (!reduction && picked.empty()) result.rigid_clusters = {label, motions, kClusterRounds};  // on all N
      try_start(solver.evaluate(solver.to_rows(motions), weighted), 0.0, "rigid_clusters",
                "start from rigid clusters of the trajectories");
      // A mesh of several pieces: the flat through theirs, each fitted apart (pieces_flat). Random exact rigs
      // (`hyperskin_bench --exact-rigs 300`, seeds 1–3): the 5 dense misses of 2–4 pieces exact, no fit above 1e-3
      // that was not, the 900 dense fits 98.7 → 69.4 s; four pieces of 3, 2, 2 and 2 affine bones with 4 and 6 poses
      // (tests/exact_rigs.h, seeds 1–8): 11 of 64 dense fits above 1e-3 before, none now. With rigid_starts it is
      // kept only where it is exact (below kExactStart): as one more candidate it won on noisy pieces and the rigid
      // fits ended up to 6 % higher (12 of 32 higher, 6 lower), while without it 9 rigid fits of 3 and 4 pieces with
      // 4 to 10 poses stalled at E_RMS 0.42 to 8.3 (random exact rigs, seeds 7–12), all exact with it. On 24 noisy
      // rigid fits of pieces it is never exact: it costs the pieces' fits (27.4 → 27.9 s).
      if (small && !stop && !(e_rms(best.state.error) < kExactStart) &&
          vertex_transforms.cols() == n) {
        std::vector<int> piece;
        const int pieces = detail::mesh_pieces(n, animation.faces, piece);
        if (pieces >= 2 && pieces <= handles) {
          auto relay = [&](const Progress& event) {
            Progress e = event;
            e.seconds = seconds();
            if (progress && !progress(e)) stop = true;
            return !stop;
          };
          Eigen::MatrixXd flat =
              pieces_flat(animation, vertex_transforms, vertex_errors, handles, options, piece, pieces, relay);
          if (flat.size() > 0) FlatSolver::normalize(flat);
          if (flat.size() > 0 && flat.allFinite()) {
            State s = solver.evaluate(solver.to_rows(flat), weighted);
            if (!options.rigid_starts || e_rms(s.error) < kExactStart)
              try_start(std::move(s), 0.0, "pieces",
                        "start from the mesh's " + std::to_string(pieces) + " pieces fitted apart");
          }
        }
      }
      if (small && !stop && !(e_rms(best.state.error) < kExactStart)) {
        // The rigid refinement from these clusters (its start from them and its other two, then its passes).
        Rig clustered;
        clustered.weights = Eigen::MatrixXd::Zero(n, handles);
        for (int i = 0; i < n; ++i) clustered.weights(i, label[i]) = 1.0;
        clustered.transforms = motions;
        RefineOptions refine;
        refine.rigid = true;
        refine.max_iterations = kRefinedPasses;
        refine.cluster_rounds = kClusterRounds;
        refine.newton_steps = kRefinedNewtonSteps;
        // (`small` implies all N vertices, so result.rigid_clusters holds this k-means, for the refinement to take over.)
        Eigen::MatrixXd flat = detail::refine_rig(animation, clustered, refine, {}, &result.rigid_clusters,
                                                  detail::RefineUse::flat_start)
                                   .rig.transforms;
        FlatSolver::normalize(flat);
        if (flat.allFinite())
          try_start(solver.evaluate(solver.to_rows(flat), weighted), 0.0, "refined_clusters",
                    "start from a rigid refinement of the clusters");
      }
      // And the flat of the trajectories' blend structure (detail/flat_start.h): exact on an exact rig, where the
      // others can crawl (6 bones with dense weights on a short tube: E_RMS 0.14–0.39 after 3000 iterations from
      // each of them, seed 8 of ExactRig.DenseWeightsOnAShortTube). With fewer bones than handles, the flat of the
      // bones' blend structure (fewer_bones_flat), kept only where it is (nearly) exact. Returns whether either was
      // tried.
      bool rank_deficient = false;
      auto blend_starts = [&](bool homogeneous_row) {
        const std::string note = homogeneous_row ? ", with the homogeneous row" : "";
        const detail::BlendCoordinates blend =
            detail::blend_coordinates(vbar, animation.poses, handles, homogeneous_row, level_gram);
        rank_deficient = blend.rank_deficient;
        bool tried = false;
        if (blend.coords.size() > 0) {
          Eigen::MatrixXd flat = detail::solve_transforms(vbar, animation.poses, blend.coords, Eigen::VectorXd());
          FlatSolver::normalize(flat);
          if (flat.allFinite()) {
            try_start(solver.evaluate(solver.to_rows(flat), weighted), 0.0, "blend",
                      "start from the trajectories' blend structure" + note);
            tried = true;
          }
        }
        if (blend.fewer_bones > 0 && !stop) {
          Eigen::MatrixXd bones_flat;
          const Eigen::MatrixXd flat = fewer_bones_flat(vbar, animation.poses, homogeneous_row, blend.fewer_bones,
                                                        solver.to_poses(best.state.flat), bones_flat);
          if (flat.size() > 0) {
            State s = solver.evaluate(solver.to_rows(flat), weighted);
            if (e_rms(s.error) < kExactStart) {
              fewer_bones_fit = std::move(bones_flat);
              try_start(std::move(s), 0.0, "blend",
                        "start from the trajectories' blend structure (" + std::to_string(blend.fewer_bones) +
                            " bones" + note + ")");
              tried = true;
            }
          }
        }
        return tried;
      };
      // A bone that never moves has a zero translation in every pose: its 4 columns span only 3 dimensions of the
      // trajectories, too few for its blend structure. Where nothing came of them and they lack dimensions, the
      // trajectories with the homogeneous row appended (detail/flat_start.h) hold all 4.
      if (!stop && !blend_starts(false) && rank_deficient && !stop) blend_starts(true);
      fewer_dimensions = rank_deficient;
      // With rigid_starts, the PCA starts as well wherever the trajectories do not rule out an exact rig of H bones
      // (4H ≥ 3P, or fewer than 4H dimensions: see ClosestFlatOptions::rigid_starts). There the starts above missed
      // exact rigs that a PCA start finds: a bone that moves in a few poses only or little, several pieces with few
      // poses (`hyperskin_bench --exact-rigs 300`, seeds 1–3: rigid fits above E_RMS 1e-3 38 → 21 of 669, with
      // K = 4 37 → 17 of 460, none worse). Of the shared animations cat-poses, the cylinder and the cube (4H ≥ 3P) run
      // them: cat-poses the same E_RMS in 0.05 s more, the cylinder's `-K 4` rig 5.2194e-5 → 5.2201e-5.
      if (options.rigid_starts && !stop && (rigid_starts_need_pca(handles, P) || rank_deficient) &&
          !(e_rms(best.state.error) < kExactStart))
        pca_starts();
    }
    if (best.state.flat.size() == 0) pca_starts();
    // The race: on small problems where no start is exact and the iterations will run, the better half of the starts
    // (rounded up) goes on for as many iterations again as it has had, until the better half is two starts, which
    // become the best start and the runner-up. The few trial iterations can rank a start that converges to an exact rig
    // below two that stall (random exact rigs, seed 14 #18: 8 affine bones on a tube, 10 poses; after 4 iterations the
    // PCA start of the best quarter of the vertices was third, at E_RMS 1.68 against 1.54, and after 8 first; the fit
    // ended at 0.0033, with 8 trial iterations at 2.7e-6).
    const bool starts_only_here = options.coarse_only && options.rigid_starts && !rigid_starts_need_pca(handles, P) &&
                                  !fewer_dimensions && !(e_rms(best.state.error) <= kStartsOnlyERms);
    const bool iterations_run = options.max_iterations > 0 && !starts_only_here;  // (as starts_only below tells)
    // Not on reduced rows (4H < 3P), where an exact rig's blend start is exact and the race has nothing to mend: there
    // the clang build's path through it ended with a reported error 4e-8 of Σ|v'|² below the flat's projection on the
    // full rows (ClosestFlat.ReducedRowsOnManyPosesKeepTheErrorAndReportIt), which the race's other paths must not
    // meet until that is understood.
    if (small && iterations_run && !solver.reduced() && pool.size() > 2 && !(e_rms(best.state.error) < kExactStart)) {
      auto by_error = [](const Start& a, const Start& b) { return a.state.error < b.state.error; };
      for (int had = trials; pool.size() > 2 && !stop; had *= 2) {
        std::stable_sort(pool.begin(), pool.end(), by_error);
        pool.resize((pool.size() + 1) / 2);
        if (pool.size() == 2) break;
        for (Start& candidate : pool) {
          Iteration iterate(solver, options);
          for (int it = 0; it < had && !stop && !(e_rms(candidate.state.error) < kExactStart); ++it)
            candidate.state = iterate(candidate.state);
        }
        report("race of the starts: " + std::to_string(pool.size()) + " went on for " + std::to_string(had) +
                   " iterations",
               -1, std::min_element(pool.begin(), pool.end(), by_error)->state.error);
      }
      std::stable_sort(pool.begin(), pool.end(), by_error);
      best = std::move(pool[0]);
      second = std::move(pool[1]);
    }
    best.bones_flat = std::move(fewer_bones_fit);
    return best;
  };
  Start start = picked.empty() ? pca_start() : coarse_start();
  if (release) *release = Eigen::MatrixXd();  // (not read past the start)
  if (needs_transforms) {  // (also beside a flat: a start that needed them may be better)
    result.needs_vertex_transforms = true;
    return result;
  }
  result.start_fraction = start.fraction;
  result.start = std::move(start.kind);
  result.coarse_iterations = start.coarse_iterations;
  // Where fewer bones than handles fitted the level the starts ran on: the bones' flat on these vertices.
  if (start.bones_flat.size() > 0 && !stop) {
    const int bones = static_cast<int>(start.bones_flat.cols());
    const double squared = FlatSolver(animation, bones).evaluate(start.bones_flat, false).error;
    if (e_rms(squared) < kExactStart) {
      result.fewer_bones = bones;
      result.fewer_bones_e_rms = e_rms(squared);
      result.bones_flat = std::move(start.bones_flat);
    }
  }

  // The main iteration, until the objective stalls over a window of iterations (none above the innermost coarse
  // level with coarse_only, and none at all for a rigid refinement's Step 2 far from any exact rig: kStartsOnlyERms).
  // The flat kept is the one with the lowest plain error seen (the weighted objective can fall while the plain error
  // rises).
  // An exact fit: below this the energy is rounding noise (the local step evaluates it as zᵀQz − 2ℓᵀz + |v'|²).
  const double floor = 1e-15 * solver.target_energy();
  const bool starts_only = options.coarse_only && options.rigid_starts && picked.empty() &&
                           !rigid_starts_need_pca(handles, P) && !fewer_dimensions &&
                           !(e_rms(start.state.error) <= kStartsOnlyERms);
  const int max_iterations = (options.coarse_only && !picked.empty()) || starts_only ? 0 : options.max_iterations;
  struct Run {
    State current;
    Eigen::MatrixXd best_flat;  // (only the flat: its coordinates are 8·H·N bytes)
    double best_error = 0;
    int iterations = 0, newton_steps = 0;
    std::vector<double> history;
  };
  auto converge = [&](State state, const std::string& label) {
    Run run;
    run.current = std::move(state);
    State& current = run.current;
    run.best_flat = current.flat;
    run.best_error = current.error;
    int& iteration = run.iterations;
    // Iterations from `current` (a fresh L-BFGS history), `budget` at most, until the energy falls by less than
    // `tolerance` of itself over `window` of them.
    auto iterate_until = [&](int budget, int window, double tolerance) {
      std::vector<double> objectives = {current.objective};
      Iteration iterate(solver, options);
      for (int k = 1; k <= budget && !stop && current.error > floor; ++k) {
        current = iterate(current);
        ++iteration;
        objectives.push_back(current.objective);
        run.history.push_back(current.error);
        if (current.error < run.best_error) run.best_flat = current.flat, run.best_error = current.error;
        report(label + (weighted ? "weighted iteration " : "iteration ") + std::to_string(iteration),
               iteration + run.newton_steps, current.error);  // (the events' indices count the steps too)
        if (k >= window && objectives[k - window] - objectives[k] < tolerance * objectives[k]) return;
      }
    };
    // Small problems: Gauss–Newton steps from the best flat, where the iterations stopped above an exact fit
    // (detail/flat_newton.h: they converge where the iterations crawl, with few spare equations per vertex).
    const int flat_rows = static_cast<int>(solver.rows().rows());
    const double newton_work = detail::newton_work(n, handles, flat_rows);
    // The best flat's state: the current one where that is it, else evaluated again.
    auto best_state = [&] { return current.flat == run.best_flat ? current : solver.evaluate(run.best_flat, false); };
    auto newton = [&] {
      if (weighted || stop || !(e_rms(run.best_error) > kExactStart) || newton_work <= 0 ||
          newton_work > kNewtonStepWork || 4 * handles * flat_rows > kNewtonUnknowns)
        return;
      State polished = best_state();
      const int steps = static_cast<int>(std::min<double>(kNewtonSteps, kNewtonWork / newton_work));
      const int before = run.newton_steps;
      polished = detail::newton_steps(solver, std::move(polished), steps, kNewtonGain, floor,
                                      [&](int step, const State& s) {
                                        run.history.push_back(s.error);
                                        run.newton_steps = before + step;
                                        report(label + "Gauss-Newton step " + std::to_string(before + step),
                                               iteration + before + step, s.error);
                                        return !stop;
                                      });
      if (polished.error < run.best_error) {
        run.best_flat = polished.flat, run.best_error = polished.error;
        current = std::move(polished);
      }
    };
    iterate_until(max_iterations, options.tolerance_window, options.relative_tolerance);
    if (max_iterations > 0) newton();
    // Where they and the steps stopped above an exact fit, on small problems of an affine fit, the iterations go on
    // from the best flat under the longer window, and the Gauss–Newton steps after them.
    if (max_iterations > 0 && small && !weighted && !options.rigid_starts && !stop &&
        !(e_rms(run.best_error) < kExactStart) && e_rms(run.best_error) < kLongERms) {
      current = best_state();
      iterate_until(kLongIterationsFactor * max_iterations, kLongWindow, kLongTolerance);
      newton();
    }
    return run;
  };
  Run run = converge(std::move(start.state), "");
  // (Not where no iterations run: the runner-up start, as it is, cannot beat the best one.)
  if (second && !stop && !starts_only && !(e_rms(run.best_error) < kExactStart)) {
    Run other = converge(std::move(second->state), "runner-up start: ");
    const bool better = other.best_error < run.best_error;
    report(std::string("runner-up start (") + second->kind + ") " + (better ? "kept" : "dropped"), -1,
           std::min(other.best_error, run.best_error));
    if (better) {
      run = std::move(other);
      result.start_fraction = second->fraction;
      result.start = second->kind;
    }
  }
  result.history.insert(result.history.end(), run.history.begin(), run.history.end());
  result.newton_steps = run.newton_steps;
  State& current = run.current;
  const Eigen::MatrixXd& best_flat = run.best_flat;
  const double best_error = run.best_error;
  const int iteration = run.iterations;
  result.stopped_early = stop;
  result.iterations = iteration;

  // Every vertex projected onto the best flat: the current state already is that when it is the best and
  // unweighted (a local step on all vertices saved: 1 s at 200 000 vertices, 100 poses, 40 handles).
  const bool current_is_best = !current.weighted && current.error == best_error && current.flat == best_flat;
  State final_state = current_is_best ? std::move(current) : State();
  current = State();
  if (!current_is_best) final_state = solver.evaluate(best_flat, false);
  result.flat = solver.to_poses(final_state.flat);
  result.coords = std::move(final_state.coords);
  result.squared_error = final_state.error;
  return result;
}

}  // namespace

ClosestFlatResult fit_closest_flat(const Animation& animation, const Eigen::MatrixXd& vertex_transforms,
                                   const Eigen::VectorXd& vertex_errors, int handles, const ClosestFlatOptions& options,
                                   const ProgressCallback& progress) {
  return closest_flat(animation, vertex_transforms, nullptr, vertex_errors, handles, options, progress, nullptr);
}

ClosestFlatResult fit_closest_flat(const Animation& animation, Eigen::MatrixXd&& vertex_transforms,
                                   const Eigen::VectorXd& vertex_errors, int handles, const ClosestFlatOptions& options,
                                   const ProgressCallback& progress) {
  return closest_flat(animation, vertex_transforms, &vertex_transforms, vertex_errors, handles, options, progress,
                      nullptr);
}

}  // namespace hyperskin
