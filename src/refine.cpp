// The refinement's driver (refine.h): the rigid start, then passes of exact block steps on the detail::Refiner
// (detail/refiner), each also tried extrapolated; with a limit K, first the passes that place the handles; on small
// problems, Gauss–Newton steps after them (detail/rig_newton).
#include <hyperskin/metrics.h>
#include <hyperskin/refine.h>

#include <Eigen/Dense>
#include <chrono>
#include <cmath>
#include <memory>
#include <vector>

#include "detail/anderson.h"
#include "detail/levenberg_marquardt.h"
#include "detail/refine_use.h"
#include "detail/refiner.h"
#include "detail/skinning_systems.h"
#include "detail/small_problem.h"

namespace hyperskin {

using detail::Refiner;

/// Most Gauss–Newton steps for the rigid points of the flat (Refiner::rotations_in_span).
constexpr int kSpanRounds = 50;
/// With a limit K: the passes that place the handles first are max_iterations / kPlacementShare at most.
constexpr int kPlacementShare = 4;
/// With a limit K: the weight step chooses each vertex's K handles on the first kFirstSelections passes of the
/// limited phase and on every kSelectionPeriod-th after them; the others keep the supports (Refiner::weights). After
/// the first ones, the stop compares whole periods (a choice and the passes that keep its supports): the passes stop
/// where one period lowered the objective by less than kSelectionPeriod × relative_tolerance of itself, the same rate
/// per pass as elsewhere. Tested pass by pass, the last passes that keep the supports (which converge towards the
/// best rig on those supports) stopped the limited phase where the next choice still gained (pcow `--rigid -K 4`
/// after 60 of its 100 passes). Measured (median of 3, interleaved, 2 threads) against the twenty-eighth session's
/// period of 3 with the stop pass by pass: horse-gallop H=30 `--rigid -K 4` E_RMS 1.1302 → 1.1170 (2.39 → 2.45 s),
/// `-K 8` 0.7526 → 0.7502 (3.96 → 3.52 s), pcow H=18 `-K 4` 5.351 → 5.257 (1.18 → 1.30 s), `-K 8` 4.528 → 4.500
/// (1.25 → 1.36 s), cat-poses H=25 `-K 4` 2.373 → 2.356 (1.54 → 1.63 s). Every 5th pass with the stop pass by pass
/// stopped early (horse-gallop `-K 8` 0.789; the twenty-second session); every 3rd with the periods' stop ran longer
/// for less (horse-gallop `-K 4` 1.112 in 100 passes, pcow `-K 4` 5.309 in 73).
constexpr int kFirstSelections = 5, kSelectionPeriod = 5;
/// Differences that the Anderson-accelerated passes keep.
constexpr int kAndersonMemory = 3;
/// The Gauss–Newton steps after the passes (RefineOptions::newton_steps) run on small problems (detail::small_problem)
/// with at most kNewtonUnknowns motion unknowns (6HP rigid, 12HP affine: the dense system's size) and at most
/// kNewtonWork multiply-adds per system (detail::rig_newton_work).
constexpr double kNewtonWork = 2e9;
constexpr int kNewtonUnknowns = 1200;
/// The Gauss–Newton steps stop once the objective falls by less than 20 % over 3 steps (it is the squared error). At
/// 30 % (random exact rigs, `hyperskin_bench --exact-rigs 300`, seeds 1–3) 4 `--rigid`, 2 `-K 4` and 11 dense fits
/// missed, the steps having stopped on some of them while still gaining (seed 1 #30: 3, 8 and 14 % in its 3 steps);
/// at 20 % 2, 1 and 10 (none new) for 2–5 % more time; at 10 % 2, 0 and 10 (one new) for 13–17 % more.
constexpr int kNewtonWindow = 3;
constexpr double kNewtonWindowRatio = 0.8;
/// Within E_RMS kNearExactERms (an RMS distance of 2e-5 of the diagonal) the steps of the answer's refinement
/// (detail::RefineUse::answer) stop only at less than 5 % over 3 steps: there they crawl while the supports still
/// change, towards an exact rig. The random exact rigs' two `--rigid` misses and one `-K 4` miss at 20 % (seed 1 #21
/// at E_RMS 0.0065, seed 2 #22 at 0.0010 and 0.0023) end at 1.4e-5, 6.9e-4 and 1.7e-7 (60, 20 and 24 steps), and
/// their 2029 fits took 0.4 % more time. In Step 2's refined start as well (RefineUse::flat_start) they took 11 %
/// more, on rigs exact either way.
constexpr double kNearExactERms = 0.02;
constexpr double kNearExactWindowRatio = 0.95;

void validate(const RefineOptions& options) {
  validate_declared(options);
  if (options.max_iterations > 0) return;
  std::vector<std::string> set;  // the options that only the refinement applies
  if (options.rigid) set.push_back("{rigid}");
  if (options.max_influences > 0) set.push_back("{max_influences}");
  if (options.smoothness > 0) set.push_back("{smooth}");
  if (options.solve_rest) set.push_back("{solve_rest}");
  if (set.empty()) return;
  std::string names = set[0];
  for (size_t k = 1; k < set.size(); ++k) names += (k + 1 == set.size() ? " and " : ", ") + set[k];
  throw Error::about_options(names + (set.size() > 1 ? " work" : " works") +
                             " inside the refinement, which {refine_iters} 0 turns off");
}

Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& m) {
  // Where det m > 0 and m is not nearly singular, the nearest rotation is m's orthogonal polar factor, which the
  // scaled Newton iteration X ← (γX + (γX)⁻ᵀ)/2, γ = (|X⁻¹|/|X|)^½, reaches quadratically (Higham 1986): a few
  // closed-form 3 by 3 inverses, about 5 times faster than the SVD below, which had been 17 % of a pcow `--rigid -K 4`
  // fit (one per handle and pose in every transform step). Elsewhere (a reflection, a rank-deficient m, no
  // convergence) the SVD.
  const double det = m.determinant(), size = m.squaredNorm();
  if (std::isfinite(det) && det > 1e-9 * size * std::sqrt(size)) {
    Eigen::Matrix3d x = m;
    for (int it = 0; it < 30; ++it) {
      const Eigen::Matrix3d inverse_t = x.inverse().transpose();
      const double gamma = std::sqrt(std::sqrt(inverse_t.squaredNorm() / x.squaredNorm()));
      const Eigen::Matrix3d next = 0.5 * (gamma * x + inverse_t / gamma);
      const double change = (next - x).squaredNorm();
      x = next;
      // (quadratic convergence: a change of 1e-12 leaves an error near 1e-24)
      if (change <= 1e-24) return x;
      if (!std::isfinite(change)) break;
    }
  }
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d u = svd.matrixU();
  if ((u * svd.matrixV().transpose()).determinant() < 0) u.col(2) = -u.col(2);
  return u * svd.matrixV().transpose();
}

void solve_weights(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& transforms,
                   int max_influences, Eigen::MatrixXd& weights) {
  Animation animation;
  animation.rest = rest;
  animation.poses = poses;
  Rig start;
  start.weights = weights;
  start.transforms = transforms;
  RefineOptions options;
  options.max_influences = max_influences;
  Refiner refiner(animation, start, options);
  refiner.weights();
  weights = refiner.rig(false).weights;
}

Eigen::MatrixXd solve_transforms(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses,
                                 const Eigen::MatrixXd& weights) {
  const int n = static_cast<int>(rest.rows()), P = static_cast<int>(poses.rows() / 3),
            H = static_cast<int>(weights.cols());
  if (rest.cols() != 3 || poses.cols() != n || poses.rows() != 3 * P || weights.rows() != n || H < 1)
    throw Error(ErrorCode::InvalidArgument, "solve_transforms: the sizes of rest, poses and weights disagree");
  // Centred rest positions: T' acts on v − c, so T = [A | t' − A c].
  const Eigen::RowVector3d c = 0.5 * (rest.colwise().minCoeff() + rest.colwise().maxCoeff());
  Eigen::MatrixXd vbar(4, n);
  vbar.topRows<3>() = (rest.rowwise() - c).transpose();
  vbar.row(3).setOnes();
  Eigen::MatrixXd transforms = detail::solve_transforms(vbar, poses, weights.transpose(), {});
  for (int p = 0; p < P; ++p)
    for (int j = 0; j < H; ++j) {
      Eigen::Matrix<double, 3, 4> t = transform_at(transforms, p, j);
      t.col(3) -= t.leftCols<3>() * c.transpose();
      set_transform_at(transforms, p, j, t);
    }
  return transforms;
}

RefineResult refine_rig(const Animation& animation, const Rig& start, const RefineOptions& options,
                        const ProgressCallback& progress, const RigidClusters* clusters) {
  return detail::refine_rig(animation, start, options, progress, clusters, detail::RefineUse::answer);
}

RefineResult detail::refine_rig(const Animation& animation, const Rig& start, const RefineOptions& options,
                                const ProgressCallback& progress, const RigidClusters* clusters, RefineUse use) {
  const int n = animation.num_vertices(), P = animation.num_poses(), H = start.num_handles();
  if (start.weights.rows() != n || start.transforms.rows() != 12 * P || start.transforms.cols() != H ||
      (start.rest.size() > 0 && (start.rest.rows() != n || start.rest.cols() != 3)))
    throw Error(ErrorCode::InvalidArgument, "refine_rig: the rig does not match the animation's size");
  validate(options);

  const auto started = std::chrono::steady_clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count(); };
  const int K = options.max_influences;
  const bool limited = K > 0 && K < H;
  // With a limit K, the handles are first placed without it (see RefineOptions::max_influences).
  RefineOptions unlimited = options;
  unlimited.max_influences = 0;
  auto refiner = std::make_unique<Refiner>(animation, start, limited ? unlimited : options);
  RefineResult result;
  bool stop = false;
  // A progress event's E_RMS comes from the objective already computed when that is the squared error alone (no
  // smoothness term), so that an event costs no pass over the animation (one is 0.6 s at 200 000 vertices, 100
  // poses and 40 handles, and a one-pass refinement sent two events).
  const double diagonal = bounding_box_diagonal(animation.rest);
  auto report = [&](const std::string& message, int iteration, double state_objective) {
    if (!progress) return;
    const double error =
        options.smoothness > 0 ? refiner->e_rms() : e_rms_from_squared_error(state_objective, n, P, diagonal);
    if (!progress(Progress{"refine", message, iteration, error, seconds()})) stop = true;
  };

  // The start: with rigid, the given rig made rigid.
  double objective = 0;  // the current state's, kept up to date from here on
  if (options.rigid) {
    // Three starts, keep the best: rigid motions of clusters (good when Step 3's corners are far from rigid, as on
    // real data) seeded by the largest weights or spread over the trajectories, and rigid points of Step 3's flat
    // found from its corners (rotations_in_span: exact when the animation is rigid, even where the corners are not;
    // the corners' nearest rotations alone were not: E_RMS 0.0255 against 0.00015 on three separate tubes, 4 bones).
    auto polar = std::make_unique<Refiner>(*refiner);
    polar->rotations_in_span(kSpanRounds);
    polar->harden_weights();  // (Step 3's dense weights are a slow start for this weight step: see harden_weights)
    polar->weights();
    polar->rigid_transforms();
    polar->weights();
    auto spread = std::make_unique<Refiner>(*refiner);
    const bool reuse = clusters && clusters->rounds == options.cluster_rounds &&
                       static_cast<int>(clusters->labels.size()) == n && clusters->motions.rows() == 12 * P &&
                       clusters->motions.cols() == H;
    spread->rigid_start(options.cluster_rounds, false, reuse ? clusters : nullptr);
    spread->weights();
    refiner->rigid_start(options.cluster_rounds, true);
    refiner->weights();
    const double spread_objective = spread->objective(), polar_objective = polar->objective();
    objective = refiner->objective();
    if (spread_objective < objective) refiner = std::move(spread), objective = spread_objective;
    if (polar_objective < objective) refiner = std::move(polar), objective = polar_objective;
  } else {
    objective = refiner->objective();
  }

  // Passes until convergence, `budget` of them at most. Returns the passes run. Each pass solves the transforms given
  // the weights, then the weights given the transforms (and the rest positions), and is accelerated in one of two ways:
  // - extrapolation: the state moved on along the pass's own change, x + step·(x_pass − x), kept when its objective
  //   is lower than the pass's (as in Step 2; measured on horse-gallop H=30 rigid K=4 after 50 limited passes: 1.165
  //   against 1.172 without); with a limit K, only after the passes that keep the supports;
  // - Anderson acceleration (detail/anderson.h) of the map from transforms to the next pass's transforms, where the
  //   weights are unlimited and the passes many (the handles' placement before a limit K, a rigid refinement): the
  //   weights are solved for the accelerated transforms and kept when the objective falls below the last state's,
  //   else for the pass's own (one more weight step; the history goes on, as in Peng et al.: measured on
  //   horse-gallop H=30 rigid K=4 and K=8, E_RMS 1.127 and 0.761 against 1.153 and 0.770 with a fresh history).
  // With a limit K, the weight step chooses every vertex's K handles only on every kSelectionPeriod-th pass (and the
  // first kFirstSelections); the passes between keep the supports and re-solve the weights on them, and only a pass
  // that chooses tests the stop, over the whole period since the last choice.
  enum class Acceleration { extrapolation, anderson };
  double step = 1.2;
  // `choosing`: the passes under the limit K, which choose the supports only now and then.
  auto run_passes = [&](int budget, std::vector<double>& history, Acceleration acceleration, const char* name,
                        int first, bool choosing) {
    double current = objective;
    history.push_back(current);
    int passes = 0;
    detail::Anderson anderson(kAndersonMemory);
    double at_choice = current;  // with a limit K: the objective after the last pass that chose the supports
    for (int it = 1; it <= budget && !stop && !refiner->exact(current); ++it) {  // (none once the fit is exact)
      auto before = std::make_unique<Refiner>(*refiner);
      if (options.rigid)
        refiner->rigid_transforms();
      else
        refiner->affine_transforms();
      const bool keep_supports = choosing && it > kFirstSelections && it % kSelectionPeriod != 0;
      double next = 0;
      bool accelerated = false;
      if (acceleration == Acceleration::anderson) {
        const Eigen::MatrixXd image = refiner->transforms();
        const Eigen::VectorXd x = anderson.next(before->transforms().reshaped(), image.reshaped());
        if (x.size() > 0) {
          refiner->set_transforms(x.reshaped(image.rows(), image.cols()));
          if (options.rigid) refiner->project_to_rotations();
          refiner->weights(keep_supports);
          if (options.solve_rest) refiner->rest_positions();
          next = refiner->objective();
          accelerated = next < current;
          if (!accelerated) {  // back to the pass's own transforms, from the weights before
            refiner = std::make_unique<Refiner>(*before);
            refiner->set_transforms(image);
          }
        }
      }
      if (!accelerated) {
        refiner->weights(keep_supports);
        if (options.solve_rest) refiner->rest_positions();
        next = refiner->objective();
      }
      passes = it;
      if (!(next <= current)) {  // rounding can make a converged pass a hair worse: keep the better state
        refiner = std::move(before);
        history.push_back(current);  // one entry per pass, as RefineResult::history promises
        break;
      }
      // Not after a pass that chose the supports again: `before` has the old ones, so the line through both states
      // mostly leads nowhere (horse-gallop H=30 `--rigid -K 4`: 21 of 24 rejected, objectives up to 78 % above the
      // pass's, each rejection halving the step of the passes after it; the same error per pass without them).
      const bool chose_supports = choosing && !keep_supports;
      if (acceleration == Acceleration::extrapolation && !chose_supports) {  // `before` becomes the extrapolated state
        before->extrapolate_past(*refiner, step);
        const double tried = before->objective();
        if (tried < next) {
          refiner = std::move(before);
          next = tried;
          step = std::min(step * 1.5, 8.0);
        } else {
          step = std::max(step / 2, 1.05);
        }
      }
      history.push_back(next);
      report(std::string(name) + std::to_string(first + it), first + it, next);
      // (Under the limit, after the first choices: whole periods, tested where a pass chose.)
      const bool converged =
          choosing && it > kFirstSelections
              ? !keep_supports && at_choice - next <= kSelectionPeriod * options.relative_tolerance * next
              : current - next <= options.relative_tolerance * next;
      if (!keep_supports) at_choice = next;
      current = next;
      if (converged) break;
    }
    objective = current;
    return passes;
  };
  report("start", 0, objective);
  int passes = 0;
  if (limited) {
    passes = run_passes(options.max_iterations / kPlacementShare, result.placement_history, Acceleration::anderson,
                        "placing the handles: pass ", 0, false);
    // Then the limit, from the better of two starts: the current transforms, and rigid motions re-fitted to the
    // clusters of the vertices' largest weights. Measured on horse-gallop H=30 K=4: rigid, after 20 placement passes,
    // E_RMS 2.27 against 2.49 at the start and 1.23 after 30 more passes; affine (whose dense transforms are Step 3's
    // extrapolated corners), 1.10 against 3.0 after 100 passes.
    auto kept = std::make_unique<Refiner>(*refiner);
    kept->set_max_influences(K);
    kept->weights();
    refiner->set_max_influences(K);
    refiner->rigid_start(0, true);
    refiner->weights();
    const double kept_objective = kept->objective();
    objective = refiner->objective();
    if (kept_objective <= objective) refiner = std::move(kept), objective = kept_objective;
    report("at most " + std::to_string(K) + " influences", passes, objective);
  }
  passes +=
      run_passes(options.max_iterations - passes, result.history,
                 options.rigid && !limited ? Acceleration::anderson : Acceleration::extrapolation, "pass ", passes,
                 limited);
  // Gauss–Newton steps where the passes crawl (RefineOptions::newton_steps), with Levenberg–Marquardt damping.
  const bool rigid = options.rigid;
  const bool newton = options.newton_steps > 0 && options.smoothness == 0 && !options.solve_rest &&
                      detail::small_problem(n, P, H) && detail::motion_unknowns(rigid) * H * P <= kNewtonUnknowns;
  detail::LevenbergMarquardt damping;
  std::vector<double> objectives{objective};  // before each step, then after it
  for (int k = 1; newton && k <= options.newton_steps && !stop && !refiner->exact(objective); ++k) {
    if (refiner->rig_newton_work(rigid) > kNewtonWork) break;  // (the supports can grow from step to step)
    const detail::RigNewtonSystem system = refiner->rig_newton_system(rigid);
    const bool improved = damping.step(system.normal, system.gradient, [&](const Eigen::VectorXd& d) {
      auto trial = std::make_unique<Refiner>(*refiner);
      trial->set_transforms(detail::rig_newton_move(refiner->transforms(), d, rigid));
      trial->weights();
      const double value = trial->objective();
      if (value >= objective) return false;
      refiner = std::move(trial);
      objective = value;
      return true;
    });
    if (!improved) break;
    objectives.push_back(objective);
    result.newton_history.push_back(objective);
    report("Gauss-Newton step " + std::to_string(k), passes + k, objective);
    if (objectives[k - 1] - objective < options.relative_tolerance * objectives[k - 1]) break;
    // Steps that converge only linearly (the supports changing, or no exact rig nearby) stop as well: an exact rig's
    // steps, once near it, each take most of the error. Near an exact fit the answer's steps go on at a slower rate.
    const bool near_exact = use == detail::RefineUse::answer &&
                            e_rms_from_squared_error(objective, n, P, diagonal) < kNearExactERms;
    const double ratio = near_exact ? kNearExactWindowRatio : kNewtonWindowRatio;
    if (k >= kNewtonWindow && objective > ratio * objectives[k - kNewtonWindow]) break;
  }
  result.iterations = passes;
  result.stopped_early = stop;
  result.rig = refiner->rig(options.solve_rest);
  return result;
}

}  // namespace hyperskin
