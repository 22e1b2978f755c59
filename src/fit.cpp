// The whole method (fit.h): checks, normalisation, Steps 1–3, the refinement, and the metrics.
#include <hyperskin/fit.h>

#include <algorithm>
#include <chrono>
#include <functional>
#include <limits>
#include <map>
#include <optional>
#include <cmath>
#include <cstdio>

#include "detail/animation_checks.h"
#include "detail/parallel.h"
#include "detail/small_problem.h"

namespace hyperskin {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

/// Maps 12P transforms fitted in normalised coordinates u = (x − c)/s back to the input's units:
/// T(x) = s·T_n((x − c)/s) + c, i.e. linear part L unchanged and translation t' = s·t + c − L·c.
void denormalize_transforms(Eigen::MatrixXd& transforms, const Eigen::Vector3d& centre, double scale) {
  const int P = static_cast<int>(transforms.rows() / 12);
  for (int j = 0; j < transforms.cols(); ++j)
    for (int p = 0; p < P; ++p) {
      Eigen::Matrix<double, 3, 4> t = transform_at(transforms, p, j);
      for (int k = 0; k < 3; ++k)
        t(k, 3) = scale * t(k, 3) + centre(k) - (t(k, 0) * centre(0) + t(k, 1) * centre(1) + t(k, 2) * centre(2));
      set_transform_at(transforms, p, j, t);
    }
}

/// A measured value for a message: 4 significant digits.
std::string short_number(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%.4g", v);
  return text;
}

/// A fit at or below this E_RMS is exact (the performance issue's measure: an animation that is linear blend skinning
/// with at most H bones is fitted below it).
constexpr double kExactERms = 1e-3;
/// A flat at or below this E_RMS is near an exact rig: where the rig is above kExactERms the fit then looks for one
/// with fewer handles (retry_with_fewer_handles).
constexpr double kNearlyExactERms = 1e-2;
/// The retry of an affine fit from a rigid rig (refine_from_rigid): its first passes, and the E_RMS below which it
/// goes on whatever the affine rig's.
constexpr int kRigidRetryPasses = 30;
constexpr double kRigidRetryERms = 0.1;
/// The retry through one handle more (through_one_more_handle): its test's iterations and the gain it asks for, and
/// the handles left out whose rigs are refined in full.
constexpr int kThroughMoreTestIterations = 100;
constexpr double kThroughMoreGain = 0.5;
constexpr int kThroughMoreCandidates = 2;
/// The retry of a rigid fit from the dense affine fit (refine_from_affine) runs where the best half of the vertices
/// carry less than kAffineRetryShare of the rig's squared error (best_half_share), or where the rig's E_RMS is below
/// kAffineRetryRatio times its flat's.
constexpr double kAffineRetryShare = 0.15;
constexpr double kAffineRetryRatio = 0.5;

FitResult fit_animation(const Animation& animation, const FitOptions& options, const ProgressCallback& progress,
                        bool retry_exact);

/// The events of a fit or refinement run inside this one, relayed with `prefix` before their messages; `stop` turns
/// true once the relay asks to stop. (relay and stop must outlive the callback.)
ProgressCallback prefixed(const ProgressCallback& relay, std::string prefix, bool& stop) {
  return [&relay, &stop, prefix = std::move(prefix)](const Progress& event) {
    Progress e = event;
    e.message = prefix + event.message;
    if (!relay(e)) stop = true;
    return !stop;
  };
}

/// Steps 1 and 2 for `handles` handles. Step 2's starts made of rigid motions (ClosestFlatOptions::rigid_starts, in
/// the automatic choice) come from the trajectories, not from Step 1's transforms: there Step 2 is tried without them
/// first, and Step 1 runs only where none of those starts applies (one handle, known beforehand; else
/// ClosestFlatResult::needs_vertex_transforms) or where Step 2 runs its PCA starts too (rigid_starts_need_pca, known
/// beforehand; trajectories that may be an exact rig's, known in Step 2). Measured on pcow H=18 `--rigid -K 4`:
/// Step 1 took 0.04–0.10 s and 57 MB there.
/// @param[in]  unit            the animation in the fit's normalised coordinates
/// @param[in]  step1_progress  receives Step 1's event (also where it is not needed); progress, Step 2's
/// @param[out] step1_seconds   Step 1's time (0 where it did not run)
ClosestFlatResult steps_one_and_two(const Animation& unit, const FitOptions& options, int handles,
                                    const ProgressCallback& step1_progress, const ProgressCallback& progress,
                                    double& step1_seconds) {
  step1_seconds = 0;
  const ClosestFlatOptions& flat = options.closest_flat;
  const int P = unit.num_poses();
  bool asked = false;  // Step 2 ran without Step 1's transforms and asked for them
  if (flat.rigid_starts && flat.start_fraction == 0 && handles > 1 && !rigid_starts_need_pca(handles, P)) {
    if (step1_progress)
      step1_progress(Progress{"vertex_transforms", "not needed: Step 2 starts from rigid motions of the trajectories",
                              -1, -1.0, 0.0, true});
    ClosestFlatResult step2 = fit_closest_flat(unit, Eigen::MatrixXd(), Eigen::VectorXd(), handles, flat, progress);
    if (!step2.needs_vertex_transforms) return step2;
    asked = true;
  }
  const auto t = std::chrono::steady_clock::now();
  const int n = unit.num_vertices();
  // With Step 2's coarse phase, Step 2 uses Step 1's transforms of the innermost coarse level's vertices only.
  const std::vector<int> coarse = innermost_coarse_vertices(n, P, flat.subsample_vertices, handles);
  // (Step 1's 12P transforms per vertex are freed as soon as Step 2 has chosen its start.)
  VertexTransformsResult step1 = estimate_vertex_transforms(unit, options.vertex_transforms, coarse);
  step1_seconds = seconds_since(t);
  if (step1_progress)
    step1_progress(Progress{"vertex_transforms",
                            asked ? "per-vertex transforms estimated after all: Step 2's PCA starts need them"
                                  : "per-vertex transforms estimated",
                            -1, -1.0, step1_seconds, true});
  return fit_closest_flat(unit, std::move(step1.transforms), step1.errors, handles, flat, progress);
}

/// A fit of H handles that came near an exact rig but missed it, retried with fewer handles: the fewest B < H whose
/// Step-2 flat is within kNearlyExactERms (Steps 1 and 2 only, for 1, 2, 4, … handles up to H − 1, then bisection);
/// where B's flat is exact (kExactERms), full fits of B and, where that is not exact, B + 1 handles with the same
/// options. The best of them that is better than `rig_e_rms` replaces result.rig, padded with copies of its handles
/// that no vertex uses, and sets result.exact_handles, with a warning.
/// @param[in] unit       the animation in the fit's normalised coordinates
/// @param[in] rig_e_rms  the E_RMS of result.rig
void retry_with_fewer_handles(const Animation& unit, const FitOptions& options, int H, double rig_e_rms,
                              const ProgressCallback& relay, FitResult& result) {
  // Where the poses are too few to show the bone count (4B > 3P), any flat that holds the bones' flat fits, and Step 2
  // can end on one that does not hold the bones, or crawl with the extra handles: the rigid starts then miss the bones
  // (the cylinder's 4 rigid bones with 5, 6 or 8 handles: E_RMS 0.006–0.009). A flat of fewer handles that still
  // fits is the bones' own (or near it), and Step 2 is fast there. The flats of fewer handles are nearly exact from B
  // on (B − 1 handles leave a bone out), but not always below 1e-3 past B (the crawl), hence the looser test for the
  // search.
  const int n = unit.num_vertices(), P = unit.num_poses();
  bool stop = false;
  auto labelled = [&](int handles) {  // the events of a fit of fewer handles, named so
    return prefixed(relay, "(exact rig? " + std::to_string(handles) + " handles) ", stop);
  };
  std::map<int, double> flat_e_rms;  // of the counts tried
  auto flat_fits = [&](int handles) {
    flat_e_rms[handles] = std::numeric_limits<double>::infinity();
    try {
      double step1_seconds = 0;
      const ClosestFlatResult step2 = steps_one_and_two(unit, options, handles, {}, labelled(handles), step1_seconds);
      flat_e_rms[handles] = e_rms_from_squared_error(step2.squared_error, n, P, 1.0);
    } catch (const Error&) {  // (counts as a flat that does not fit; the fit of H handles stands)
    }
    return !stop && flat_e_rms[handles] <= kNearlyExactERms;
  };
  int lo = 0, hi = 1;  // invariant once the doubling ends: lo's flat does not fit (0: none tried), hi's does
  while (!flat_fits(hi)) {
    if (stop || hi == H - 1) return;
    lo = hi;
    hi = std::min(2 * hi, H - 1);
  }
  while (hi - lo > 1 && !stop) {
    const int mid = lo + (hi - lo) / 2;
    (flat_fits(mid) ? hi : lo) = mid;
  }
  // An exact rig's flat of its B bones is exact (rounding level); a real animation's flats fall smoothly with the
  // count, so the fewest handles within kNearlyExactERms fit it only to about that (no fits of fewer handles then).
  if (stop || !(flat_e_rms[hi] <= kExactERms)) return;
  FitResult best;
  int best_handles = 0;
  for (int handles = hi; handles <= std::min(hi + 1, H - 1) && !stop; ++handles) {
    FitOptions fewer = options;
    fewer.handles = handles;
    try {
      FitResult r = fit_animation(unit, fewer, labelled(handles), false);
      if (!r.stopped_early && r.metrics.e_rms < (best_handles > 0 ? best.metrics.e_rms : rig_e_rms))
        best = std::move(r), best_handles = handles;
    } catch (const Error&) {  // (the fit of H handles stands)
    }
    if (best_handles > 0 && best.metrics.e_rms <= kExactERms) break;
  }
  if (stop || best_handles == 0) return;
  const int B = best_handles;
  Rig padded;
  padded.weights = Eigen::MatrixXd::Zero(n, H);
  padded.weights.leftCols(B) = best.rig.weights;
  padded.transforms.resize(12 * P, H);
  for (int j = 0; j < H; ++j) padded.transforms.col(j) = best.rig.transforms.col(j % B);
  padded.rest = best.rig.rest;
  result.rig = std::move(padded);
  result.exact_handles = B;
  result.warnings.push_back("the fit of " + std::to_string(H) + " handles stopped at E_RMS " +
                            short_number(rig_e_rms) + ", but " + std::to_string(B) +
                            " affine handles fit this animation nearly exactly and the fit of " + std::to_string(B) +
                            " handles reaches E_RMS " + short_number(best.metrics.e_rms) + ": kept that, with " +
                            std::to_string(H - B) + (H - B == 1 ? " more handle" : " more handles") +
                            " (copies of its handles) that no vertex uses");
}

struct RigAndError {
  Rig rig;
  double e_rms = 0;
};

/// The retry of an affine fit (dense or sparse) on a small problem whose rig is not exact: the rigid refinement from
/// Step 3's rig (its three starts: the flat's rigid points, the largest weights, the trajectories' clusters), then the
/// refinement with the fit's own options from that rigid rig. Exact rigid rigs whose affine fit ended in a poor basin
/// come back so (random exact rigs, `hyperskin_bench --exact-rigs 300`, seeds 1–3: dense misses 17 → 11; a 7-bone
/// tube of 160 vertices and 6 poses, dense E_RMS 2.50 → 7.3e-7). The rigid refinement first runs kRigidRetryPasses
/// passes without Gauss–Newton steps and goes on only where it is then below `bar`: a noisy animation's rigid rig is
/// far above its affine one (`hyperskin example` 1152 × 12, H = 6: 8.59 against 3.40), so such fits pay for those
/// passes alone. Returns the rig and its E_RMS, or nothing where the rigid rig stayed above the bar or the fit was
/// asked to stop.
/// @param[in] unit      the animation in the fit's normalised coordinates
/// @param[in] clusters  Step 2's rigid k-means on all vertices, or null (refine_rig)
std::optional<RigAndError> refine_from_rigid(const Animation& unit, const Rig& step3_rig, const RefineOptions& refine,
                                             const RigidClusters* clusters, double bar, const ProgressCallback& relay) {
  bool stop = false;
  const ProgressCallback labelled = prefixed(relay, "(from a rigid rig) ", stop);  // (its events, named so)
  auto e_rms = [&](const Rig& rig) { return compare_to_rig(unit.rest, unit.poses, rig).e_rms; };
  RefineOptions rigid = refine;
  rigid.rigid = true;
  rigid.max_iterations = std::min(refine.max_iterations, kRigidRetryPasses);
  rigid.newton_steps = 0;
  const RefineResult short_run = refine_rig(unit, step3_rig, rigid, labelled, clusters);
  if (stop || !(e_rms(short_run.rig) < bar)) return std::nullopt;
  rigid.max_iterations = refine.max_iterations;
  rigid.newton_steps = refine.newton_steps;
  const RefineResult rigid_run = refine_rig(unit, short_run.rig, rigid, labelled, clusters);
  if (stop) return std::nullopt;
  RefineResult affine_run = refine_rig(unit, rigid_run.rig, refine, labelled);
  if (stop) return std::nullopt;
  const double error = e_rms(affine_run.rig);
  return RigAndError{std::move(affine_run.rig), error};
}

/// The fit that a retry needs to be exact: fit_animation without its retries (retry_exact false). Returns it, or
/// nothing where it failed or ends above kExactERms (`outcome` "not exact") or was asked to stop (`stop`, which
/// `progress` sets; `outcome` as it was).
std::optional<FitResult> exact_fit(const Animation& unit, const FitOptions& options, const ProgressCallback& progress,
                                   const bool& stop, std::string& outcome) {
  FitResult fitted;
  try {
    fitted = fit_animation(unit, options, progress, false);
  } catch (const Error&) {
    outcome = "not exact";
    return std::nullopt;
  }
  if (stop || fitted.stopped_early) return std::nullopt;
  if (!(fitted.metrics.e_rms <= kExactERms)) {
    outcome = "not exact";
    return std::nullopt;
  }
  return fitted;
}

/// The share of the squared error Σ_i vertex_rms_i² that the best half of the vertices carry (the ⌊N/2⌋ smallest: 0
/// for a single vertex; 0 where an error is not finite, 1 where all are 0).
/// Noise on an animation that a rig otherwise fits spreads its error over every vertex, and so does a rigid rig of an
/// animation that is not rigid: 0.17 to 0.39 on 95 of 96 rigid fits (`--rigid` and `-K 4`) of few-pose exact rigs with
/// noise of 1e-5 and 1e-4 of the diagonal on the poses (the 96th stalled at 2.3 times the noise's E_RMS: 0.06), 0.23 to
/// 0.36 on 30 rigid fits of affine ones (an i.i.d. Gaussian error of 12 coordinates per vertex gives about a third). A
/// rig that stalled in a wrong basin errs where it is wrong: 0.0045 to 0.15 in 13 of the 16 stalled rigid fits measured
/// (refine_from_affine; 0.19 to 0.25 in the other three).
double best_half_share(const Eigen::VectorXd& vertex_rms) {
  if (!vertex_rms.allFinite()) return 0.0;  // (a rig that is not finite somewhere: not noise)
  std::vector<double> squared(vertex_rms.size());
  for (Eigen::Index i = 0; i < vertex_rms.size(); ++i) squared[i] = vertex_rms(i) * vertex_rms(i);
  const size_t best = squared.size() / 2;
  std::nth_element(squared.begin(), squared.begin() + best, squared.end());
  double total = 0, low = 0;
  for (size_t k = 0; k < squared.size(); ++k) (k < best ? low : total) += squared[k];
  total += low;
  return total > 0 ? low / total : 1.0;
}

/// The retry of a rigid fit (with or without a limit K) from the dense affine fit (RefineOptions::no_affine_retry).
/// Where the poses are too few to show the bone count (4H ≥ 3P), a rigid fit can stall short of an exact rig that the
/// dense affine fit reaches: its Step 2 (ClosestFlatOptions::rigid_starts) has the start from the mesh's pieces fitted
/// apart only where it is exact and not the longer iterations of small affine fits, no retry from the rigid refinement
/// of a dense Step 3's rig follows, and the rigid refinement from its flat ends in another basin. Random exact rigs
/// (`hyperskin_bench --exact-rigs 300`, seeds 4–6, which no rule was tuned on): a 7-bone tube with 4 poses and a bone
/// turning in 2 of them (`--rigid` E_RMS 0.0129, `-K 4` 0.0131), a warped 7-bone tube like it (0.00122) and 4 pieces of
/// 10 bones in all with 10 poses (0.00132), where the dense fit is exact (through its retry from a rigid rig on the
/// first two, the start from the pieces fitted apart on the third) and the rigid refinement from its rig ends at 3.7e-5
/// to 9.4e-5 (8.7e-8 on the pieces). So: the dense affine fit of H handles with all of Step 2's starts and Step 3 on
/// all vertices (not rigid_starts, coarse_only or no_extra_starts; its retry from a rigid rig whatever no_rigid_retry
/// says, which is for affine fits; the fit's other options), and where it is exact, the fit's own refinement from its
/// rig.
/// The dense fit costs about as much as the rigid one, and on a noisy animation it is not exact either: so it runs only
/// where the rigid rig's error does not look like noise's. Noise spreads its error over the vertices, and so does a
/// rigid fit of an animation that is not rigid (best_half_share at least 0.17 on 125 such fits; the 126th, a noisy fit
/// stalled at 2.3 times the noise's E_RMS, had 0.06 and is retried, as under the earlier test); noise limits the rig
/// and its flat alike (on those 96 noisy few-pose fits the rig ended at 0.54 to 1.45 times its flat, while a rigid fit
/// of an affine animation can end at any multiple of its flat, 1.0 to 8.5e5 on 30 of them). The retry runs where the
/// best half of the vertices carry less than kAffineRetryShare of the squared error, or the rig is below
/// kAffineRetryRatio times its flat (the rigid starts' flat poor, and the basin found from it perhaps too): the four
/// above had shares of 0.0045 to 0.078 and ratios of 0.019 to 6. Until session 34 the test was the worst tenth's share
/// (at least 0.45 ran it), which let 10 of the 16 stalled fits of best_half_share's comment through as noise (the best
/// half 3); of the 7 that the best half catches (worst tenths of 0.31 to 0.44, best halves of 0.10 to 0.15), five are
/// of pieces, now exact from Step 2's start from the pieces anyway, and two the `-K 4` fits of tubes with a bone that
/// turns in 2 of 4 poses (tests/exact_rigs.h, tube_with_a_bone_moving_twice): the 7 bones, 32 rings, seed 1 is now
/// mended (1.98 → 2.8e-6), the other's dense fit is not exact. That tube's `--rigid` fit (1.12, best half 0.25, 22
/// times its flat) still passes as noise, where the retry would end at 5.9e-5. Without a test the 24 noisy `--rigid`
/// fits of seed 1 took 9.0 → 21.9 s for the same rigs.
/// Returns that rig and its E_RMS, or nothing; `outcome` says how far it went ("like noise" where the test stopped it;
/// "not exact", also where the dense fit or the refinement from it failed; "refined"; "stopped" where the fit was
/// asked to stop).
/// @param[in] unit        the animation in the fit's normalised coordinates
/// @param[in] options     the fit's effective options (refine.rigid set)
/// @param[in] rig_e_rms   the rigid rig's E_RMS, and flat_e_rms its flat's (Step 2)
/// @param[in] vertex_rms  the rigid rig's Metrics::vertex_rms
/// @param[in] clusters    Step 2's rigid k-means on all vertices, or null (refine_rig)
std::optional<RigAndError> refine_from_affine(const Animation& unit, const FitOptions& options,
                                              double rig_e_rms, double flat_e_rms, const Eigen::VectorXd& vertex_rms,
                                              const RigidClusters* clusters, const ProgressCallback& relay,
                                              std::string& outcome) {
  if (!(best_half_share(vertex_rms) < kAffineRetryShare) && !(rig_e_rms < kAffineRetryRatio * flat_e_rms)) {
    outcome = "like noise";
    return std::nullopt;
  }
  bool stop = false;
  const ProgressCallback labelled = prefixed(relay, "(from an affine rig) ", stop);  // (its events, named so)
  outcome = "stopped";
  FitOptions affine = options;
  affine.refine.rigid = false;
  affine.refine.max_influences = 0;
  affine.closest_flat.rigid_starts = false;  // (what effective_options sets for a rigid fit, undone)
  affine.closest_flat.coarse_only = false;
  affine.closest_flat.no_extra_starts = false;  // (set where fit() fits again without them: the pieces' start is one)
  affine.simplex.coarse_only = false;
  affine.refine.no_rigid_retry = false;
  affine.skeleton = SkeletonOptions{};
  const std::optional<FitResult> dense = exact_fit(unit, affine, labelled, stop, outcome);
  if (!dense) return std::nullopt;  // (the rigid fit stands)
  RefineResult run;
  try {
    run = refine_rig(unit, dense->rig, options.refine, labelled, clusters);
  } catch (const Error&) {
    outcome = "not exact";
    return std::nullopt;
  }
  if (stop) return std::nullopt;
  outcome = "refined";
  const double error = compare_to_rig(unit.rest, unit.poses, run.rig).e_rms;
  return RigAndError{std::move(run.rig), error};
}

/// The retry of an affine fit through one handle more (RefineOptions::no_extra_handle_retry). Where the poses are too
/// few to show the bone count (4H ≥ 3P), an exact rig's fit of H handles can stall far from it while the fit of H + 1
/// is exact: random exact rigs (`hyperskin_bench --exact-rigs 300`, seed 2), three single tubes of 6 and 8 affine
/// bones with 4 and 6 poses, E_RMS 0.20, 0.093 and 0.75 with H handles, 1.7e-4, 2.4e-4 and 2.0e-6 with H + 1. The
/// flat of H + 1 does not hold the bones' flat (its vertices' coordinates span all H dimensions), but leaving out the
/// right handle and refining comes back to the bones. So:
/// - a test: the flat of H + 1 handles (Steps 1 and 2 without the extra starts, at most kThroughMoreTestIterations
///   iterations) must be at most kThroughMoreGain times the flat of H handles (not the rig: with a limit K the rig
///   can be far above its flat by design, and one handle more gains nothing there). On those three it was at 8e-6,
///   0.027 and 0.16 (ratios below 0.3); on noisy small animations, where one handle more gains little, at 0.88 to 7
///   times it (18 few-pose exact rigs with noise of 1e-5 of the diagonal on the poses): they pay for this test alone;
/// - the fit of H + 1 handles with the same options (without this retry of its own), which must be exact;
/// - each of its handles left out in turn, the weights renormalised (a vertex on that handle alone goes to the first
///   handle), ranked by the E_RMS after one refinement pass (on the three, the first ranked led to an exact rig);
/// - the full refinement from the kThroughMoreCandidates best.
/// Returns the best rig and its E_RMS, or nothing; `outcome` says how far it went ("no gain", also where the test's
/// fit failed; "not exact", also where the fit of H + 1 failed; "refined"; "stopped" where the fit was asked to stop).
/// (Where fit() fits again without Step 2's extra starts, the second fit runs this retry too.)
/// @param[in] unit        the animation in the fit's normalised coordinates
/// @param[in] flat_e_rms  the E_RMS of the fit's flat of H handles (Step 2)
std::optional<RigAndError> through_one_more_handle(const Animation& unit, const FitOptions& options, int H,
                                                   double flat_e_rms, const ProgressCallback& relay,
                                                   std::string& outcome) {
  const auto started = std::chrono::steady_clock::now();
  const int n = unit.num_vertices(), P = unit.num_poses();
  bool stop = false;
  const std::string label = "(through " + std::to_string(H + 1) + " handles) ";
  const ProgressCallback labelled = prefixed(relay, label, stop);
  outcome = "stopped";
  FitOptions more = options;
  more.handles = H + 1;
  try {
    FitOptions quick = more;
    quick.closest_flat.no_extra_starts = true;
    quick.closest_flat.max_iterations = std::min(quick.closest_flat.max_iterations, kThroughMoreTestIterations);
    double step1_seconds = 0;
    const ClosestFlatResult flat = steps_one_and_two(unit, quick, H + 1, {}, labelled, step1_seconds);
    if (stop || flat.stopped_early) return std::nullopt;
    if (!(e_rms_from_squared_error(flat.squared_error, n, P, 1.0) <= kThroughMoreGain * flat_e_rms)) {
      outcome = "no gain";
      return std::nullopt;
    }
  } catch (const Error&) {  // (the fit of H handles stands)
    outcome = "no gain";
    return std::nullopt;
  }
  const std::optional<FitResult> exact = exact_fit(unit, more, labelled, stop, outcome);
  if (!exact) return std::nullopt;
  const FitResult& wider = *exact;
  auto without = [&](int left_out) {
    Rig rig;
    rig.weights.resize(n, H);
    rig.transforms.resize(wider.rig.transforms.rows(), H);
    for (int j = 0, k = 0; j <= H; ++j)
      if (j != left_out) {
        rig.weights.col(k) = wider.rig.weights.col(j);
        rig.transforms.col(k++) = wider.rig.transforms.col(j);
      }
    for (int i = 0; i < n; ++i) {
      const double sum = rig.weights.row(i).sum();
      if (sum > 1e-12) {
        rig.weights.row(i) /= sum;
      } else {  // (on the handle left out alone, up to rounding)
        rig.weights.row(i).setZero();
        rig.weights(i, 0) = 1.0;
      }
    }
    return rig;
  };
  auto e_rms = [&](const Rig& rig) { return compare_to_rig(unit.rest, unit.poses, rig).e_rms; };
  RefineOptions one_pass = options.refine;
  one_pass.max_iterations = 1;
  one_pass.newton_steps = 0;
  std::optional<RigAndError> best;
  try {
    std::vector<std::pair<double, int>> ranked;  // (E_RMS after one pass, the handle left out)
    for (int j = 0; j <= H && !stop; ++j) {
      const double error = e_rms(refine_rig(unit, without(j), one_pass).rig);
      ranked.emplace_back(std::isfinite(error) ? error : std::numeric_limits<double>::infinity(), j);
      stop = !relay(Progress{"refine", label + "handle " + std::to_string(j + 1) + " left out, one pass", j + 1,
                             ranked.back().first, seconds_since(started)});
    }
    if (stop) return std::nullopt;
    std::sort(ranked.begin(), ranked.end());
    for (int c = 0; c < std::min<int>(kThroughMoreCandidates, static_cast<int>(ranked.size())) && !stop; ++c) {
      RefineResult run = refine_rig(unit, without(ranked[c].second), options.refine, labelled);
      if (stop) break;
      const double error = e_rms(run.rig);
      if (!best || error < best->e_rms) best = RigAndError{std::move(run.rig), error};
      if (best->e_rms <= kExactERms) break;
    }
  } catch (const Error&) {  // (the best rig so far, if any; else the fit of H handles stands)
  }
  if (stop) return std::nullopt;
  outcome = "refined";
  return best;
}

FitResult fit_animation(const Animation& animation, const FitOptions& given, const ProgressCallback& progress,
                        bool retry_exact) {
  validate(given);
  const FitOptions options = effective_options(given);
  detail::check_animation(animation);
  const int n = animation.num_vertices(), P = animation.num_poses();
  if (options.handles > n)
    throw Error::about_options("{handles} " + std::to_string(options.handles) + " is more than the " +
                               std::to_string(n) + " vertices");

  const detail::ScopedThreads threads(options.threads);  // for this call only (OpenMP's setting is per thread)

  FitResult result;
  result.warnings = detail::describe_degenerate(animation, options.handles);
  // With 3P + 1 affine handles any animation is reproduced exactly (pure translations, one per pose coordinate), so
  // more cannot lower the error: they would only cost time (minutes, for H in the hundreds).
  const int H = std::min(options.handles, 3 * P + 1);
  if (H < options.handles)
    result.warnings.push_back(std::to_string(options.handles) + " handles are more than the " + std::to_string(H) +
                              " that " + std::to_string(P) + (P == 1 ? " pose" : " poses") +
                              " can tell apart (3P + 1, which already reproduce any animation exactly): fitted " +
                              std::to_string(H) + " handles");

  bool stop = false;
  auto relay = [&](const Progress& event) {
    if (progress && !progress(event)) stop = true;
    return !stop;
  };

  // Normalise: centre on the rest bounding box, unit diagonal.
  const Eigen::Vector3d lo = animation.rest.colwise().minCoeff(), hi = animation.rest.colwise().maxCoeff();
  const Eigen::Vector3d centre = (lo + hi) / 2;
  const double diag = bounding_box_diagonal(animation.rest);
  const double scale = diag > 0 ? diag : 1.0;
  Animation unit;
  unit.rest = (animation.rest.rowwise() - centre.transpose()) / scale;
  unit.faces = animation.faces;
  unit.poses = (animation.poses - centre.replicate(P, n)) / scale;

  auto t = std::chrono::steady_clock::now();
  ClosestFlatResult step2 = steps_one_and_two(unit, options, H, relay, relay, result.seconds_vertex_transforms);
  result.seconds_closest_flat = seconds_since(t) - result.seconds_vertex_transforms;
  result.flat_iterations = step2.iterations;
  result.flat_coarse_iterations = step2.coarse_iterations;
  result.flat_newton_steps = step2.newton_steps;
  result.start_fraction = step2.start_fraction;
  result.start = step2.start;
  result.flat_rows = step2.rows;
  result.flat_left_out_e_rms = step2.left_out_e_rms;
  auto e_rms = [&](double squared) { return e_rms_from_squared_error(squared, n, P, 1.0); };  // unit diagonal
  for (double h : step2.history) result.flat_history.push_back(e_rms(h));
  result.flat_e_rms = e_rms(step2.squared_error);
  if (step2.fewer_bones > 0) {
    result.fewer_handles = step2.fewer_bones;
    result.fewer_handles_e_rms = step2.fewer_bones_e_rms;
    // Any simplex around the points of that flat reproduces it with weights ≥ 0 summing to 1, so a dense affine fit
    // of B handles reaches its error; rigid bones, an influence limit and smoothness are not checked.
    const bool constrained = options.refine.rigid || options.refine.max_influences > 0 || options.refine.smoothness > 0;
    result.warnings.push_back(
        "fewer handles may do: " + std::to_string(step2.fewer_bones) + " affine handles fit this animation to E_RMS " +
        short_number(step2.fewer_bones_e_rms) + " (its vertex trajectories span no more dimensions than a skin of " +
        std::to_string(step2.fewer_bones) + " bones), where " + std::to_string(H) + " were fitted" +
        (constrained ? " (with dense weights; not checked for rigid bones, an influence limit or smoothness)" : ""));
  }
  step2.bones_flat = Eigen::MatrixXd();
  const bool no_iterations = step2.iterations == 0 && step2.coarse_iterations == 0 && step2.newton_steps == 0;
  relay(Progress{
      "closest_flat",
      no_iterations
          ? "flat of the best start (no iterations)"
          : "flat fitted: " + std::to_string(step2.iterations) + " iterations" +
                (step2.coarse_iterations > 0 ? " (after " + std::to_string(step2.coarse_iterations) + " coarse)" : "") +
                (step2.newton_steps > 0 ? " and " + std::to_string(step2.newton_steps) + " Gauss-Newton step" +
                                              (step2.newton_steps > 1 ? "s" : "")
                                        : ""),
      step2.iterations, result.flat_e_rms, result.seconds_closest_flat, true});

  t = std::chrono::steady_clock::now();
  int sweeps = 0;
  auto count_sweeps = [&](const Progress& event) {
    sweeps = std::max(sweeps, event.iteration);
    return relay(event);
  };
  result.rig = simplex_rig(step2.flat, step2.coords, options.simplex, count_sweeps);
  step2.coords = Eigen::MatrixXd();  // (H by N; no longer needed)
  result.simplex_sweeps = sweeps;
  result.seconds_simplex = seconds_since(t);
  {
    Rig unrefined = result.rig;
    denormalize_transforms(unrefined.transforms, centre, scale);
    result.unrefined_metrics = compare_to_rig(animation.rest, animation.poses, unrefined);
  }
  relay(Progress{"simplex", "simplex found: " + std::to_string(sweeps) + " sweeps", sweeps,
                 result.unrefined_metrics.e_rms, result.seconds_simplex, true});

  const RefineOptions& refine = options.refine;
  double rig_e_rms = result.unrefined_metrics.e_rms;  // of result.rig
  // (Step 3's rig, for the retry from a rigid rig; small problems only.)
  const bool rigid_retry = !refine.rigid && !refine.no_rigid_retry && refine.max_iterations > 0 &&
                           refine.smoothness == 0 && !refine.solve_rest && detail::small_problem(n, P, H);
  const Rig step3_rig = rigid_retry ? result.rig : Rig();
  if (refine.max_iterations > 0 && !stop) {
    t = std::chrono::steady_clock::now();
    RefineResult refined = refine_rig(unit, result.rig, refine, relay, &step2.rigid_clusters);
    result.seconds_refine = seconds_since(t);
    result.refine_iterations = refined.iterations;
    for (double h : refined.history) result.refine_history.push_back(e_rms(h));
    for (double h : refined.placement_history) result.refine_placement_history.push_back(e_rms(h));
    for (double h : refined.newton_history) result.refine_newton_history.push_back(e_rms(h));
    // The refinement's last objective is the refined rig's squared error when it has no smoothness term (a pass
    // over the animation saved: 0.6 s at 200 000 vertices, 100 poses, 40 handles).
    const double refined_e_rms = refine.smoothness > 0 || refined.history.empty()
                                     ? compare_to_rig(unit.rest, unit.poses, refined.rig).e_rms
                                     : e_rms(refined.newton_history.empty() ? refined.history.back()
                                                                            : refined.newton_history.back());
    // The plain refinement cannot make the error worse; guard against rounding all the same.
    const bool unconstrained = !refine.rigid && refine.max_influences == 0 && refine.smoothness == 0;
    if (!unconstrained || refined_e_rms <= result.unrefined_metrics.e_rms) {
      result.rig = std::move(refined.rig);
      rig_e_rms = refined_e_rms;
    } else if (refine.solve_rest) {
      result.rig.rest = unit.rest;  // the rest positions it was fitted with: a rig of solve_rest carries its own
    }
    const int steps = static_cast<int>(refined.newton_history.size());
    relay(Progress{"refine",
                   "rig refined: " + std::to_string(refined.iterations) +
                       (refined.iterations == 1 ? " pass" : " passes") +
                       (steps > 0 ? " and " + std::to_string(steps) + " Gauss-Newton step" + (steps == 1 ? "" : "s")
                                  : ""),
                   refined.iterations, refined_e_rms, result.seconds_refine, true});
  }
  if (rigid_retry && !stop && rig_e_rms > kExactERms) {
    t = std::chrono::steady_clock::now();
    std::optional<RigAndError> retried =
        refine_from_rigid(unit, step3_rig, refine, &step2.rigid_clusters, std::max(rig_e_rms, kRigidRetryERms), relay);
    const bool kept = retried && !stop && retried->e_rms < rig_e_rms;
    result.rigid_retry = kept ? "kept" : "dropped";
    result.seconds_refine += seconds_since(t);
    const std::string outcome =
        kept      ? "retried from a rigid rig: better, kept"
        : retried ? "retried from a rigid rig: not better"
        : stop    ? "retry from a rigid rig: stopped"
                  : "no retry from a rigid rig: worse after " + std::to_string(kRigidRetryPasses) + " passes";
    relay(Progress{"refine", outcome, 0, kept ? retried->e_rms : rig_e_rms, result.seconds_refine, true});
    if (kept) result.rig = std::move(retried->rig), rig_e_rms = retried->e_rms;
  }
  // Still not exact where the poses are too few to show the bone count (4H ≥ 3P; H + 1 < 3P + 1 handles, which would
  // fit anything): the retry through one handle more. Dense weights only: with a limit K the fit of H + 1 handles is
  // rarely exact (5 affine tubes of 6 and 8 bones with dense weights, 4 and 6 poses, -K 3 and -K 4: 1 of the 10 came
  // back exact, and the other 9 took 2 to 7 times as long for nothing).
  if (retry_exact && !refine.rigid && (refine.max_influences == 0 || refine.max_influences >= H) &&
      !refine.no_extra_handle_retry && refine.max_iterations > 0 && refine.smoothness == 0 && !refine.solve_rest &&
      detail::small_problem(n, P, H) && !stop && rig_e_rms > kExactERms && 4 * H >= 3 * P && H + 1 < 3 * P + 1 &&
      H + 1 <= n) {
    t = std::chrono::steady_clock::now();
    std::string outcome;
    std::optional<RigAndError> retried = through_one_more_handle(unit, options, H, result.flat_e_rms, relay, outcome);
    const bool kept = retried && !stop && retried->e_rms < rig_e_rms;
    result.extra_handle_retry = kept ? "kept" : outcome == "refined" ? "dropped" : outcome;
    result.seconds_refine += seconds_since(t);
    const std::string with = "through " + std::to_string(H + 1) + " handles";
    const std::string message = kept                   ? "retried " + with + ": better, kept"
                                : outcome == "refined" ? "retried " + with + ": not better"
                                : outcome == "stopped" ? "retry " + with + ": stopped"
                                : outcome == "no gain" ? "no retry " + with + ": their flat is not far lower"
                                                       : "no retry " + with + ": their fit is not exact either";
    relay(Progress{"refine", message, 0, kept ? retried->e_rms : rig_e_rms, result.seconds_refine, true});
    if (kept) result.rig = std::move(retried->rig), rig_e_rms = retried->e_rms;
  }
  // A rigid fit (with or without a limit K) with few poses (4H ≥ 3P) that is still not exact: the retry from the dense
  // affine fit (refine_from_affine). Not with 3P + 1 handles, whose dense fit is exact on any animation.
  if (retry_exact && refine.rigid && !refine.no_affine_retry && refine.max_iterations > 0 && refine.smoothness == 0 &&
      !refine.solve_rest && detail::small_problem(n, P, H) && !stop && rig_e_rms > kExactERms && 4 * H >= 3 * P &&
      H < 3 * P + 1) {
    t = std::chrono::steady_clock::now();
    std::string outcome;
    const Eigen::VectorXd vertex_rms = compare_to_rig(unit.rest, unit.poses, result.rig).vertex_rms;
    std::optional<RigAndError> retried =
        refine_from_affine(unit, options, rig_e_rms, result.flat_e_rms, vertex_rms, &step2.rigid_clusters, relay,
                           outcome);
    const bool kept = retried && !stop && retried->e_rms < rig_e_rms;
    result.affine_retry = kept ? "kept" : outcome == "refined" ? "dropped" : outcome;
    result.seconds_refine += seconds_since(t);
    const std::string message =
        kept                      ? "retried from an affine rig: better, kept"
        : outcome == "refined"    ? "retried from an affine rig: not better"
        : outcome == "stopped"    ? "retry from an affine rig: stopped"
        : outcome == "like noise" ? "no retry from an affine rig: its error is like noise's"
                                  : "no retry from an affine rig: the dense fit is not exact either";
    relay(Progress{"refine", message, 0, kept ? retried->e_rms : rig_e_rms, result.seconds_refine, true});
    if (kept) result.rig = std::move(retried->rig), rig_e_rms = retried->e_rms;
  }
  // A rigid or sparse rig far from a flat that is near an exact rig (retry_with_fewer_handles), with fewer than 3P + 1
  // handles (those fit any animation exactly, so their flat says nothing). Not for dense fits: their rig is as close
  // as their flat (the misses were at 1.1e-3–2.8e-3), and on real data with many handles (compress's 64–100 on
  // horse-gallop) flats fall within 1e-2, where every fit would pay for a search. Not with smoothness, which is not
  // exact by design, nor for a skeleton, which would join the copies. (With an influence limit the rig need not be
  // exact where the flat is: a search then costs its Steps 1 and 2, and where the fewest handles' flat is exact the
  // fits of B and B + 1 handles, and keeps nothing unless it is better.)
  if (retry_exact && !stop && (refine.rigid || refine.max_influences > 0) && H > 2 && H < 3 * P + 1 &&
      refine.smoothness == 0 && !options.skeleton.skeleton && result.flat_e_rms <= kNearlyExactERms &&
      rig_e_rms > kExactERms) {
    t = std::chrono::steady_clock::now();
    retry_with_fewer_handles(unit, options, H, rig_e_rms, relay, result);
    result.seconds_refine += seconds_since(t);
  }
  if (options.skeleton.skeleton && !stop) {
    t = std::chrono::steady_clock::now();
    result.rigid_metrics = compare_to_rig(unit.rest, unit.poses, result.rig);
    SkeletonResult skeleton = fit_skeleton(unit, result.rig, options.skeleton, refine, relay);
    result.seconds_skeleton = seconds_since(t);
    result.skeleton_passes = skeleton.passes;
    result.joint_drift = skeleton.drift;
    for (double& d : result.joint_drift) d *= scale;
    result.rig = std::move(skeleton.rig);
    relay(Progress{"skeleton",
                   "skeleton: " + std::to_string(std::count(result.rig.parents.begin(), result.rig.parents.end(), -1)) +
                       " root(s), " + std::to_string(skeleton.passes) +
                       (skeleton.passes == 1 ? " pass" : " passes"),
                   skeleton.passes, compare_to_rig(unit.rest, unit.poses, result.rig).e_rms, result.seconds_skeleton,
                   true});
  }
  result.stopped_early = stop || step2.stopped_early;

  if (!result.rig.weights.allFinite() || !result.rig.transforms.allFinite() || !result.rig.rest.allFinite())
    throw Error(ErrorCode::Numerical, "the solve produced non-finite values (please report this input)");
  denormalize_transforms(result.rig.transforms, centre, scale);
  if (result.rig.rest.size() > 0) result.rig.rest = (result.rig.rest * scale).rowwise() + centre.transpose();
  if (result.rig.has_skeleton()) {
    result.rig.joints = (result.rig.joints * scale).rowwise() + centre.transpose();
    result.rigid_metrics.diagonal = diag;  // the rest are relative to the diagonal: unchanged by the units
  }
  result.metrics = compare_to_rig(animation.rest, animation.poses, result.rig);
  // Step 2's start from a rigid refinement of the clusters (small problems only) can win its trial and still lead to
  // a worse rig than the others: where it won and the rig is not exact, the fit without it runs too, and the better
  // rig is kept. (Random exact rigs, `hyperskin_bench --exact-rigs 300`, seeds 1–3: without this refit one `--rigid`
  // and two `--rigid -K 4` fits that had been exact missed; with it none.) So too where a rigid fit's start from the
  // pieces won (exact, so an exact rig's flat) and the rig is not: the animation is exactly LBS with bones that are
  // not rigid, and the rigid refinement from the other starts can end lower (30 affine exact rigs of 3 and 4 pieces
  // fitted with `--rigid` and `-K 4`: without this refit 4 of the 60 fits ended 0.9 to 8.3 % higher than before the
  // start, with it none, 2 lower).
  const bool extra_start_won =
      result.start == "refined_clusters" || (result.start == "pieces" && options.refine.rigid);
  if (!stop && !result.stopped_early && extra_start_won && result.metrics.e_rms > kExactERms &&
      !options.closest_flat.no_extra_starts) {
    const std::string from = result.start == "pieces" ? "the pieces' start" : "the refined start";
    relay(Progress{"closest_flat", "not exact from " + from + ": fitting again without the extra starts", 0,
                   result.metrics.e_rms, 0.0, true});
    FitOptions plain = given;
    plain.closest_flat.no_extra_starts = true;
    FitResult other = fit_animation(animation, plain, progress, retry_exact);
    const bool kept = other.metrics.e_rms < result.metrics.e_rms;
    FitResult& winner = kept ? other : result;
    const FitResult& loser = kept ? result : other;
    winner.refit_without_extra_starts = kept ? "kept" : "dropped";
    winner.seconds_vertex_transforms += loser.seconds_vertex_transforms;
    winner.seconds_closest_flat += loser.seconds_closest_flat;
    winner.seconds_simplex += loser.seconds_simplex;
    winner.seconds_refine += loser.seconds_refine;
    winner.seconds_skeleton += loser.seconds_skeleton;
    winner.stopped_early = winner.stopped_early || other.stopped_early;
    return std::move(winner);
  }
  return result;
}

}  // namespace

FitOptions effective_options(const FitOptions& options) {
  FitOptions out = options;
  // A rigid refinement takes from Steps 2 and 3 only a start (the flat's rigid points and the largest weights): the
  // starts made of rigid motions suffice there (ClosestFlatOptions::rigid_starts), and the coarse levels' flat and
  // simplex (coarse_only).
  if (out.refine.rigid) {
    out.closest_flat.rigid_starts = true;
    out.closest_flat.coarse_only = true;
    out.simplex.coarse_only = true;
  }
  return out;
}

FitResult fit(const Animation& animation, const FitOptions& options, const ProgressCallback& progress) {
  return fit_animation(animation, options, progress, true);
}

FitResult fit_to_error(const Animation& animation, const FitOptions& options, double target, int max_handles,
                       std::vector<HandleSearchStep>* steps, const ProgressCallback& progress) {
  if (!(target > 0))
    throw Error(ErrorCode::InvalidArgument, "the target error must be positive (got " + format_option_value(target) + ")");
  const int n = animation.num_vertices(), P = animation.num_poses();
  int top = std::min(n, 3 * P + 1);
  if (max_handles > 0) top = std::min(top, max_handles);
  top = std::max(top, 1);
  std::map<int, FitResult> fits;
  auto run = [&](int H) -> const FitResult& {
    if (auto it = fits.find(H); it != fits.end()) return it->second;
    FitOptions o = options;
    o.handles = H;
    const auto started = std::chrono::steady_clock::now();
    FitResult r = fit(animation, o, progress);
    if (steps)
      steps->push_back({H, r.metrics.e_rms,
                        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count()});
    return fits.emplace(H, std::move(r)).first->second;
  };
  auto meets = [&](int H) { return run(H).metrics.e_rms <= target; };
  auto stopped = [&](int H) { return run(H).stopped_early; };
  // Doubling: lo misses (0: none tried), hi meets.
  int lo = 0, hi = std::min(2, top);
  while (!meets(hi) && !stopped(hi) && hi < top) lo = hi, hi = std::min(top, 2 * hi);
  if (!meets(hi)) {
    FitResult r = run(hi);
    r.warnings.push_back("no handle count up to " + std::to_string(hi) + " reaches E_RMS " +
                         format_option_value(target) + ": kept the fit with " + std::to_string(hi) +
                         " handles (E_RMS " + short_number(r.metrics.e_rms) + ")");
    return r;
  }
  while (hi - lo > 1 && !stopped(hi)) {
    const int mid = lo + (hi - lo) / 2;
    (meets(mid) ? hi : lo) = mid;
  }
  return run(hi);
}

}  // namespace hyperskin
