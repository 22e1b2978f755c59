#pragma once
/// @file fit.h
/// The whole method: Step 1 (vertex_transforms) → Step 2 (closest_flat) → Step 3 (simplex).

#include <hyperskin/closest_flat.h>
#include <hyperskin/metrics.h>
#include <hyperskin/progress.h>
#include <hyperskin/refine.h>
#include <hyperskin/simplex.h>
#include <hyperskin/types.h>
#include <hyperskin/vertex_transforms.h>

namespace hyperskin {

struct FitOptions {
  int handles = 10;  ///< H, the number of handles. Range [1, N].
  VertexTransformsOptions vertex_transforms;
  ClosestFlatOptions closest_flat;
  SimplexOptions simplex;
  RefineOptions refine;  ///< after Step 3; refine.max_iterations = 0 turns it off
};

struct FitResult {
  Rig rig;                    ///< in the input's units: v'_{p,i} = Σ_j W(i,j) T_{p,j} v̄_i
  Metrics metrics;            ///< of the rig's reconstruction against the input
  Metrics unrefined_metrics;  ///< of Step 3's rig, before the refinement
  double seconds_vertex_transforms = 0, seconds_closest_flat = 0, seconds_simplex = 0, seconds_refine = 0;
  int flat_iterations = 0;           ///< Step 2 iterations run on all vertices
  int flat_coarse_iterations = 0;    ///< Step 2 iterations run first on the coarse subset
  double start_fraction = 0;         ///< Step 2's start: the fraction of best-fitted vertices used
  int simplex_sweeps = 0;            ///< Step 3 sweeps run
  double flat_e_rms = 0;             ///< E_RMS of the projection onto the flat (Step 3 keeps it)
  std::vector<double> flat_history;  ///< E_RMS after each Step 2 iteration
  int refine_iterations = 0;         ///< refinement passes run
  /// E_RMS-equivalent of the refinement objective: entry 0 at its start (after projecting onto the constraints),
  /// then after each pass (with smoothness it includes the smoothness term).
  std::vector<double> refine_history;
  /// The same for the passes that first placed the handles without the influence limit (with max_influences).
  std::vector<double> refine_placement_history;
  bool stopped_early = false;         ///< the progress callback asked to stop
  std::vector<std::string> warnings;  ///< things the caller should tell the user (the fit still succeeded)
};

/// Fits a rig with options.handles handles to the animation. Works internally in coordinates centred on the rest
/// pose's bounding box and scaled by its diagonal, so the result does not depend on the input's units.
/// @throws Error(InvalidArgument) for H < 1 or H > N; Error(InvalidInput) for an empty animation or non-finite data.
FitResult fit(const Animation& animation, const FitOptions& options = {}, const ProgressCallback& progress = {});

}  // namespace hyperskin
