// Tests of Step 2 (closest_flat.h).
#include <gtest/gtest.h>
#include <hyperskin/closest_flat.h>
#include <hyperskin/metrics.h>
#include <hyperskin/simplex.h>
#include <hyperskin/skinning.h>
#include <hyperskin/synthetic.h>
#include <hyperskin/vertex_transforms.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "detail/flat_newton.h"       // the Gauss–Newton steps' budget (src/detail)
#include "detail/flat_solver.h"       // the half-steps, on reduced rows too (src/detail)
#include "detail/flat_start.h"        // the starts (src/detail)
#include "detail/mesh_graph.h"        // the pieces (src/detail)
#include "detail/parallel.h"          // ScopedThreads (src/detail)
#include "detail/skinning_systems.h"  // the global step's normal equations (src/detail)
#include "exact_rigs.h"

using namespace hyperskin;

namespace {
SyntheticAnimation noisy_tube(double noise) {
  SyntheticOptions so;
  so.handles = 4;
  so.poses = 8;
  so.noise = noise;
  return make_synthetic_animation(so);
}

/// 8 bones and 40 poses: the trajectories span 32 of their 120 dimensions (reduced rows).
SyntheticAnimation eight_bone_tube(int rings, double noise) {
  SyntheticOptions so;
  so.handles = 8;
  so.poses = 40;
  so.rings = rings;
  so.noise = noise;
  return make_synthetic_animation(so);
}

/// 4 by N: the rest positions as columns, with a row of ones.
Eigen::MatrixXd homogeneous_rest(const Animation& a) {
  Eigen::MatrixXd vbar(4, a.num_vertices());
  vbar.topRows(3) = a.rest.transpose();
  vbar.row(3).setOnes();
  return vbar;
}
}  // namespace

TEST(ClosestFlat, ExactLbsAnimationGivesAZeroErrorFlat) {
  const SyntheticAnimation s = noisy_tube(0.0);
  const VertexTransformsResult t = estimate_vertex_transforms(s.animation);
  const ClosestFlatResult r = fit_closest_flat(s.animation, t.transforms, t.errors, 4);
  const double total = s.animation.poses.squaredNorm();
  EXPECT_LT(r.squared_error, 1e-12 * total);
  EXPECT_LT((r.coords.colwise().sum().array() - 1.0).abs().maxCoeff(), 1e-9);
}

TEST(ClosestFlat, EnergyNeverIncreasesAcrossIterations) {
  const SyntheticAnimation s = noisy_tube(2e-3);
  const VertexTransformsResult t = estimate_vertex_transforms(s.animation);
  for (int variant : {0, 1}) {  // the paper's alternation; L-BFGS
    ClosestFlatOptions o;
    o.lbfgs_memory = variant == 1 ? 5 : 0;
    o.start_fraction = 0.5;
    o.relative_tolerance = 0;
    o.max_iterations = 40;
    const ClosestFlatResult r = fit_closest_flat(s.animation, t.transforms, t.errors, 4, o);
    EXPECT_EQ(r.iterations, 40);  // (and the Gauss–Newton steps of a small problem after them)
    ASSERT_EQ(r.history.size(), static_cast<size_t>(40 + r.newton_steps));
    for (size_t k = 1; k < r.history.size(); ++k)
      EXPECT_LE(r.history[k], r.history[k - 1] * (1 + 1e-9)) << "iteration " << k << " variant " << variant;
  }
}

TEST(ClosestFlat, LbfgsReachesALowerErrorThanTheAlternationInTheSameIterations) {
  const SyntheticAnimation s = noisy_tube(2e-3);
  const VertexTransformsResult t = estimate_vertex_transforms(s.animation);
  ClosestFlatOptions o;
  o.start_fraction = 0.5;
  o.relative_tolerance = 0;
  o.max_iterations = 15;
  o.lbfgs_memory = 0;
  auto error = [&](const ClosestFlatOptions& options) {
    return fit_closest_flat(s.animation, t.transforms, t.errors, 4, options).squared_error;
  };
  ClosestFlatOptions lbfgs = o;
  lbfgs.lbfgs_memory = 5;
  EXPECT_LT(error(lbfgs), error(o));
}

// Small problems that the iterations leave above E_RMS 1e-3 get Gauss–Newton steps (detail/flat_newton.h): each lowers
// the energy, and on an exact rig with 4 poses (12 rows, 8 handles) they finish what 10 iterations began.
TEST(ClosestFlat, GaussNewtonStepsFinishASmallExactRig) {
  SyntheticOptions so;
  so.handles = 8;
  so.poses = 4;
  so.affine = 0.1;
  so.rings = 30;
  so.segments = 12;
  so.seed = 2;
  const Animation a = make_synthetic_animation(so).animation;
  const VertexTransformsResult t = estimate_vertex_transforms(a);
  ClosestFlatOptions o;
  o.max_iterations = 10;
  const ClosestFlatResult r = fit_closest_flat(a, t.transforms, t.errors, 8, o);
  const auto e_rms = [&](double squared) {
    return e_rms_from_squared_error(squared, a.num_vertices(), 4, bounding_box_diagonal(a.rest));
  };
  EXPECT_EQ(r.iterations, 10);
  ASSERT_GT(r.newton_steps, 0);
  ASSERT_EQ(r.history.size(), static_cast<size_t>(r.iterations + r.newton_steps));
  EXPECT_GT(e_rms(r.history[9]), 1e-3);  // where the iterations stopped
  for (size_t k = 10; k < r.history.size(); ++k) EXPECT_LT(r.history[k], r.history[k - 1]) << "step " << k - 9;
  EXPECT_LT(e_rms(r.squared_error), 1e-4);
  EXPECT_EQ(r.squared_error, r.history.back());
  // Above the budget (1152 vertices, 8 poses, 7 handles: 3.1e9 multiply-adds per step) no step runs.
  const SyntheticAnimation large = noisy_tube(2e-3);
  EXPECT_GT(detail::newton_work(large.animation.num_vertices(), 7, 3 * large.animation.num_poses()), 2e9);
  const VertexTransformsResult lt = estimate_vertex_transforms(large.animation);
  EXPECT_EQ(fit_closest_flat(large.animation, lt.transforms, lt.errors, 7, o).newton_steps, 0);
}

// With few handles and more rows (H − 1 < R − H + 1) the normal matrix is summed from each vertex's affine directions
// (I ⊗ Σ k_ik_iᵀ less their rank updates) instead of its spare equations: the steps must converge the same way.
TEST(ClosestFlat, GaussNewtonStepsFinishAnExactRigOfFewHandlesAndManyRows) {
  SyntheticOptions so;
  so.handles = 3;
  so.poses = 8;  // 24 rows: 2 affine directions per vertex, 22 spare equations
  so.affine = 0.1;
  so.rings = 20;
  so.segments = 12;
  so.seed = 3;
  const Animation a = make_synthetic_animation(so).animation;
  const VertexTransformsResult t = estimate_vertex_transforms(a);
  ClosestFlatOptions o;
  o.start_fraction = 0.25;  // one PCA start, no extra ones
  o.max_iterations = 1;
  const ClosestFlatResult r = fit_closest_flat(a, t.transforms, t.errors, 3, o);
  const auto e_rms = [&](double squared) {
    return e_rms_from_squared_error(squared, a.num_vertices(), 8, bounding_box_diagonal(a.rest));
  };
  ASSERT_EQ(r.iterations, 1);
  EXPECT_GT(e_rms(r.history[0]), 1e-3);  // where the iteration stopped
  ASSERT_GT(r.newton_steps, 0);
  EXPECT_LT(e_rms(r.squared_error), 1e-5);
}

// A flat whose handles all coincide leaves every vertex without affine directions: with few handles and many rows the
// normal matrix then has no rank updates at all (fuzz_fit's found_gauss_newton_no_affine_directions.bin: a rank
// update with no columns divided by zero inside Eigen). The steps must take it and never make the energy worse.
TEST(ClosestFlat, GaussNewtonStepsTakeAFlatWhoseHandlesCoincide) {
  SyntheticOptions so;
  so.handles = 3;
  so.poses = 8;
  so.rings = 6;
  so.segments = 6;
  const Animation a = make_synthetic_animation(so).animation;
  const detail::FlatSolver solver(a, 3);
  Eigen::MatrixXd flat = Eigen::MatrixXd::Zero(12 * 8, 3);
  for (int p = 0; p < 8; ++p)
    for (int j = 0; j < 3; ++j) set_transform_at(flat, p, j, Eigen::Matrix3d::Identity());
  const detail::FlatSolver::State start = solver.evaluate(solver.to_rows(flat), false);
  ASSERT_TRUE(std::isfinite(start.error));
  const detail::FlatSolver::State end = detail::newton_steps(solver, start, 3, 0.01, 0.0, {});
  EXPECT_TRUE(end.flat.allFinite());
  EXPECT_LE(end.error, start.error);
}

TEST(ClosestFlat, TheAuthorsWeightedEnergyNeverIncreases) {
  // With ssv weighting the alternation minimises Σ ω_i f_i / Σ ω_i; the plain error it reports is the best seen.
  const SyntheticAnimation s = noisy_tube(2e-3);
  const VertexTransformsResult t = estimate_vertex_transforms(s.animation);
  ClosestFlatOptions o;
  o.weight_by_min_singular = true;
  o.start_fraction = 0.5;
  o.relative_tolerance = 0;
  o.max_iterations = 10;
  const ClosestFlatResult r = fit_closest_flat(s.animation, t.transforms, t.errors, 4, o);
  ASSERT_EQ(r.history.size(), 10u);
  EXPECT_LE(r.squared_error, *std::min_element(r.history.begin(), r.history.end()) * (1 + 1e-9));
  EXPECT_TRUE(std::isfinite(r.squared_error));
}

TEST(ClosestFlat, GradientOfTheGlobalSystemIsTheEnergysGradient) {
  // L-BFGS's gradient: for E(W) = Σ_i min_z |V̄_i W z − v'_i|², dE/dx = 2(S x − B) with S, B the global step's normal
  // equations at W's optimal coordinates (the coordinates' own change does not enter). Against a central difference
  // of project_onto_flat's energy along a random direction, at a random flat.
  const SyntheticAnimation s = noisy_tube(2e-3);
  const Animation& a = s.animation;
  const int H = 5;
  Eigen::MatrixXd flat = s.truth.transforms * Eigen::MatrixXd::Random(4, H).cwiseAbs();
  flat += 0.1 * Eigen::MatrixXd::Random(flat.rows(), H);
  const Eigen::MatrixXd direction = Eigen::MatrixXd::Random(flat.rows(), H);
  Eigen::MatrixXd coords;
  Eigen::VectorXd errors;
  auto energy = [&](const Eigen::MatrixXd& w) {
    project_onto_flat(a, w, coords, errors);
    return errors.sum();
  };
  const double h = 1e-5;
  const double numeric = (energy(flat + h * direction) - energy(flat - h * direction)) / (2 * h);
  energy(flat);
  const Eigen::MatrixXd vbar = homogeneous_rest(a);
  const detail::TransformSystem system = detail::transform_system(vbar, a.poses, coords, {});
  const Eigen::MatrixXd x = detail::stacked_transforms(flat);
  EXPECT_EQ(detail::unstacked_transforms(x), flat);
  const double analytic =
      (2.0 * (system.lhs * x - system.rhs)).cwiseProduct(detail::stacked_transforms(direction)).sum();
  EXPECT_NEAR(analytic, numeric, 1e-5 * std::abs(numeric));
}

TEST(ClosestFlat, LocalStepMatchesADirectSolveForEveryVertex) {
  // The batched local step (lane_cholesky.h) against Eigen's LDLT of the KKT system, one vertex at a time, on a
  // random flat (so that no vertex fits exactly), H = 7 with N not a multiple of the lane count.
  const SyntheticAnimation s = noisy_tube(2e-3);
  Animation a;  // all but 5 vertices
  const int n = s.animation.num_vertices() - 5;
  a.rest = s.animation.rest.topRows(n);
  a.poses = s.animation.poses.leftCols(n);
  const int H = 7, P = a.num_poses();
  ASSERT_NE(n % 16, 0);
  Eigen::MatrixXd flat = s.truth.transforms * Eigen::MatrixXd::Random(4, H).cwiseAbs();
  flat += 0.1 * Eigen::MatrixXd::Random(flat.rows(), H);
  Eigen::MatrixXd coords;
  Eigen::VectorXd errors;
  project_onto_flat(a, flat, coords, errors);
  double worst_z = 0, worst_f = 0;
  for (int i = 0; i < n; i += 7) {
    Eigen::MatrixXd A(3 * P, H);  // A_i = V̄_i W
    for (int r = 0; r < 3 * P; ++r)
      for (int j = 0; j < H; ++j)
        A(r, j) = flat.col(j).segment(4 * r, 3).dot(a.rest.row(i).transpose()) + flat(4 * r + 3, j);
    Eigen::MatrixXd kkt = Eigen::MatrixXd::Zero(H + 1, H + 1);
    kkt.topLeftCorner(H, H) = A.transpose() * A;
    kkt.block(0, H, H, 1).setOnes();
    kkt.block(H, 0, 1, H).setOnes();
    Eigen::VectorXd rhs(H + 1);
    rhs << A.transpose() * a.poses.col(i), 1.0;
    const Eigen::VectorXd z = kkt.fullPivLu().solve(rhs).head(H);
    worst_z = std::max(worst_z, (z - coords.col(i)).cwiseAbs().maxCoeff() / std::max(1.0, z.cwiseAbs().maxCoeff()));
    const double f = (A * z - a.poses.col(i)).squaredNorm();
    worst_f = std::max(worst_f, std::abs(f - errors(i)) / a.poses.col(i).squaredNorm());
  }
  EXPECT_LT(worst_z, 1e-6);
  EXPECT_LT(worst_f, 1e-9);
}

TEST(ClosestFlat, CoarseVerticesDoNotAliasWithARegularNumbering) {
  // A tube of 2000 rings of 100 vertices: a plain stride of 100 would pick one straight line along the tube.
  const std::vector<int> picked = coarse_vertices(200000, 100, 2000, 40);
  ASSERT_EQ(picked.size(), 20000u);  // the first level: N/10
  std::vector<int> per_segment(100, 0);
  for (size_t k = 0; k < picked.size(); ++k) {
    ASSERT_GE(picked[k], 0);
    ASSERT_LT(picked[k], 200000);
    if (k > 0) {
      ASSERT_GT(picked[k], picked[k - 1]);
    }
    ++per_segment[picked[k] % 100];
  }
  // Every position around the ring is used, none by more than 3 times its share.
  EXPECT_GT(*std::min_element(per_segment.begin(), per_segment.end()), 0);
  EXPECT_LT(*std::max_element(per_segment.begin(), per_segment.end()), 3 * 200);
  EXPECT_TRUE(coarse_vertices(3000, 100, 2000, 40).empty());  // N ≤ 2·count: no coarse level
  // Few poses: the level grows so that it determines the flat (9 poses, H = 25: 4·12·9·25 / 3 = 3600 vertices).
  EXPECT_EQ(coarse_vertices(7207, 9, 2000, 25).size(), 3600u);
  EXPECT_TRUE(coarse_vertices(100000, 5, 2000, 20).empty());  // H − 1 > 3P: no equations to spare
}

TEST(ClosestFlat, TheInnermostLevelsTransformsAloneGiveTheSameFlat) {
  // 3000 vertices, coarse levels of 300 and 100: Step 2 reads Step 1's transforms of the innermost level only, so
  // given only those (and taking them over, so that it frees them) it must find the same flat as given all of them.
  SyntheticOptions so;
  so.rings = 100;
  so.segments = 30;
  so.handles = 3;
  so.poses = 10;
  so.noise = 1e-3;
  const Animation a = make_synthetic_animation(so).animation;
  ClosestFlatOptions o;
  o.subsample_vertices = 100;
  const std::vector<int> first = coarse_vertices(3000, 10, 100, 3), inner = innermost_coarse_vertices(3000, 10, 100, 3);
  ASSERT_EQ(first.size(), 300u);
  ASSERT_EQ(inner.size(), 100u);
  const std::vector<int> second = coarse_vertices(300, 10, 100, 3);
  ASSERT_EQ(second.size(), inner.size());
  for (size_t k = 0; k < inner.size(); ++k) ASSERT_EQ(inner[k], first[second[k]]);
  EXPECT_TRUE(innermost_coarse_vertices(150, 10, 100, 3).empty());  // no coarse level at all

  const VertexTransformsResult all = estimate_vertex_transforms(a);
  VertexTransformsResult few = estimate_vertex_transforms(a, {}, inner);
  ASSERT_EQ(few.transforms.cols(), 100);
  const ClosestFlatResult from_all = fit_closest_flat(a, all.transforms, all.errors, 3, o);
  const ClosestFlatResult from_few = fit_closest_flat(a, std::move(few.transforms), few.errors, 3, o);
  EXPECT_EQ(few.transforms.size(), 0);  // freed
  EXPECT_GT(from_all.iterations, 0);
  EXPECT_EQ(from_few.iterations, from_all.iterations);
  EXPECT_NEAR(from_few.squared_error, from_all.squared_error, 1e-12 * from_all.squared_error);
  // Transforms of any other count of vertices are refused.
  const VertexTransformsResult other =
      estimate_vertex_transforms(a, {}, std::vector<int>(first.begin(), first.begin() + 150));
  EXPECT_THROW(fit_closest_flat(a, other.transforms, other.errors, 3, o), Error);
}

TEST(ClosestFlat, ProgressCallbackCanStopTheIteration) {
  const SyntheticAnimation s = noisy_tube(2e-3);
  const VertexTransformsResult t = estimate_vertex_transforms(s.animation);
  ClosestFlatOptions o;
  o.relative_tolerance = 0;
  int calls = 0;
  const ClosestFlatResult r = fit_closest_flat(s.animation, t.transforms, t.errors, 4, o, [&](const Progress& p) {
    ++calls;
    return p.iteration < 3;
  });
  EXPECT_TRUE(r.stopped_early);
  EXPECT_LE(r.iterations, 3);
}

// With rigid_starts (a rigid refinement's Step 2) the automatic choice skips the PCA starts where the starts made of
// rigid motions apply, and still fits an exact rig's flat; with one handle (no clusters to tell apart) PCA it is.
TEST(ClosestFlat, RigidStartsSkipThePcaStartsWhereTheOthersApply) {
  const SyntheticAnimation s = eight_bone_tube(12, 0.0);
  const VertexTransformsResult t = estimate_vertex_transforms(s.animation);
  auto run = [&](bool rigid_starts, int handles, std::vector<std::string>& messages) {
    ClosestFlatOptions o;
    o.rigid_starts = rigid_starts;
    return fit_closest_flat(s.animation, t.transforms, t.errors, handles, o, [&](const Progress& p) {
      messages.push_back(p.message);
      return true;
    });
  };
  auto pca_tried = [](const std::vector<std::string>& messages) {
    return std::any_of(messages.begin(), messages.end(),
                       [](const std::string& m) { return m.find("% of vertices") != std::string::npos; });
  };
  std::vector<std::string> all, rigid, one;
  const ClosestFlatResult plain = run(false, 8, all);
  const ClosestFlatResult r = run(true, 8, rigid);
  EXPECT_TRUE(pca_tried(all));
  EXPECT_FALSE(pca_tried(rigid));
  EXPECT_NE(r.start, "pca");
  const double total = s.animation.poses.squaredNorm();
  EXPECT_LT(plain.squared_error, 1e-12 * total);
  EXPECT_LT(r.squared_error, 1e-12 * total);
  const ClosestFlatResult single = run(true, 1, one);
  EXPECT_TRUE(pca_tried(one));
  EXPECT_EQ(single.start, "pca");
}

// The rigid starts come from the trajectories, so Step 2 can run without Step 1's transforms: the same flat, on a
// coarse level too; where no rigid start applies (one handle), or PCA would run first, it asks for them instead.
TEST(ClosestFlat, RigidStartsNeedNoVertexTransformsAndAskForThemWhereNoneApplies) {
  ClosestFlatOptions o;
  o.rigid_starts = true;
  const Eigen::MatrixXd none;
  const Eigen::VectorXd no_errors;
  for (int rings : {12, 200}) {  // 288 vertices, and 4800 with a coarse level
    const SyntheticAnimation s = eight_bone_tube(rings, 1e-4);
    const Animation& a = s.animation;
    const std::vector<int> coarse = innermost_coarse_vertices(a.num_vertices(), a.num_poses(), 2000, 8);
    EXPECT_EQ(coarse.empty(), rings == 12);
    const VertexTransformsResult t = estimate_vertex_transforms(a, {}, coarse);
    const ClosestFlatResult given = fit_closest_flat(a, t.transforms, t.errors, 8, o);
    const ClosestFlatResult without = fit_closest_flat(a, none, no_errors, 8, o);
    EXPECT_FALSE(given.needs_vertex_transforms);
    EXPECT_FALSE(without.needs_vertex_transforms);
    EXPECT_EQ(without.start, given.start);
    EXPECT_EQ(without.flat, given.flat) << rings << " rings";
    EXPECT_EQ(without.squared_error, given.squared_error);
    EXPECT_EQ(without.coarse_iterations, given.coarse_iterations);
    // The start from rigid clusters' k-means, kept for the refinement where it ran on all vertices.
    EXPECT_EQ(without.rigid_clusters.labels.size(), rings == 12 ? static_cast<size_t>(a.num_vertices()) : 0u);
    EXPECT_EQ(without.rigid_clusters.motions.cols(), rings == 12 ? 8 : 0);
  }
  const SyntheticAnimation s = eight_bone_tube(12, 1e-4);
  const ClosestFlatResult single = fit_closest_flat(s.animation, none, no_errors, 1, o);
  EXPECT_TRUE(single.needs_vertex_transforms);
  EXPECT_EQ(single.flat.size(), 0);
  o.rigid_starts = false;
  EXPECT_TRUE(fit_closest_flat(s.animation, none, no_errors, 8, o).needs_vertex_transforms);
  o.rigid_starts = true;
  o.start_fraction = 0.5;
  EXPECT_TRUE(fit_closest_flat(s.animation, none, no_errors, 8, o).needs_vertex_transforms);
  // Transforms of the wrong size are still an error.
  const VertexTransformsResult t = estimate_vertex_transforms(s.animation);
  EXPECT_THROW(fit_closest_flat(s.animation, t.transforms.leftCols(5), t.errors.head(5), 8, o), Error);
}

// With rigid_starts the PCA starts run too, and ask for Step 1's transforms, wherever the trajectories do not rule out
// an exact rig: 4H ≥ 3P, or trajectories that span fewer than 4H dimensions (a character's joints tie the transform
// columns of the bones that meet there). A noisy tube with 3P > 4H asks for nothing (the test above).
TEST(ClosestFlat, RigidStartsAddThePcaStartsWhereTheTrajectoriesMayBeAnExactRig) {
  ClosestFlatOptions o;
  o.rigid_starts = true;
  const Eigen::MatrixXd none;
  const Eigen::VectorXd no_errors;
  SyntheticCharacterOptions co;
  co.poses = 20;  // 60 rows, more than the 24 of 6 bones
  // On a small problem the start from a rigid refinement of the clusters is exact already: no PCA start, no Step 1.
  const Animation small = make_synthetic_character(co).animation;
  const ClosestFlatResult refined = fit_closest_flat(small, none, no_errors, 6, o);
  EXPECT_FALSE(refined.needs_vertex_transforms);
  EXPECT_EQ(refined.start, "refined_clusters");
  EXPECT_LT(
      e_rms_from_squared_error(refined.squared_error, small.num_vertices(), 20, bounding_box_diagonal(small.rest)),
      1e-3);
  // Above that size (N·3P·H > 2e6: 7200 vertices) the PCA starts run.
  co.rings_per_bone = 100;
  const Animation character = make_synthetic_character(co).animation;
  ASSERT_GT(character.num_vertices() * 60.0 * 6, 2e6);
  EXPECT_FALSE(rigid_starts_need_pca(6, 20));
  const ClosestFlatResult asked = fit_closest_flat(character, none, no_errors, 6, o);
  EXPECT_TRUE(asked.needs_vertex_transforms);
  EXPECT_EQ(asked.flat.size(), 0);
  const VertexTransformsResult t = estimate_vertex_transforms(character);
  const ClosestFlatResult given = fit_closest_flat(character, t.transforms, t.errors, 6, o);
  EXPECT_FALSE(given.needs_vertex_transforms);
  EXPECT_EQ(given.start, "pca");
  EXPECT_LT(e_rms_from_squared_error(given.squared_error, character.num_vertices(), 20,
                                     bounding_box_diagonal(character.rest)),
            1e-3);
  // Few poses: 4 poses (12 rows) and 8 handles (32 columns) rule nothing out.
  SyntheticOptions so;
  so.handles = 8;
  so.poses = 4;
  so.rings = 12;
  so.noise = 1e-4;
  const Animation few = make_synthetic_animation(so).animation;
  EXPECT_TRUE(rigid_starts_need_pca(8, 4));
  EXPECT_TRUE(fit_closest_flat(few, none, no_errors, 8, o).needs_vertex_transforms);
}

// With coarse_only (a rigid refinement's Step 2) the iterations run on the coarse level alone and every vertex is
// projected onto its flat; an exact rig's flat is still exact, and without a coarse level nothing changes.
TEST(ClosestFlat, CoarseOnlyIteratesOnTheCoarseLevelAlone) {
  const SyntheticAnimation s = eight_bone_tube(200, 1e-4);  // 4800 vertices: a coarse level of 2000
  const Animation& a = s.animation;
  ASSERT_FALSE(coarse_vertices(a.num_vertices(), a.num_poses(), 2000, 8).empty());
  const VertexTransformsResult t = estimate_vertex_transforms(a);
  ClosestFlatOptions o;
  const ClosestFlatResult plain = fit_closest_flat(a, t.transforms, t.errors, 8, o);
  o.coarse_only = true;
  const ClosestFlatResult coarse = fit_closest_flat(a, t.transforms, t.errors, 8, o);
  EXPECT_GT(plain.iterations, 0);
  EXPECT_EQ(coarse.iterations, 0);
  EXPECT_TRUE(coarse.history.empty());
  EXPECT_GT(coarse.coarse_iterations, 0);
  EXPECT_EQ(coarse.coarse_iterations, plain.coarse_iterations);  // the same coarse level, run the same way
  // The full run starts from that flat and keeps the best it sees.
  EXPECT_LE(plain.squared_error, coarse.squared_error);
  Eigen::MatrixXd coords;
  Eigen::VectorXd errors;
  project_onto_flat(a, coarse.flat, coords, errors);
  EXPECT_NEAR(errors.sum(), coarse.squared_error, 1e-6 * coarse.squared_error);
  EXPECT_LT((coords - coarse.coords).cwiseAbs().maxCoeff(), 1e-6);

  const SyntheticAnimation exact = eight_bone_tube(200, 0.0);
  const VertexTransformsResult te = estimate_vertex_transforms(exact.animation);
  EXPECT_LT(fit_closest_flat(exact.animation, te.transforms, te.errors, 8, o).squared_error,
            1e-12 * exact.animation.poses.squaredNorm());

  const SyntheticAnimation small = eight_bone_tube(12, 1e-4);  // 288 vertices: no coarse level
  const VertexTransformsResult ts = estimate_vertex_transforms(small.animation);
  const ClosestFlatResult small_coarse = fit_closest_flat(small.animation, ts.transforms, ts.errors, 8, o);
  o.coarse_only = false;
  const ClosestFlatResult small_plain = fit_closest_flat(small.animation, ts.transforms, ts.errors, 8, o);
  EXPECT_GT(small_coarse.iterations, 0);
  EXPECT_EQ(small_coarse.flat, small_plain.flat);
}

// A rigid refinement's Step 2 (rigid_starts with coarse_only, as fit() sets them) with 4H < 3P keeps the best start's
// flat where that start is far from any exact rig (above E_RMS 0.05), with or without a coarse level, and iterates as
// before where it is near one, or where 4H ≥ 3P.
TEST(ClosestFlat, RigidFitsKeepTheBestStartFarFromAnExactRig) {
  ClosestFlatOptions o;
  o.rigid_starts = true;
  o.coarse_only = true;
  const Eigen::MatrixXd none;
  const Eigen::VectorXd no_errors;
  auto e_rms = [](const Animation& a, const ClosestFlatResult& r) {
    return e_rms_from_squared_error(r.squared_error, a.num_vertices(), a.num_poses(), bounding_box_diagonal(a.rest));
  };
  // 8 bones, 40 poses (4H = 32 < 3P = 120), 4800 vertices (a coarse level of 2000).
  const SyntheticAnimation far = eight_bone_tube(200, 1e-4);
  ASSERT_FALSE(rigid_starts_need_pca(8, far.animation.num_poses()));
  const ClosestFlatResult kept = fit_closest_flat(far.animation, none, no_errors, 8, o);
  EXPECT_EQ(kept.coarse_iterations, 0);
  EXPECT_EQ(kept.iterations, 0);
  EXPECT_GT(e_rms(far.animation, kept), 0.05);
  // Without coarse_only the iterations run and lower it.
  o.coarse_only = false;
  const ClosestFlatResult iterated = fit_closest_flat(far.animation, none, no_errors, 8, o);
  EXPECT_GT(iterated.coarse_iterations, 0);
  EXPECT_LT(iterated.squared_error, kept.squared_error);
  o.coarse_only = true;

  // Less noise: the best start is within E_RMS 0.05, and the coarse level iterates.
  const SyntheticAnimation near = eight_bone_tube(200, 1e-5);
  const ClosestFlatResult near_fit = fit_closest_flat(near.animation, none, no_errors, 8, o);
  EXPECT_GT(near_fit.coarse_iterations, 0);
  EXPECT_LT(e_rms(near.animation, near_fit), 0.05);

  // An exact rig's flat is still exact.
  const SyntheticAnimation exact = eight_bone_tube(200, 0.0);
  EXPECT_LT(fit_closest_flat(exact.animation, none, no_errors, 8, o).squared_error,
            1e-12 * exact.animation.poses.squaredNorm());

  // Without a coarse level (288 vertices) the best start is kept as well.
  const SyntheticAnimation small = eight_bone_tube(12, 1e-4);
  ASSERT_TRUE(coarse_vertices(small.animation.num_vertices(), small.animation.num_poses(), 2000, 8).empty());
  const ClosestFlatResult small_fit = fit_closest_flat(small.animation, none, no_errors, 8, o);
  EXPECT_GT(e_rms(small.animation, small_fit), 0.05);
  EXPECT_EQ(small_fit.iterations, 0);

  // With 4H ≥ 3P nothing rules out an exact rig (the PCA starts run, from Step 1's transforms): the iterations run
  // from a start as far.
  SyntheticOptions so;
  so.handles = 8;
  so.poses = 6;
  so.rings = 200;
  so.noise = 1e-4;
  const SyntheticAnimation few_poses = make_synthetic_animation(so);
  ASSERT_TRUE(rigid_starts_need_pca(8, 6));
  const VertexTransformsResult t = estimate_vertex_transforms(few_poses.animation);
  const ClosestFlatResult few_fit = fit_closest_flat(few_poses.animation, t.transforms, t.errors, 8, o);
  EXPECT_GT(few_fit.coarse_iterations, 0);
  EXPECT_GT(e_rms(few_poses.animation, few_fit), 0.05);
}

// The mesh's pieces for that start: four tubes side by side are four, joined by a face each one, and a vertex in no
// face is a piece of its own.
TEST(ClosestFlat, PiecesAreTheConnectedComponentsOfTheFaces) {
  Animation a = test::four_pieces(4, 100, 0.6);
  const int n = a.num_vertices();
  int count = 0;
  std::vector<int> piece = detail::connected_components(detail::mesh_graph(n, a.faces), n, count);
  EXPECT_EQ(count, 4);
  for (int i = 0; i < n; ++i) EXPECT_EQ(piece[i], i / (n / 4)) << "vertex " << i;  // (each tube's vertices in turn)
  piece = detail::connected_components(detail::mesh_graph(n, test::joined(a, 4).faces), n, count);
  EXPECT_EQ(count, 1);
  a.rest.conservativeResize(n + 1, 3);
  a.rest.row(n).setZero();
  piece = detail::connected_components(detail::mesh_graph(n + 1, a.faces), n + 1, count);
  EXPECT_EQ(count, 5);
  EXPECT_EQ(piece[n], 4);
  // mesh_pieces: the components where every vertex is in a face, else none.
  EXPECT_EQ(detail::mesh_pieces(n, a.faces, piece), 4);
  for (int i = 0; i < n; ++i) EXPECT_EQ(piece[i], i / (n / 4)) << "vertex " << i;
  EXPECT_EQ(detail::mesh_pieces(n + 1, a.faces, piece), 0);
  EXPECT_EQ(detail::mesh_pieces(n, Eigen::MatrixXi(0, 3), piece), 0);
}

// A small mesh of several pieces, each with bones of its own, starts from the flat through the pieces' flats, each
// fitted apart (closest_flat.cpp, pieces_flat): four pieces of 3, 2, 2 and 2 affine bones with 4 poses, whose flats
// Step 2 had fitted from its other starts to E_RMS 0.024–0.042 (these three seeds' dense fits). With rigid_starts (a
// rigid refinement's Step 2) only where that flat is exact: as one more candidate it won on noisy pieces and the
// rigid rigs ended up to 6 % higher. So with noise on the poses (σ = 1e-3) the dense Step 2 still starts from the
// pieces, the rigid one not.
TEST(ClosestFlat, AMeshOfSeveralPiecesStartsFromThePiecesFittedApart) {
  ClosestFlatOptions rigid;
  rigid.rigid_starts = true;
  for (unsigned seed : {1u, 4u, 7u}) {
    Animation a = test::four_pieces(4, 100 * seed, 0.6, 0.1);
    const VertexTransformsResult t = estimate_vertex_transforms(a);
    for (const ClosestFlatOptions& o : {ClosestFlatOptions{}, rigid}) {
      const ClosestFlatResult r = fit_closest_flat(a, t.transforms, t.errors, 9, o);
      EXPECT_EQ(r.start, "pieces") << "seed " << seed << (o.rigid_starts ? ", rigid starts" : "");
      EXPECT_LT(e_rms_from_squared_error(r.squared_error, a.num_vertices(), 4, bounding_box_diagonal(a.rest)), 1e-3)
          << "seed " << seed << (o.rigid_starts ? ", rigid starts" : "");
    }
    std::mt19937 random(seed);
    std::normal_distribution<> gaussian(0, 1e-3);
    for (Eigen::Index k = 0; k < a.poses.size(); ++k) a.poses.data()[k] += gaussian(random);
    const VertexTransformsResult noisy = estimate_vertex_transforms(a);
    EXPECT_EQ(fit_closest_flat(a, noisy.transforms, noisy.errors, 9).start, "pieces") << "seed " << seed;
    EXPECT_NE(fit_closest_flat(a, noisy.transforms, noisy.errors, 9, rigid).start, "pieces") << "seed " << seed;
  }
  // Nor where a vertex is in no face (it would be a piece of its own and take a handle).
  Animation stray = test::four_pieces(4, 100, 0.6, 0.1);
  const int n = stray.num_vertices();
  stray.rest.conservativeResize(n + 1, 3);
  stray.rest.row(n) = stray.rest.row(0);
  stray.poses.conservativeResize(Eigen::NoChange, n + 1);
  stray.poses.col(n) = stray.poses.col(0);
  const VertexTransformsResult t = estimate_vertex_transforms(stray);
  EXPECT_NE(fit_closest_flat(stray, t.transforms, t.errors, 9).start, "pieces");
}

// On small problems where no start is exact, the better half of the starts goes on past the few trial iterations
// until two are left (the race). An exact rig of 8 affine bones on a tube with 10 poses (hyperskin_bench
// --exact-rigs, seed 14 #18): after the trial iterations the PCA start of the best quarter of the vertices, whose
// iterations reach the exact flat, was only third (GCC with -march=native: E_RMS 1.68 against 1.54 and 1.55, the
// starts from the rigid refinement of the clusters and from the clusters, which stall at 0.86 and 0.99). Without the
// race Step 2's flat ended at 0.86 (the whole fit at 0.0033); with it 1e-5 (the fit 2e-6).
TEST(ClosestFlat, SmallProblemsRaceTheStartsPastTheTrialIterations) {
  SyntheticOptions so;
  so.handles = 8;
  so.poses = 10;
  so.rings = 50;
  so.segments = 11;
  so.affine = 0.1;
  so.max_angle = 0.3;
  so.seed = 644718986u;
  Animation a = make_synthetic_animation(so).animation;
  // In fit()'s units: centred on the rest pose's bounding box, scaled by its diagonal.
  const Eigen::RowVector3d centre = 0.5 * (a.rest.colwise().minCoeff() + a.rest.colwise().maxCoeff());
  const double scale = 1.0 / bounding_box_diagonal(a.rest);
  a.rest = (a.rest.rowwise() - centre) * scale;
  for (int p = 0; p < so.poses; ++p)
    a.poses.middleRows(3 * p, 3) = (a.poses.middleRows(3 * p, 3).colwise() - centre.transpose()) * scale;
  const VertexTransformsResult t = estimate_vertex_transforms(a);
  std::vector<std::pair<std::string, double>> trials;  // each start's message and E_RMS after its trial iterations
  int races = 0;
  const ClosestFlatResult r = fit_closest_flat(a, t.transforms, t.errors, 8, {}, [&](const Progress& p) {
    if (p.message.rfind("start from", 0) == 0) trials.emplace_back(p.message, p.error);
    races += p.message.rfind("race of the starts", 0) == 0;
    return true;
  });
  ASSERT_GE(trials.size(), 5u);
  // With an exact start there is no race: the 4-bone tube.
  const SyntheticAnimation exact = noisy_tube(0.0);
  const VertexTransformsResult e = estimate_vertex_transforms(exact.animation);
  int exact_races = 0;
  fit_closest_flat(exact.animation, e.transforms, e.errors, 4, {}, [&](const Progress& p) {
    exact_races += p.message.rfind("race of the starts", 0) == 0;
    return true;
  });
  EXPECT_EQ(exact_races, 0);
  // The start that reaches the exact flat, and where it came after the trial iterations: third, so that only the race
  // (5 starts: the best 3 go on) lets it be the best start or the runner-up.
  const auto quarter = std::find_if(trials.begin(), trials.end(),
                                    [](const auto& m) { return m.first == "start from the best 25% of vertices"; });
  ASSERT_NE(quarter, trials.end());
  const auto ahead =
      std::count_if(trials.begin(), trials.end(), [&](const auto& m) { return m.second < quarter->second; });
  // (GCC with -march=native: 2 ahead. Rounding moves the trial errors; in another build the race may not be what
  // decides this fit.)
  if (ahead != 2) GTEST_SKIP() << "the trial iterations rank the starts otherwise in this build: " << ahead << " ahead";
  // The race promoted it: it ran once, and the flat is exact.
  EXPECT_EQ(races, 1);
  const double diagonal = bounding_box_diagonal(a.rest);
  EXPECT_LT(e_rms_from_squared_error(r.squared_error, a.num_vertices(), so.poses, diagonal), 1e-3);
}

TEST(ClosestFlat, RejectsBadArguments) {
  const SyntheticAnimation s = noisy_tube(0.0);
  const VertexTransformsResult t = estimate_vertex_transforms(s.animation);
  EXPECT_THROW(fit_closest_flat(s.animation, t.transforms, t.errors, 0), Error);
  ClosestFlatOptions o;
  o.start_fraction = 1.5;
  EXPECT_THROW(fit_closest_flat(s.animation, t.transforms, t.errors, 3, o), Error);
}

TEST(ClosestFlat, ProjectingOntoTheTrueFlatRecoversTheTrueWeights) {
  // The local step alone: on an exact LBS animation, the flat through the true handle transforms reproduces every
  // vertex, and the affine coordinates are the true weights.
  const SyntheticAnimation s = noisy_tube(0.0);
  Eigen::MatrixXd coords;
  Eigen::VectorXd errors;
  project_onto_flat(s.animation, s.truth.transforms, coords, errors);
  EXPECT_LT(errors.maxCoeff(), 1e-12 * s.animation.poses.squaredNorm() / s.animation.num_vertices());
  EXPECT_LT((coords.transpose() - s.truth.weights).cwiseAbs().maxCoeff(), 1e-6);
}

TEST(ClosestFlat, TheBlendStartIsExactOnAnExactRigAndAppliesOnlyWhereThePosesTellTheColumnsApart) {
  // An exact rig (affine transforms too: the structure does not need rotations): the coordinates are an affine image
  // of the true weights, z_i = M w_i, so the flat through them reproduces the animation.
  SyntheticOptions so;
  so.handles = 5;
  so.poses = 9;  // 3P = 27 ≥ 4H = 20
  so.affine = 0.2;
  so.seed = 11;
  const SyntheticAnimation s = make_synthetic_animation(so);
  const int n = s.animation.num_vertices();
  const Eigen::MatrixXd vbar = homogeneous_rest(s.animation);
  const Eigen::MatrixXd z = detail::blend_coordinates(vbar, s.animation.poses, so.handles).coords;
  ASSERT_EQ(z.rows(), so.handles);
  ASSERT_EQ(z.cols(), n);
  EXPECT_LT((z.colwise().sum().array() - 1.0).abs().maxCoeff(), 1e-9);
  const Eigen::MatrixXd w = s.truth.weights.transpose();  // H by N
  const Eigen::MatrixXd m = (w * w.transpose()).ldlt().solve(w * z.transpose()).transpose();
  EXPECT_LT((z - m * w).norm(), 1e-7 * z.norm());
  EXPECT_GT(std::abs(m.determinant()), 1e-9);  // not a degenerate image (all vertices on a lower-dimensional flat)
  const Eigen::MatrixXd flat = detail::solve_transforms(vbar, s.animation.poses, z, Eigen::VectorXd());
  Eigen::MatrixXd coords;
  Eigen::VectorXd errors;
  project_onto_flat(s.animation, flat, coords, errors);
  EXPECT_LT(errors.sum(), 1e-12 * s.animation.poses.squaredNorm());

  // The coordinates' spread does not depend on the animation's size: the same rig a thousand times smaller is exact
  // too, to the rounding of solves that mix rest coordinates of 1e-3 with the homogeneous 1 (6.5e-12 of the energy
  // here, 8e-16 at full size).
  const Eigen::MatrixXd tiny_vbar = (Eigen::MatrixXd(4, n) << 1e-3 * vbar.topRows(3), vbar.row(3)).finished();
  const Eigen::MatrixXd tiny_poses = 1e-3 * s.animation.poses;
  const Eigen::MatrixXd tiny_z = detail::blend_coordinates(tiny_vbar, tiny_poses, so.handles).coords;
  ASSERT_EQ(tiny_z.cols(), n);
  Animation tiny = s.animation;
  tiny.rest *= 1e-3;
  tiny.poses = tiny_poses;
  project_onto_flat(tiny, detail::solve_transforms(tiny_vbar, tiny_poses, tiny_z, Eigen::VectorXd()), coords, errors);
  EXPECT_LT(errors.sum(), 1e-9 * tiny_poses.squaredNorm());

  // 4H > 3P: the poses cannot hold 4H independent columns; so too for a single handle; fewer than 5H vertices leave
  // more than H solutions (16H unknowns, 3 equations per vertex); identical poses move no vertex differently.
  EXPECT_EQ(detail::blend_coordinates(vbar, s.animation.poses.topRows(3 * 6), so.handles).coords.size(), 0);
  EXPECT_EQ(detail::blend_coordinates(vbar, s.animation.poses, 1).coords.size(), 0);
  EXPECT_EQ(detail::blend_coordinates(vbar.leftCols(5 * so.handles - 1), s.animation.poses.leftCols(5 * so.handles - 1),
                                      so.handles)
                .coords.size(),
            0);
  EXPECT_EQ(
      detail::blend_coordinates(vbar, s.animation.rest.transpose().replicate(so.poses, 1), so.handles).coords.size(),
      0);
}

TEST(ClosestFlat, TheBlendStartFindsAnExactRigOfFewerBonesThanHandles) {
  // 4 bones fitted with 6 handles: the trajectories span 16 of the 24 dimensions that 6 handles' transforms could,
  // so the 6-handle blend structure does not apply, and its bone count says which does.
  SyntheticOptions so;
  so.handles = 4;
  so.poses = 20;
  so.affine = 0.0;
  so.seed = 12;
  const SyntheticAnimation s = make_synthetic_animation(so);
  const Eigen::MatrixXd vbar = homogeneous_rest(s.animation);
  const detail::BlendCoordinates six = detail::blend_coordinates(vbar, s.animation.poses, 6);
  EXPECT_EQ(six.coords.size(), 0);
  EXPECT_EQ(six.fewer_bones, 4);
  const detail::BlendCoordinates four = detail::blend_coordinates(vbar, s.animation.poses, 4);
  EXPECT_EQ(four.coords.rows(), 4);  // applies: no count reported
  EXPECT_EQ(four.fewer_bones, 0);
  // With 4H > 3P too: 2 bones in 5 poses span 8 of the 15 rows, which 6 handles' 24 columns outnumber.
  SyntheticOptions two = so;
  two.handles = 2;
  two.poses = 5;
  const SyntheticAnimation u = make_synthetic_animation(two);
  const Eigen::MatrixXd uvbar = homogeneous_rest(u.animation);
  EXPECT_EQ(detail::blend_coordinates(uvbar, u.animation.poses, 6).fewer_bones, 2);
  // But 4 bones in those 5 poses fill all 15 rows: nothing tells them from 6 handles.
  EXPECT_EQ(detail::blend_coordinates(vbar, s.animation.poses.topRows(15), 6).fewer_bones, 0);
  // Identical poses leave dimensions out without fewer bones: a non-skinning animation of 5 poses, each twice, spans
  // 15 of its 30 rows.
  SyntheticOptions noisy = so;
  noisy.poses = 5;
  noisy.noise = 0.05;
  const SyntheticAnimation t = make_synthetic_animation(noisy);
  Eigen::MatrixXd twice(30, t.animation.num_vertices());
  twice << t.animation.poses, t.animation.poses;
  const Eigen::MatrixXd tvbar = homogeneous_rest(t.animation);
  EXPECT_EQ(detail::blend_coordinates(tvbar, twice, 6).fewer_bones, 0);

  // A bone that never moves: its zero translation leaves the poses 15 of the 16 dimensions, so neither the 4-bone
  // structure nor a count comes from them; with the homogeneous row they hold all 16, and the coordinates are exact.
  Rig still = s.truth;
  Eigen::Matrix<double, 3, 4> identity = Eigen::Matrix<double, 3, 4>::Zero();
  identity.leftCols<3>().setIdentity();
  for (int p = 0; p < so.poses; ++p) set_transform_at(still.transforms, p, 0, identity);
  const Eigen::MatrixXd still_poses = skin(s.animation.rest, still);
  const detail::BlendCoordinates plain = detail::blend_coordinates(vbar, still_poses, 4);
  EXPECT_EQ(plain.coords.size(), 0);
  EXPECT_EQ(plain.fewer_bones, 0);
  const Eigen::MatrixXd z = detail::blend_coordinates(vbar, still_poses, 4, true).coords;
  ASSERT_EQ(z.rows(), 4);
  Eigen::MatrixXd coords;
  Eigen::VectorXd errors;
  Animation still_animation = s.animation;
  still_animation.poses = still_poses;
  project_onto_flat(still_animation, detail::solve_transforms(vbar, still_poses, z, Eigen::VectorXd()), coords, errors);
  EXPECT_LT(errors.sum(), 1e-12 * still_poses.squaredNorm());
  EXPECT_EQ(detail::blend_coordinates(vbar, still_poses, 6, true).fewer_bones, 4);

  // Step 2 starts from it (the bones' flat, widened by the best other start's first handles) and is exact at once;
  // so is Step 3's rig.
  const VertexTransformsResult step1 = estimate_vertex_transforms(s.animation);
  const ClosestFlatResult r = fit_closest_flat(s.animation, step1.transforms, step1.errors, 6);
  EXPECT_EQ(r.start, "blend");
  EXPECT_LT(r.iterations, 20);  // (300, the limit, from the other starts)
  EXPECT_LT(r.squared_error, 1e-14 * s.animation.poses.squaredNorm());
  const Rig rig = simplex_rig(r.flat, r.coords);
  EXPECT_LT((skin(s.animation.rest, rig) - s.animation.poses).squaredNorm(), 1e-14 * s.animation.poses.squaredNorm());
}

TEST(ClosestFlat, ReducedRowsGiveTheSameLocalStepAndTheProjectedGlobalStep) {
  // Inside the span of an orthonormal U (3P by R), the local step on the rows Uᵀv'_i is the full one (coordinates and
  // full errors), and the global step is the full one projected onto the span.
  const SyntheticAnimation s = noisy_tube(2e-3);
  const Animation& a = s.animation;
  const int H = 5, rows = 3 * a.num_poses(), R = 17;
  const Eigen::MatrixXd basis = Eigen::HouseholderQR<Eigen::MatrixXd>(Eigen::MatrixXd::Random(rows, R)).householderQ() *
                                Eigen::MatrixXd::Identity(rows, R);
  const detail::FlatSolver full(a, H), reduced(a, H, basis);
  ASSERT_TRUE(reduced.reduced());
  Eigen::MatrixXd flat = s.truth.transforms * Eigen::MatrixXd::Random(4, H).cwiseAbs();
  flat += 0.1 * Eigen::MatrixXd::Random(flat.rows(), H);
  const Eigen::MatrixXd in_rows = reduced.to_rows(flat);
  ASSERT_EQ(in_rows.rows(), 4 * R);
  const Eigen::MatrixXd inside = reduced.to_poses(in_rows);  // flat projected onto the span
  ASSERT_EQ(inside.rows(), flat.rows());
  const detail::FlatSolver::State f = full.evaluate(inside, false), r = reduced.evaluate(in_rows, false);
  EXPECT_LT((f.coords - r.coords).cwiseAbs().maxCoeff(), 1e-8 * f.coords.cwiseAbs().maxCoeff());
  EXPECT_LT((f.errors - r.errors).cwiseAbs().maxCoeff(), 1e-9 * a.poses.colwise().squaredNorm().maxCoeff());
  EXPECT_NEAR(r.error, f.error, 1e-9 * f.error);
  // The energy outside the span is part of every error.
  EXPECT_GE(r.error, reduced.left_out_energy() * (1 - 1e-9));
  EXPECT_GT(reduced.left_out_energy(), 0);
  const Eigen::MatrixXd global_full = full.global_step(f), global_reduced = reduced.to_poses(reduced.global_step(r));
  const Eigen::MatrixXd projected = reduced.to_poses(reduced.to_rows(global_full));
  EXPECT_LT((global_reduced - projected).cwiseAbs().maxCoeff(), 1e-8 * projected.cwiseAbs().maxCoeff());
  EXPECT_GT((global_full - projected).cwiseAbs().maxCoeff(), 1e-4 * projected.cwiseAbs().maxCoeff());
}

TEST(ClosestFlat, ReducedRowsOnManyPosesKeepTheErrorAndReportIt) {
  // 8 bones, 40 poses: the trajectories span 32 of their 120 dimensions, and a flat of 3 handles must leave out all
  // but 12 of them, so Step 2 runs on at most 32 rows (row_tolerance), at the error of the full rows.
  const SyntheticAnimation s = eight_bone_tube(24, 1e-4);
  const Animation& a = s.animation;
  const VertexTransformsResult t = estimate_vertex_transforms(a);
  ClosestFlatOptions converged;  // both fits run to convergence, so that their errors compare
  converged.relative_tolerance = 1e-4;
  converged.max_iterations = 1000;
  ClosestFlatOptions full_rows = converged;
  full_rows.row_tolerance = 0;
  const ClosestFlatResult reduced = fit_closest_flat(a, t.transforms, t.errors, 3, converged);
  const ClosestFlatResult full = fit_closest_flat(a, t.transforms, t.errors, 3, full_rows);
  EXPECT_EQ(full.rows, 120);
  EXPECT_EQ(full.left_out_e_rms, 0);
  EXPECT_GE(reduced.rows, 12);
  EXPECT_LE(reduced.rows, 40);
  EXPECT_GT(reduced.left_out_e_rms, 0);
  EXPECT_LT(reduced.squared_error, 1.01 * full.squared_error);
  // The flat comes back in the full rows, and squared_error is its full error.
  ASSERT_EQ(reduced.flat.rows(), 12 * a.num_poses());
  Eigen::MatrixXd coords;
  Eigen::VectorXd errors;
  project_onto_flat(a, reduced.flat, coords, errors);
  EXPECT_NEAR(errors.sum(), reduced.squared_error, 1e-6 * reduced.squared_error);

  // An exact rig of 4 bones with many poses stays exact.
  SyntheticOptions so;
  so.handles = 4;
  so.poses = 40;
  so.rings = 24;
  so.noise = 0;
  const SyntheticAnimation exact = make_synthetic_animation(so);
  const VertexTransformsResult te = estimate_vertex_transforms(exact.animation);
  const ClosestFlatResult e = fit_closest_flat(exact.animation, te.transforms, te.errors, 4);
  EXPECT_LT(e.squared_error, 1e-12 * exact.animation.poses.squaredNorm());
}

TEST(ClosestFlat, ReducedRowsFromTheCoarseLevelAreTheSameForOneAndTwoThreads) {
  // 4800 vertices: the directions come from the innermost coarse level's trajectories (2000 vertices), the energy
  // left out is checked on all, and every level runs on them.
  const SyntheticAnimation s = eight_bone_tube(200, 1e-5);
  const Animation& a = s.animation;
  ASSERT_FALSE(coarse_vertices(a.num_vertices(), a.num_poses(), 2000, 5).empty());
  const VertexTransformsResult t = estimate_vertex_transforms(a);
  auto fit = [&](int threads, double tolerance) {
    const detail::ScopedThreads scoped(threads);
    ClosestFlatOptions o;
    o.row_tolerance = tolerance;
    return fit_closest_flat(a, t.transforms, t.errors, 5, o);
  };
  const ClosestFlatResult one = fit(1, 0.01), two = fit(2, 0.01), full = fit(2, 0);
  EXPECT_GE(one.rows, 20);
  EXPECT_LE(one.rows, 32);  // the 8 bones' 32 dimensions
  EXPECT_EQ(full.rows, 120);
  EXPECT_EQ(one.rows, two.rows);
  EXPECT_EQ(one.flat, two.flat);
  EXPECT_EQ(one.coords, two.coords);
  EXPECT_EQ(one.squared_error, two.squared_error);
  EXPECT_LT(one.squared_error, 1.05 * full.squared_error);
  Eigen::MatrixXd coords;
  Eigen::VectorXd errors;
  project_onto_flat(a, one.flat, coords, errors);
  EXPECT_NEAR(errors.sum(), one.squared_error, 1e-6 * one.squared_error);
}
