#pragma once
/// @file fit.h
/// The whole method: Step 1 (vertex_transforms) → Step 2 (closest_flat) → Step 3 (simplex).

#include <hyperskin/closest_flat.h>
#include <hyperskin/metrics.h>
#include <hyperskin/options.h>
#include <hyperskin/progress.h>
#include <hyperskin/refine.h>
#include <hyperskin/simplex.h>
#include <hyperskin/skeleton.h>
#include <hyperskin/types.h>
#include <hyperskin/vertex_transforms.h>

#include <span>

namespace hyperskin {

/// The most threads a fit may use (OpenMP fails to start far more than this).
inline constexpr int kMaxThreads = 1024;

struct FitOptions {
  /// H, the number of handles. At most N; above 3P + 1 (the most that P poses can tell apart: with 3P + 1 affine
  /// handles any animation is reproduced exactly) the fit uses 3P + 1, with a warning.
  int handles = 10;
  /// Threads for the fit's parallel loops; 0 = OpenMP's default (all cores, or OMP_NUM_THREADS). Results do not depend
  /// on it.
  int threads = 0;
  VertexTransformsOptions vertex_transforms;  ///< Step 1
  ClosestFlatOptions closest_flat;            ///< Step 2
  SimplexOptions simplex;                     ///< Step 3
  RefineOptions refine;                       ///< after Step 3; refine.max_iterations = 0 turns it off
  SkeletonOptions skeleton;                   ///< after the refinement, of a rigid rig (skeleton.h)
};

/// The declarations of FitOptions' own fields (options.h); its four structs have their own.
inline constexpr std::array kFitOptions = {
    declare("handles", &FitOptions::handles, OptionGroup::basic, closed(1),
            "Number of handles H (bones): at most N, and at most 3P + 1 are used"),
    declare("threads", &FitOptions::threads, OptionGroup::basic, closed(0, kMaxThreads),
            "Threads to use (0 = all cores); results do not depend on it"),
};
constexpr const auto& declarations(std::type_identity<FitOptions>) { return kFitOptions; }
static_assert(field_count<FitOptions>() == kFitOptions.size() + 5, "every field of FitOptions needs a declaration");

/// Calls visit(section, info, value) for every declared option of options (options.h), in a fixed order: FitOptions'
/// own (section ""), then "vertex_transforms", "closest_flat", "simplex", "refine" and "skeleton". value points to the field
/// (int*, double* or bool*; pointers to const for const options). Front ends build their flags, keywords and
/// reports with it.
template <class Options, class Visit>
  requires std::is_same_v<std::remove_const_t<Options>, FitOptions>
void for_each_option(Options& options, Visit&& visit) {
  auto in = [&](std::string_view section) {
    return [&, section](const OptionInfo& info, auto value) { visit(section, info, value); };
  };
  for_each_declared(options, in(""));
  for_each_declared(options.vertex_transforms, in("vertex_transforms"));
  for_each_declared(options.closest_flat, in("closest_flat"));
  for_each_declared(options.simplex, in("simplex"));
  for_each_declared(options.refine, in("refine"));
  for_each_declared(options.skeleton, in("skeleton"));
}

/// The declaration of the option with this name (any struct's), or null.
const OptionInfo* find_option(std::string_view name);

/// Checks every option against its declared range, and the combinations: rigid, max_influences, smoothness and
/// solve_rest work inside the refinement, so they need refine.max_iterations > 0; skeleton needs refine.rigid, and
/// free_bone_lengths needs skeleton. (fit() also checks handles
/// against the animation.)
/// @throws Error::about_options naming the options.
void validate(const FitOptions& options);

/// The options that fit() runs with: the given ones and what they imply (refine.rigid turns on
/// closest_flat.rigid_starts, closest_flat.coarse_only and simplex.coarse_only). The fit report records these, so that
/// running them again reproduces the fit.
FitOptions effective_options(const FitOptions& options);

/// The names of the presets, for fit_preset: "default" (FitOptions{}) and "paper".
std::span<const std::string_view> preset_names();

/// The options of a preset (handles stays 10: set it after).
/// "paper" is the authors' algorithm as the paper ran it (../shared/docs/reference-method.md), for reproducing its
/// tables: the plain one-ring in Step 1 (normal_weight 0); in Step 2 the PCA start from the best-fitted half of the
/// vertices (the authors used an absolute residual threshold), all vertices at once (no coarse level), their
/// smallest-singular-value weighting and two iterations of the plain alternation; Step 3's rig with no refinement.
/// bench/RESULTS.md compares its errors with the authors' stored runs.
/// @throws Error(InvalidArgument) for an unknown name, listing the known ones.
FitOptions fit_preset(std::string_view name);

struct FitResult {
  Rig rig;                    ///< in the input's units: v'_{p,i} = Σ_j W(i,j) T_{p,j} v̄_i
  Metrics metrics;            ///< of the rig's reconstruction against the input
  Metrics unrefined_metrics;  ///< of Step 3's rig, before the refinement
  double seconds_vertex_transforms = 0, seconds_closest_flat = 0, seconds_simplex = 0, seconds_refine = 0;
  int flat_iterations = 0;           ///< Step 2 iterations run on all vertices
  int flat_coarse_iterations = 0;    ///< Step 2 iterations run first on the coarse subset
  int flat_newton_steps = 0;         ///< Step 2's Gauss–Newton steps after its iterations (ClosestFlatResult)
  double start_fraction = 0;         ///< Step 2's start: the fraction of best-fitted vertices used (0: not PCA)
  std::string start;                 ///< Step 2's start that won (ClosestFlatResult::start)
  int flat_rows = 0;                 ///< the rows Step 2 iterated on (ClosestFlatResult::rows)
  double flat_left_out_e_rms = 0;    ///< the E_RMS that those rows leave out (ClosestFlatResult::left_out_e_rms)
  int simplex_sweeps = 0;            ///< Step 3 sweeps run
  double flat_e_rms = 0;             ///< E_RMS of the projection onto the flat (Step 3 keeps it)
  std::vector<double> flat_history;  ///< E_RMS after each Step 2 iteration
  int refine_iterations = 0;         ///< refinement passes run
  /// E_RMS-equivalent of the refinement objective: entry 0 at its start (after projecting onto the constraints),
  /// then after each pass (with smoothness it includes the smoothness term).
  std::vector<double> refine_history;
  /// The same for the passes that first placed the handles without the influence limit (with max_influences).
  std::vector<double> refine_placement_history;
  /// The same after each Gauss–Newton step that followed the passes (RefineOptions::newton_steps; empty where none).
  std::vector<double> refine_newton_history;
  /// With skeleton: the rigid rig's metrics before the skeleton's constraint (free bone lengths), each bone's joint
  /// drift (skeleton.h: find_skeleton; in the input's units), the passes run and their time.
  Metrics rigid_metrics;
  std::vector<double> joint_drift;
  int skeleton_passes = 0;
  double seconds_skeleton = 0;
  /// Where fewer handles B than fitted may do (the trajectories span no more dimensions than an exact skin of B
  /// bones, and B affine handles fitted to them reach E_RMS below 1e-3 on every vertex: ClosestFlatResult::fewer_bones;
  /// a dense affine fit of B handles reaches that error, rigid bones and influence limits are not checked): B, and
  /// that E_RMS, with a warning that says so; else 0.
  int fewer_handles = 0;
  double fewer_handles_e_rms = 0;
  /// Where the rigid or sparse fit of H handles came near an exact rig but missed it (its flat at E_RMS 1e-2 or less,
  /// its rig above 1e-3; without smoothness or skeleton, and 2 < H < 3P + 1), the flat of the fewest handles C within
  /// 1e-2 is exact, and the fit of B = C or C + 1 (< H) handles with the same options did better: B. The rig and
  /// metrics are then that fit's B handles and H − B copies of them that no vertex uses, with a warning; the other
  /// fields (Steps 1–3, the refinement's history) describe the fit of H handles, and seconds_refine includes the
  /// retry. Else 0.
  int exact_handles = 0;
  /// Where Step 2's start from a rigid refinement (an extra start of small problems, ClosestFlatOptions::
  /// no_extra_starts), or in a rigid fit its start from the pieces, won and the rig was not exact, the fit ran again
  /// without the extra starts and kept the rig with the lower E_RMS: "kept" where that was the second fit's (all other
  /// fields are then the second fit's), "dropped" where it was the first's; else empty. The seconds then include both
  /// fits.
  std::string refit_without_extra_starts;
  /// Where an affine fit of a small problem was not exact and was refined once more from a rigid rig
  /// (RefineOptions::no_rigid_retry): "kept" where that gave the rig, "dropped" where not; else empty. The refinement's
  /// fields above describe the first refinement; seconds_refine includes the retry.
  std::string rigid_retry;
  /// Where such a fit with 4H ≥ 3P was still not exact and was retried through one handle more
  /// (RefineOptions::no_extra_handle_retry): "kept" where that gave the rig; "dropped" where it ran to the end and was
  /// not better; "no gain" where the flat of H + 1 handles was not far below the rig (or its Steps 1 and 2 failed):
  /// nothing more was tried; "not exact" where the fit of H + 1 handles was not exact (or failed); "stopped" where
  /// the fit was asked to stop; else empty. The refinement's fields above describe the first refinement;
  /// seconds_refine includes the retry (the fit of H + 1 handles too).
  std::string extra_handle_retry;
  /// Where a rigid fit (with or without max_influences) of a small problem with 4H ≥ 3P was not exact and was to be
  /// retried from the dense affine fit (RefineOptions::no_affine_retry): "kept" where that gave the rig; "dropped"
  /// where the refinement from the dense rig was not better; "like noise" where the rig's error looked like noise's
  /// (the best half of the vertices carried at least 15 % of it, and it was not below half its flat's E_RMS):
  /// nothing was tried; "not exact" where the dense fit was not exact (or failed); "stopped" where the fit was
  /// asked to stop; else empty. The refinement's fields above describe the first refinement; seconds_refine includes
  /// the retry (the dense fit too).
  std::string affine_retry;
  bool stopped_early = false;         ///< the progress callback asked to stop
  std::vector<std::string> warnings;  ///< things the caller should tell the user (the fit still succeeded)
};

/// Fits a rig with options.handles handles (at most 3P + 1, see FitOptions::handles) to the animation. Works
/// internally in coordinates centred on the rest pose's bounding box and scaled by its diagonal, so the result does
/// not depend on the input's units.
/// @param[in] progress  optional; receives the stages' events (progress.h) and can ask the fit to stop (it then
///                      returns its best rig so far, with stopped_early set)
/// @throws Error::about_options for options out of range (validate) or H > N; Error(InvalidInput) for an empty
///         animation, sizes that disagree or non-finite data; Error(Numerical) if the solve fails.
FitResult fit(const Animation& animation, const FitOptions& options = {}, const ProgressCallback& progress = {});

/// One fit of fit_to_error's search.
struct HandleSearchStep {
  int handles = 0;
  double e_rms = 0;
  double seconds = 0;
};

/// The fit with the fewest handles whose E_RMS is at most `target` (options.handles is ignored): doubling from 2,
/// then bisection between the last count that missed and the first that met it, each a full fit, up to
/// min(3P + 1, N, max_handles) handles (max_handles 0: no limit beyond those). If no count meets the target, the
/// fit with the most handles, with a warning.
/// @param[out] steps     optional: every fit, in the order run
/// @param[in]  progress  receives every fit's events
/// @throws as fit(), and Error(InvalidArgument) if target is not positive.
FitResult fit_to_error(const Animation& animation, const FitOptions& options, double target, int max_handles = 0,
                       std::vector<HandleSearchStep>* steps = nullptr, const ProgressCallback& progress = {});

}  // namespace hyperskin
