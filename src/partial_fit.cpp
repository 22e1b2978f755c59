// Solving against an existing rig (partial_fit.h): the transforms for given weights, or the weights for given
// transforms, with the refinement's exact block steps (detail/refiner).
#include <hyperskin/partial_fit.h>
#include <hyperskin/skeleton.h>

#include <Eigen/LU>
#include <chrono>
#include <cmath>
#include <memory>

#include "detail/animation_checks.h"
#include "detail/parallel.h"
#include "detail/refiner.h"

namespace hyperskin {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

void check_weights(const Eigen::MatrixXd& weights, int n) {
  if (weights.rows() != n || weights.cols() < 1)
    throw Error(ErrorCode::InvalidInput, "the weights are " + std::to_string(weights.rows()) + " by " +
                                             std::to_string(weights.cols()) + ", but the animation has " +
                                             std::to_string(n) + " vertices (N by H expected)");
  for (int i = 0; i < n; ++i) {
    const auto row = weights.row(i);
    if (!row.allFinite() || row.minCoeff() < 0 || std::abs(row.sum() - 1.0) > 1e-6)
      throw Error(ErrorCode::InvalidInput, "the weights of vertex " + std::to_string(i) +
                                               " are not all finite, non-negative and summing to 1 (sum " +
                                               std::to_string(row.sum()) + ")");
  }
}

/// Sweeps of `step` on the refiner until one gains less than `tolerance` of the objective, the fit is exact
/// (Refiner::exact) or `most` have run (at least one). Every step is an exact block minimisation, so no sweep raises the objective. Returns the sweeps run.
template <class Step>
int sweep(detail::Refiner& refiner, Step&& step, int most, double tolerance, const char* stage,
          const ProgressCallback& progress, bool& stopped) {
  const auto started = std::chrono::steady_clock::now();
  double current = refiner.objective();
  int sweeps = 0;
  for (int it = 1; it <= std::max(1, most); ++it) {
    step();
    ++sweeps;
    const double next = refiner.objective();
    if (progress && !progress(Progress{stage, std::string("sweep ") + std::to_string(it), it, refiner.e_rms(),
                                       seconds_since(started)})) {
      stopped = true;
      break;
    }
    if (!(current - next > tolerance * next) || refiner.exact(next)) break;
    current = next;
  }
  return sweeps;
}

}  // namespace

void validate_partial_fit(const FitOptions& options, KeptHalf kept) {
  validate(options);
  const RefineOptions& r = options.refine;
  const char* given = kept == KeptHalf::weights ? "the weights are given (kept as they are)"
                                                : "the transforms are given (kept as they are)";
  if (kept == KeptHalf::weights && r.max_influences > 0)
    throw Error::about_options(std::string("{max_influences} limits solved weights, but ") + given);
  if (kept == KeptHalf::weights && r.smoothness > 0)
    throw Error::about_options(std::string("{smooth} smooths solved weights, but ") + given);
  if (r.solve_rest) throw Error::about_options(std::string("{solve_rest} needs a full fit, but ") + given);
  if (kept == KeptHalf::transforms && options.skeleton.skeleton)
    throw Error::about_options(std::string("{skeleton} needs the transforms solved, but ") + given);
}

FitResult fit_transforms(const Animation& animation, const Eigen::MatrixXd& weights, const FitOptions& options,
                         const ProgressCallback& progress) {
  validate_partial_fit(options, KeptHalf::weights);
  if (options.skeleton.skeleton)
    throw Error::about_options("{skeleton} with given weights keeps their skeleton too: give the rig "
                               "(fit_skeleton_transforms)");
  detail::check_animation(animation);
  check_weights(weights, animation.num_vertices());
  const detail::ScopedThreads threads(options.threads);
  const auto started = std::chrono::steady_clock::now();
  FitResult result;
  Rig rig;
  rig.weights = weights;
  rig.transforms = solve_transforms(animation.rest, animation.poses, weights);
  if (options.refine.rigid) {
    detail::Refiner refiner(animation, rig, options.refine);
    refiner.project_to_rotations();
    result.refine_iterations =
        sweep(refiner, [&] { refiner.rigid_transforms(); }, options.refine.max_iterations,
              options.refine.relative_tolerance, "transforms", progress, result.stopped_early);
    rig.transforms = refiner.rig(false).transforms;
  }
  result.seconds_refine = seconds_since(started);
  result.rig = std::move(rig);
  result.metrics = compare_to_rig(animation.rest, animation.poses, result.rig);
  result.unrefined_metrics = result.metrics;
  return result;
}

FitResult fit_skeleton_transforms(const Animation& animation, const Rig& skin, const FitOptions& options,
                                  const ProgressCallback& progress) {
  if (!options.skeleton.skeleton || !options.refine.rigid)
    throw Error::about_options("a new clip on a skeleton needs {skeleton} and {rigid}");
  if (!skin.has_skeleton())
    throw Error(ErrorCode::InvalidInput, "the rig has no skeleton (no skeleton.npy: fit it with --skeleton)");
  check_skeleton(skin.parents, skin.joints, skin.num_handles());
  FitOptions plain = options;
  plain.skeleton = {};
  FitResult result = fit_transforms(animation, skin.weights, plain, progress);
  const auto started = std::chrono::steady_clock::now();
  result.rig.parents = skin.parents;
  result.rig.joints = skin.joints;
  result.rigid_metrics = result.metrics;
  if (!options.skeleton.free_bone_lengths && !result.stopped_early) {
    const detail::ScopedThreads threads(options.threads);
    int sweeps = 0;
    result.rig.transforms = skeleton_transforms(animation, result.rig, options.refine.max_iterations,
                                                options.refine.relative_tolerance, &sweeps);
    result.skeleton_passes = sweeps;
    result.metrics = compare_to_rig(animation.rest, animation.poses, result.rig);
    result.unrefined_metrics = result.metrics;
  }
  result.seconds_skeleton = seconds_since(started);
  return result;
}

FitResult fit_weights(const Animation& animation, const Eigen::MatrixXd& transforms, const FitOptions& options,
                      const ProgressCallback& progress) {
  validate_partial_fit(options, KeptHalf::transforms);
  detail::check_animation(animation);
  const int n = animation.num_vertices(), P = animation.num_poses();
  if (transforms.rows() != 12 * P || transforms.cols() < 1)
    throw Error(ErrorCode::InvalidInput, "the transforms have " + std::to_string(transforms.rows()) +
                                             " rows (12 per pose), but the animation has " + std::to_string(P) +
                                             " poses");
  if (!transforms.allFinite()) throw Error(ErrorCode::InvalidInput, "the transforms have NaN or infinite values");
  if (options.refine.rigid)  // the given transforms must be what a rigid rig holds
    if (const auto [p, j] = detail::first_non_rotation(transforms); p >= 0)
      throw Error(ErrorCode::InvalidInput, "the transform of handle " + std::to_string(j) + " in pose " +
                                               std::to_string(p) +
                                               " is not a rotation plus a translation, as --rigid asks");
  const detail::ScopedThreads threads(options.threads);
  const auto started = std::chrono::steady_clock::now();
  const int H = static_cast<int>(transforms.cols());
  Rig start;
  start.transforms = transforms;
  start.weights = Eigen::MatrixXd::Constant(n, H, 1.0 / H);  // feasible; every vertex's QP starts from it
  // First every vertex's own best weights (one exact solve each). With smoothness, sweeps from there: each lowers
  // error + λ·roughness, and since no weights have a lower error, the roughness can only fall below theirs (from
  // uniform weights, Gauss–Seidel spreads the data term a ring per sweep and stops far from converged).
  RefineOptions plain = options.refine;
  plain.smoothness = 0;
  detail::Refiner own(animation, start, plain);
  own.weights();
  FitResult result;
  result.refine_iterations = 1;
  start.weights = own.rig(false).weights;
  detail::Refiner refiner(animation, start, options.refine);
  if (options.refine.smoothness > 0)
    result.refine_iterations += sweep(refiner, [&] { refiner.weights(); }, options.refine.max_iterations,
                                      options.refine.relative_tolerance, "weights", progress, result.stopped_early);
  result.seconds_refine = seconds_since(started);
  result.rig = refiner.rig(false);
  result.metrics = compare_to_rig(animation.rest, animation.poses, result.rig);
  result.unrefined_metrics = result.metrics;
  return result;
}

FitResult fit_with_locked_handles(const Animation& animation, const Eigen::MatrixXd& transforms,
                                  const std::vector<int>& locked, const FitOptions& options,
                                  const ProgressCallback& progress) {
  const int H = static_cast<int>(transforms.cols());
  std::vector<char> mask(H, 0);
  for (int j : locked) {
    if (j < 0 || j >= H)
      throw Error(ErrorCode::InvalidArgument, "locked handle " + std::to_string(j) + " is not one of the " +
                                                  std::to_string(H) + " handles (0 to " + std::to_string(H - 1) + ")");
    if (mask[j]) throw Error(ErrorCode::InvalidArgument, "handle " + std::to_string(j) + " is locked twice");
    mask[j] = 1;
  }
  FitResult result = fit_weights(animation, transforms, options, progress);  // checks the options and inputs
  if (static_cast<int>(locked.size()) == H || result.stopped_early) return result;
  const detail::ScopedThreads threads(options.threads);
  const auto started = std::chrono::steady_clock::now();
  detail::Refiner refiner(animation, result.rig, options.refine);
  refiner.set_locked(mask);
  const bool rigid = options.refine.rigid;
  result.refine_iterations += sweep(
      refiner,
      [&] {
        if (rigid)
          refiner.rigid_transforms();
        else
          refiner.affine_transforms();
        refiner.weights();
      },
      options.refine.max_iterations, options.refine.relative_tolerance, "refine", progress, result.stopped_early);
  result.seconds_refine += seconds_since(started);
  result.rig = refiner.rig(false);
  result.metrics = compare_to_rig(animation.rest, animation.poses, result.rig);
  result.unrefined_metrics = result.metrics;
  return result;
}

}  // namespace hyperskin
