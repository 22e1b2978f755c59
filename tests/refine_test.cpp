// Tests of the refinement after Step 3 (refine.h): monotone passes, the sparsity limit, rigid transforms, smoothness
// and re-estimated rest positions, on synthetic animations and, where present, ../shared/data/pcow.
#include <gtest/gtest.h>
#include <hyperskin/fit.h>
#include <hyperskin/io/obj.h>
#include <hyperskin/metrics.h>
#include <hyperskin/refine.h>
#include <hyperskin/skinning.h>
#include <hyperskin/synthetic.h>
#include <omp.h>

#include <Eigen/Dense>
#include <algorithm>
#include <filesystem>
#include <numeric>
#include <random>

#include "detail/anderson.h"
#include "detail/refiner.h"
#include "detail/rig_newton.h"
#include "detail/simplex_qp.h"
#include "detail/skinning_systems.h"
#include "exact_rigs.h"
#include "test_util.h"

using namespace hyperskin;
using hyperskin::test::rigid_tube;
using hyperskin::test::four_pieces;
using hyperskin::test::side_by_side;

namespace {

SyntheticAnimation tube(int handles, double affine, double noise, unsigned seed = 3, double weight_cutoff = 0) {
  SyntheticOptions o;
  o.weight_cutoff = weight_cutoff;
  o.handles = handles;
  o.poses = 10;
  o.rings = 24;
  o.segments = 12;
  o.affine = affine;
  o.noise = noise;
  o.seed = seed;
  return make_synthetic_animation(o);
}

/// Step 3's rig for the animation (no refinement).
Rig unrefined_rig(const Animation& a, int handles, bool extra_starts = true) {
  FitOptions o;
  o.handles = handles;
  o.refine.max_iterations = 0;
  o.closest_flat.no_extra_starts = !extra_starts;
  return fit(a, o).rig;
}

double e_rms(const Animation& a, const Rig& rig) {
  return compare_animations(a.rest, a.poses, skin(rig.rest_or(a.rest), rig)).e_rms;
}

int max_nonzeros(const Eigen::MatrixXd& w) { return (w.array() > 0).rowwise().count().maxCoeff(); }

void expect_monotone(const std::vector<double>& history) {
  ASSERT_GE(history.size(), 2u);
  for (size_t k = 1; k < history.size(); ++k) EXPECT_LE(history[k], history[k - 1]) << "pass " << k;
}

void expect_valid_weights(const Eigen::MatrixXd& w) {
  EXPECT_GE(w.minCoeff(), 0.0);
  EXPECT_LT((w.rowwise().sum().array() - 1.0).abs().maxCoeff(), 1e-9);
}

void expect_rigid(const Rig& rig) {
  for (int p = 0; p < rig.num_poses(); ++p)
    for (int j = 0; j < rig.num_handles(); ++j) {
      const Eigen::Matrix3d r = rig.transform(p, j).leftCols<3>();
      EXPECT_LT((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-9) << p << " " << j;
      EXPECT_NEAR(r.determinant(), 1.0, 1e-9);
    }
}

}  // namespace

TEST(Refine, NearestRotationIsAProperRotation) {
  Eigen::Matrix3d m;
  m << 1.2, 0.3, -0.1, 0.2, 0.9, 0.4, -0.3, 0.1, 1.1;
  const Eigen::Matrix3d r = nearest_rotation(m);
  EXPECT_LT((r.transpose() * r - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  EXPECT_NEAR(r.determinant(), 1.0, 1e-12);
  // A reflection's nearest rotation still has det +1.
  const Eigen::Matrix3d flip = Eigen::Vector3d(1, 1, -1).asDiagonal();
  EXPECT_NEAR(nearest_rotation(flip).determinant(), 1.0, 1e-12);
  // A rotation is its own nearest rotation.
  const Eigen::Matrix3d q = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  EXPECT_LT((nearest_rotation(q) - q).norm(), 1e-12);
}

// Newton's iteration where det > 0, the SVD elsewhere: either way a rotation R maximising tr(Rᵀm) (the nearest one),
// checked against the SVD's answer on matrices of singular values 1, e, e·f (e, f from 1 to 1e-6, some with det < 0,
// some rank-deficient).
TEST(Refine, NearestRotationMatchesTheSvdsOnIllConditionedMatrices) {
  std::mt19937 random(3);
  std::normal_distribution<double> normal;
  for (int t = 0; t < 2000; ++t) {
    Eigen::Matrix3d a;
    for (int k = 0; k < 9; ++k) a.data()[k] = normal(random);
    const Eigen::JacobiSVD<Eigen::Matrix3d> frame(a, Eigen::ComputeFullU | Eigen::ComputeFullV);
    const double e = std::pow(10.0, -(t % 7)), f = std::pow(10.0, -((t / 7) % 7));
    Eigen::Vector3d sigma(1.0, e, e * f);
    if (t % 5 == 0) sigma(2) = -sigma(2);
    if (t % 13 == 0) sigma(2) = 0;
    const Eigen::Matrix3d m = 2.5 * frame.matrixU() * sigma.asDiagonal() * frame.matrixV().transpose();
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d u = svd.matrixU();
    if ((u * svd.matrixV().transpose()).determinant() < 0) u.col(2) = -u.col(2);
    const Eigen::Matrix3d reference = u * svd.matrixV().transpose();
    const Eigen::Matrix3d r = nearest_rotation(m);
    ASSERT_LT((r.transpose() * r - Eigen::Matrix3d::Identity()).norm(), 1e-12) << t;
    ASSERT_NEAR(r.determinant(), 1.0, 1e-12) << t;
    ASSERT_GE((r.transpose() * m).trace(), (reference.transpose() * m).trace() - 1e-12 * m.norm()) << t;
    // Where the answer is unique and well conditioned, the same rotation.
    if (sigma(2) > 1e-4) {
      ASSERT_LT((r - reference).norm(), 1e-10) << t;
    }
  }
}

// The weight step takes each vertex's minimiser over the affine hull wherever it has no negative weight (computed 16
// vertices at a time) and the active-set solver elsewhere: either way the simplex QP's optimum, whatever the start.
TEST(Refine, TheWeightStepFindsTheSameOptimumFromDenseAndFromSparseStarts) {
  const SyntheticAnimation s = tube(4, 0.1, 2e-3, 5);
  const Animation& a = s.animation;
  const int n = a.num_vertices(), H = 4;
  Eigen::MatrixXd dense = Eigen::MatrixXd::Constant(n, H, 1.0 / H), sparse = Eigen::MatrixXd::Zero(n, H);
  for (int i = 0; i < n; ++i) sparse(i, i % H) = 1.0;
  solve_weights(a.rest, a.poses, s.truth.transforms, 0, dense);
  solve_weights(a.rest, a.poses, s.truth.transforms, 0, sparse);
  expect_valid_weights(dense);
  EXPECT_LT((dense - sparse).cwiseAbs().maxCoeff(), 1e-7);
  // Both kinds of vertex are there: with every weight positive, and with some at zero.
  const Eigen::Index all_positive = ((dense.array() > 0).rowwise().count() == H).count();
  EXPECT_GT(all_positive, n / 10);
  EXPECT_LT(all_positive, n - n / 10);
}

// The weights with a limit K (detail::solve_vertex_weights: the greedy choice takes the sign-free optimum of its
// relaxation where it is feasible, the active set elsewhere) are at most K non-zeros on the simplex, the QP's optimum
// on their own support (the active set started there finds nothing lower), and the objective returned is theirs.
TEST(Refine, LimitedWeightsAreTheQpOptimumOnTheirSupport) {
  std::mt19937 rng(11);
  std::normal_distribution<double> gauss;
  const int H = 12, rows = 30;
  std::vector<int> all(H);
  std::iota(all.begin(), all.end(), 0);
  int greedy_wins = 0;
  for (int trial = 0; trial < 300; ++trial) {
    Eigen::MatrixXd a(rows, H);
    for (int k = 0; k < a.size(); ++k) a.data()[k] = gauss(rng);
    a += 2.0 * Eigen::MatrixXd::Ones(rows, H);  // correlated columns, as handles near each other are
    Eigen::VectorXd v(rows);
    for (int k = 0; k < rows; ++k) v(k) = gauss(rng) + 2.0;
    const Eigen::MatrixXd q = a.transpose() * a;
    const Eigen::VectorXd l = a.transpose() * v;
    for (int K : {2, 3, 5}) {
      Eigen::VectorXd w = Eigen::VectorXd::Zero(H), dense;
      w(trial % H) = 1.0;
      const double value = detail::solve_vertex_weights(q, l, K, all, w, Eigen::Ref<Eigen::VectorXd>(dense));
      EXPECT_LE((w.array() > 0).count(), K);
      EXPECT_GE(w.minCoeff(), 0.0);
      EXPECT_NEAR(w.sum(), 1.0, 1e-9);
      EXPECT_NEAR(value, detail::qp_value(q, l, w), 1e-9 * std::abs(value));
      std::vector<int> support;
      for (int j = 0; j < H; ++j)
        if (w(j) > 0) support.push_back(j);
      Eigen::VectorXd again = w;
      const double best = detail::simplex_qp(q, l, support, again);
      EXPECT_GE(best, value - 1e-9 * std::abs(value)) << "trial " << trial << ", K = " << K;
      // (the greedy choice, whose steps take the closed form, beat the largest of the unconstrained weights in 181 of
      // these 900 problems: its result is the one returned there)
      Eigen::VectorXd x = Eigen::VectorXd::Zero(H);
      x(0) = 1.0;
      detail::simplex_qp(q, l, all, x);
      std::vector<int> top(H);
      std::iota(top.begin(), top.end(), 0);
      std::stable_sort(top.begin(), top.end(), [&](int i, int j) { return x(i) > x(j); });
      top.resize(K);
      Eigen::VectorXd t = Eigen::VectorXd::Zero(H);
      t(top[0]) = 1.0;
      greedy_wins += detail::simplex_qp(q, l, top, t) > value + 1e-9 * std::abs(value);
    }
  }
  EXPECT_GT(greedy_wins, 100);
}

// The rigid step's sums (detail::pair_sums), by products over all pairs for dense weights and pair by pair for
// sparse ones, against their definition.
TEST(Refine, PairSumsMatchTheirDefinitionForDenseAndSparseWeights) {
  const int n = 300, H = 6, rows = 9;
  Eigen::MatrixXd vbar = Eigen::MatrixXd::Random(4, n);
  vbar.row(3).setOnes();
  const Eigen::MatrixXd poses = Eigen::MatrixXd::Random(rows, n);
  for (int support : {H, 2}) {  // every handle, or 2 per vertex (below H/4 on average: the pair-by-pair sums)
    Eigen::MatrixXd coords = Eigen::MatrixXd::Zero(H, n);
    for (int i = 0; i < n; ++i)
      for (int s = 0; s < support; ++s)
        coords((i + (support == H ? 1 : 3) * s) % H, i) = 0.1 + std::abs(std::sin(i * 7.0 + s));
    const detail::PairSums sums = detail::pair_sums(vbar, poses, coords);
    for (int j = 0; j < H; ++j) {
      Eigen::MatrixXd target = Eigen::MatrixXd::Zero(rows, 4);
      for (int i = 0; i < n; ++i) target += coords(j, i) * poses.col(i) * vbar.col(i).transpose();
      EXPECT_LT((sums.targets[j] - target).cwiseAbs().maxCoeff(), 1e-10) << "support " << support;
      int shared = 0;
      for (int k = 0; k < H; ++k) {
        Eigen::Matrix4d moment = Eigen::Matrix4d::Zero();
        bool shares = false;
        for (int i = 0; i < n; ++i) {
          moment += coords(k, i) * coords(j, i) * vbar.col(i) * vbar.col(i).transpose();
          shares = shares || (coords(k, i) > 0 && coords(j, i) > 0);
        }
        const auto at = std::find(sums.neighbours[j].begin(), sums.neighbours[j].end(), k);
        ASSERT_EQ(at != sums.neighbours[j].end(), shares) << "handles " << j << ", " << k << ", support " << support;
        if (!shares) continue;
        ++shared;
        EXPECT_LT((sums.moments[j][at - sums.neighbours[j].begin()] - moment).cwiseAbs().maxCoeff(), 1e-10);
      }
      EXPECT_EQ(shared, support == H ? H : 2);  // with 2 per vertex: handle j and j + 3 (mod 6)
    }
  }
}

// Anderson acceleration (detail/anderson.h) on a linear map x ← Mx + b whose M has three distinct eigenvalues near 1:
// with three differences it reaches the fixed point in a few steps, where the plain iteration has barely moved.
TEST(Refine, AndersonAccelerationReachesALinearFixedPointInAFewSteps) {
  const int d = 40;
  const Eigen::MatrixXd basis = Eigen::MatrixXd::Random(d, d) + 4 * Eigen::MatrixXd::Identity(d, d);
  Eigen::VectorXd eigenvalues(d);
  for (int k = 0; k < d; ++k) eigenvalues(k) = k % 3 == 0 ? 0.99 : k % 3 == 1 ? 0.95 : 0.9;
  const Eigen::MatrixXd m = basis * eigenvalues.asDiagonal() * basis.inverse();
  const Eigen::VectorXd b = Eigen::VectorXd::Random(d);
  const Eigen::VectorXd fixed = (Eigen::MatrixXd::Identity(d, d) - m).partialPivLu().solve(b);
  detail::Anderson anderson(3);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(d), plain = x;
  int accelerated = 0;
  for (int it = 0; it < 10; ++it) {
    const Eigen::VectorXd image = m * x + b, next = anderson.next(x, image);
    accelerated += next.size() > 0;
    x = next.size() > 0 ? next : image;
    plain = m * plain + b;
  }
  EXPECT_EQ(accelerated, 9);  // all but the first (no history yet)
  EXPECT_LT((x - fixed).norm(), 1e-8 * fixed.norm());
  EXPECT_GT((plain - fixed).norm(), 0.5 * fixed.norm());
}

// The limited passes between two choices of the K handles keep every vertex's support and solve its weights on it:
// the simplex QP on the support with the vertex's full Q and ℓ (VertexSystems::vertex_on fills only those entries).
TEST(Refine, KeepingTheSupportsSolvesEachVertexsQpOnItsSupport) {
  const SyntheticAnimation s = tube(6, 0.1, 1e-3);
  const Animation& a = s.animation;
  const int n = a.num_vertices(), H = 6;
  RefineOptions o;
  o.max_influences = 2;
  detail::Refiner refiner(a, unrefined_rig(a, H), o);
  refiner.weights();  // chooses the supports
  refiner.affine_transforms();
  const Eigen::MatrixXd chosen = refiner.rig(false).weights;
  const double before = refiner.objective();
  refiner.weights(true);
  const Eigen::MatrixXd kept = refiner.rig(false).weights;
  EXPECT_LE(refiner.objective(), before);
  expect_valid_weights(kept);
  Eigen::MatrixXd vbar(4, n), q_all, l_all;
  vbar.topRows(3) = a.rest.transpose();
  vbar.row(3).setOnes();
  const detail::VertexSystems systems(refiner.transforms());
  systems.compute(vbar, a.poses, 0, n, q_all, l_all);
  int changed = 0;
  for (int i = 0; i < n; ++i) {
    std::vector<int> support;
    for (int j = 0; j < H; ++j)
      if (chosen(i, j) > 0) support.push_back(j);
    for (int j = 0; j < H; ++j)
      ASSERT_FALSE(kept(i, j) > 0 && !(chosen(i, j) > 0)) << "vertex " << i << " gained handle " << j;
    const Eigen::MatrixXd q = Eigen::Map<const Eigen::MatrixXd>(q_all.col(i).data(), H, H);
    const Eigen::VectorXd l = l_all.col(i);
    Eigen::VectorXd w = chosen.row(i).transpose();
    detail::simplex_qp(q, l, support, w);
    EXPECT_LT((w - kept.row(i).transpose()).cwiseAbs().maxCoeff(), 1e-9) << "vertex " << i;
    changed += (kept.row(i) - chosen.row(i)).cwiseAbs().maxCoeff() > 1e-9;
  }
  EXPECT_GT(changed, n / 10);  // the new transforms moved the weights (not a pass that did nothing)
}

TEST(Refine, DensePassesNeverRaiseTheErrorAndStartFromStepThree) {
  const SyntheticAnimation s = tube(5, 0.1, 2e-3);
  const Rig start = unrefined_rig(s.animation, 5);
  RefineOptions o;
  o.relative_tolerance = 0;
  o.max_iterations = 8;
  const RefineResult r = refine_rig(s.animation, start, o);
  expect_monotone(r.history);
  expect_valid_weights(r.rig.weights);
  EXPECT_LE(e_rms(s.animation, r.rig), e_rms(s.animation, start));
}

TEST(Refine, MaxInfluencesIsRespectedExactlyAndPassesAreMonotone) {
  const SyntheticAnimation s = tube(6, 0.1, 1e-3);
  const Rig start = unrefined_rig(s.animation, 6);
  for (int K : {1, 2, 3}) {
    RefineOptions o;
    o.max_influences = K;
    o.relative_tolerance = 0;
    o.max_iterations = 6;
    const RefineResult r = refine_rig(s.animation, start, o);
    EXPECT_LE(max_nonzeros(r.rig.weights), K) << "K = " << K;
    expect_valid_weights(r.rig.weights);
    expect_monotone(r.history);
    expect_monotone(r.placement_history);  // the first passes place the handles without the limit
    EXPECT_EQ(r.iterations, static_cast<int>(r.history.size() + r.placement_history.size()) - 2);
  }
}

TEST(Refine, SparseWeightsAreBetterThanTheTruncatedDenseOnes) {
  // The support choice must beat "keep the K largest weights of the dense solution, renormalise".
  const SyntheticAnimation s = tube(6, 0.1, 1e-3);
  const Rig start = unrefined_rig(s.animation, 6);
  const int K = 2;
  Rig truncated = start;
  for (int i = 0; i < truncated.weights.rows(); ++i) {
    Eigen::RowVectorXd row = truncated.weights.row(i);
    std::vector<int> idx(row.size());
    std::iota(idx.begin(), idx.end(), 0);
    std::sort(idx.begin(), idx.end(), [&](int a, int b) { return row(a) > row(b); });
    Eigen::RowVectorXd kept = Eigen::RowVectorXd::Zero(row.size());
    for (int k = 0; k < K; ++k) kept(idx[k]) = row(idx[k]);
    truncated.weights.row(i) = kept / kept.sum();
  }
  Eigen::MatrixXd w = start.weights;
  solve_weights(s.animation.rest, s.animation.poses, start.transforms, K, w);
  Rig chosen = start;
  chosen.weights = w;
  EXPECT_LE(max_nonzeros(w), K);
  EXPECT_LT(e_rms(s.animation, chosen), e_rms(s.animation, truncated));
}

TEST(Refine, RigidTransformsAreRotationsAndPassesAreMonotone) {
  const SyntheticAnimation s = tube(4, 0.1, 1e-3);
  const Rig start = unrefined_rig(s.animation, 4);
  RefineOptions o;
  o.rigid = true;
  o.max_influences = 2;
  o.relative_tolerance = 0;
  o.max_iterations = 10;
  const RefineResult r = refine_rig(s.animation, start, o);
  expect_rigid(r.rig);
  expect_monotone(r.history);
  expect_monotone(r.placement_history);
  EXPECT_EQ(r.placement_history.size(), 3u);  // a quarter of the passes (10 / 4), and the start
  EXPECT_LE(max_nonzeros(r.rig.weights), 2);
}

// Under a limit K the supports are chosen on the first 5 limited passes and on every 5th after them, and only such a
// pass ends the passes, where the 5 since the last choice gained less than 5 × relative_tolerance (refine.cpp,
// kSelectionPeriod): the passes that keep the supports converge towards the best rig on them, and stopping on one of
// them (as before, on any pass that gained less than the tolerance) cut the limited phase short.
TEST(Refine, LimitedPassesStopOnlyAfterAChoiceAndAWholePeriodsSmallGain) {
  constexpr int kPeriod = 5;
  int stopped_by_the_rule = 0;
  for (unsigned seed : {1u, 2u, 3u, 4u}) {
    const SyntheticAnimation s = tube(5, 0.0, 2e-3, seed);
    const Rig start = unrefined_rig(s.animation, 5);
    for (bool rigid : {true, false}) {
      RefineOptions o;
      o.rigid = rigid;
      o.max_influences = 2;
      o.max_iterations = 400;  // 100 placing the handles, then at most 300 under the limit: the tolerance ends them
      const RefineResult r = refine_rig(s.animation, start, o);
      const std::vector<double>& h = r.history;  // h[k]: the objective after limited pass k, h[0] its start
      const int passes = static_cast<int>(h.size()) - 1;
      SCOPED_TRACE("seed " + std::to_string(seed) + (rigid ? " rigid" : " affine") + ", " + std::to_string(passes) +
                   " limited passes");
      expect_monotone(h);
      ASSERT_GE(passes, 1);  // (noisy: not exact at the start)
      ASSERT_LT(passes, 300);
      if (h[passes] == h[passes - 1]) continue;  // (a pass that rounding made a hair worse, undone: a stop anywhere)
      ASSERT_TRUE(passes <= kPeriod || passes % kPeriod == 0);
      if (passes <= kPeriod) continue;
      EXPECT_LE(h[passes - kPeriod] - h[passes], kPeriod * o.relative_tolerance * h[passes]);
      // Every earlier period gained more.
      for (int c = 2 * kPeriod; c < passes; c += kPeriod)
        EXPECT_GT(h[c - kPeriod] - h[c], kPeriod * o.relative_tolerance * h[c]) << "the period ending at pass " << c;
      ++stopped_by_the_rule;
    }
  }
  EXPECT_GE(stopped_by_the_rule, 4);  // (GCC: all 8, after 10 to 20 limited passes; not at the first 5)
}

// The start from spread clusters is the k-means that Step 2's start from rigid clusters ran: handed over, the
// refinement takes it and ends exactly where it would have; bad clusters handed over show that it does take them.
TEST(Refine, TheSpreadStartTakesOverStepTwosKMeans) {
  const SyntheticAnimation s = tube(4, 0.1, 1e-3, 1);  // (where the start from spread clusters wins)
  const Animation& a = s.animation;
  ClosestFlatOptions flat;
  flat.rigid_starts = true;
  const ClosestFlatResult step2 = fit_closest_flat(a, Eigen::MatrixXd(), Eigen::VectorXd(), 4, flat);
  const RigidClusters& clusters = step2.rigid_clusters;
  ASSERT_EQ(clusters.labels.size(), static_cast<size_t>(a.num_vertices()));
  const Rig start = unrefined_rig(a, 4);
  RefineOptions o;
  o.rigid = true;
  o.max_influences = 2;
  ASSERT_EQ(clusters.rounds, o.cluster_rounds);
  const RefineResult plain = refine_rig(a, start, o);
  const RefineResult taken = refine_rig(a, start, o, {}, &clusters);
  EXPECT_EQ(taken.rig.weights, plain.rig.weights);
  EXPECT_EQ(taken.rig.transforms, plain.rig.transforms);
  EXPECT_EQ(taken.history, plain.history);
  RigidClusters bad = clusters;
  std::fill(bad.labels.begin(), bad.labels.end(), 0);
  bad.motions = start.transforms;
  const RefineResult from_bad = refine_rig(a, start, o, {}, &bad);
  EXPECT_NE(from_bad.history, plain.history);
  bad.rounds = o.cluster_rounds + 1;  // not the k-means this refinement would run: ignored
  EXPECT_EQ(refine_rig(a, start, o, {}, &bad).history, plain.history);
}

TEST(Refine, TheSpansRigidPointsAreFoundFromCornersThatBlendTheBones) {
  // The corners are affine blends of rigid bones (as Step 3's are where no vertex moves with one bone alone): each
  // corner's search must end at the bone it is nearest to, to rounding (50 rounds of alternating projections left
  // errors of 0.008–0.087 here).
  const SyntheticAnimation s = tube(5, 0.0, 0.0, 7);
  const int H = 5;
  const Eigen::MatrixXd blend = 0.6 * Eigen::MatrixXd::Identity(H, H) + Eigen::MatrixXd::Constant(H, H, 0.4 / H);
  Rig corners = s.truth;
  corners.transforms = s.truth.transforms * blend;  // columns of `blend` sum to 1: points of the bones' affine span
  detail::Refiner refiner(s.animation, corners, RefineOptions{});
  refiner.rotations_in_span(50);
  const Rig found = refiner.rig(false);
  for (int j = 0; j < H; ++j)
    EXPECT_LT((found.transforms.col(j) - s.truth.transforms.col(j)).cwiseAbs().maxCoeff(), 1e-9) << "handle " << j;
}

TEST(Refine, SyntheticRigidSparseRigIsRecovered) {
  // An exact rigid LBS animation with sparse weights (no shear, no noise): fit --rigid --max-influences K
  // reproduces it.
  const SyntheticAnimation s = tube(4, 0.0, 0.0, 3, 0.1);
  const int K = max_nonzeros(s.truth.weights);
  ASSERT_EQ(K, 2);
  FitOptions o;
  o.handles = 4;
  o.refine.rigid = true;
  o.refine.max_influences = K;
  o.refine.max_iterations = 200;
  o.refine.relative_tolerance = 1e-6;
  const FitResult r = fit(s.animation, o);
  EXPECT_LT(r.metrics.e_rms, 1e-3);
  expect_rigid(r.rig);
  EXPECT_LE(max_nonzeros(r.rig.weights), K);
  expect_valid_weights(r.rig.weights);
}

TEST(Refine, PassesStopOnceTheFitIsExact) {
  // Exact rigid rigs whose rigid start is already at E_RMS 3e-8–5e-8: the relative stop test alone kept the passes
  // going at rounding level, 100 and 55 of them. They stop once the RMS distance is below 1e-9 of the diagonal
  // (E_RMS 2e-6).
  for (unsigned seed : {3u, 11u}) {
    FitOptions o;
    o.handles = 4;
    o.refine.rigid = true;
    const FitResult r = fit(tube(4, 0.0, 0.0, seed).animation, o);
    EXPECT_LT(r.metrics.e_rms, 2e-6) << "seed " << seed;
    EXPECT_LT(r.refine_iterations, 10) << "seed " << seed;
  }
}

TEST(Refine, SolvingTheRestPoseOfAnExactRigKeepsItsRestPositions) {
  // With solve_rest the rig carries its own rest positions, also where the refinement had nothing to improve (here no
  // pass runs: the start is exact) and the fit may keep Step 3's rig, which has none (it did on the old code).
  for (unsigned seed : {3u, 5u, 7u}) {
    const Animation a = tube(3, 0.3, 0.0, seed).animation;
    FitOptions o;
    o.handles = 3;
    o.refine.solve_rest = true;
    const FitResult r = fit(a, o);
    ASSERT_EQ(r.rig.rest.rows(), a.num_vertices()) << "seed " << seed;
    EXPECT_LT((r.rig.rest - a.rest).cwiseAbs().maxCoeff(), 1e-6) << "seed " << seed;
  }
}

TEST(Refine, FitReportsRigidTransformsInTheInputUnits) {
  // The fit works in normalised coordinates; mapping back must keep the rotations orthonormal.
  SyntheticAnimation s = tube(3, 0.0, 1e-3);
  s.animation.rest = (s.animation.rest.array() * 250.0 + 1e4).matrix();
  s.animation.poses = (s.animation.poses.array() * 250.0 + 1e4).matrix();
  FitOptions o;
  o.handles = 3;
  o.refine.rigid = true;
  const FitResult r = fit(s.animation, o);
  expect_rigid(r.rig);
  EXPECT_LT(r.metrics.e_rms, 50.0);
}

TEST(Refine, SmoothnessMakesNeighbouringWeightsCloser) {
  const SyntheticAnimation s = tube(5, 0.1, 5e-3);
  const Rig start = unrefined_rig(s.animation, 5);
  auto roughness = [&](const Eigen::MatrixXd& w) { return test::weight_roughness(w, s.animation.faces); };
  RefineOptions o;
  o.max_influences = 3;
  o.max_iterations = 10;
  const RefineResult plain = refine_rig(s.animation, start, o);
  o.smoothness = 1000.0;
  const RefineResult smooth = refine_rig(s.animation, start, o);
  expect_monotone(smooth.history);
  EXPECT_LT(roughness(smooth.rig.weights), 0.8 * roughness(plain.rig.weights));
  EXPECT_LE(max_nonzeros(smooth.rig.weights), 3);
  expect_valid_weights(smooth.rig.weights);
}

TEST(Refine, SolvingTheRestPoseHelpsWhenTheGivenOneIsOff) {
  // The animation is made from one rest pose, but the fit is given a distorted one.
  SyntheticAnimation s = tube(4, 0.1, 0.0);
  Animation distorted = s.animation;
  for (int i = 0; i < distorted.rest.rows(); ++i) distorted.rest(i, 1) += 0.02 * std::sin(7.0 * distorted.rest(i, 0));
  FitOptions o;
  o.handles = 4;
  const FitResult plain = fit(distorted, o);
  o.refine.solve_rest = true;
  const FitResult solved = fit(distorted, o);
  ASSERT_EQ(solved.rig.rest.rows(), distorted.rest.rows());
  EXPECT_LT(solved.metrics.e_rms, plain.metrics.e_rms);
  // Errors are still measured against the input poses with the given rest pose's diagonal.
  EXPECT_DOUBLE_EQ(solved.metrics.diagonal, plain.metrics.diagonal);
  EXPECT_NEAR(solved.metrics.e_rms, e_rms(distorted, solved.rig), 1e-9);
}

TEST(Refine, RejectsOptionsOutOfRange) {
  const SyntheticAnimation s = tube(3, 0.1, 0.0);
  const Rig start = s.truth;
  RefineOptions o;
  o.max_influences = -1;
  EXPECT_THROW(refine_rig(s.animation, start, o), Error);
  o = {};
  o.smoothness = -1;
  EXPECT_THROW(refine_rig(s.animation, start, o), Error);
  o = {};
  o.max_iterations = 0;
  o.rigid = true;
  EXPECT_THROW(refine_rig(s.animation, start, o), Error);
  Rig wrong = start;
  wrong.weights.conservativeResize(wrong.weights.rows() - 1, Eigen::NoChange);
  EXPECT_THROW(refine_rig(s.animation, wrong, {}), Error);
}

TEST(Refine, MoreInfluencesThanHandlesIsNoLimit) {
  // K ≥ H: every vertex may use every handle, as with K = 0 (Dem Bones and the engines read it so).
  const SyntheticAnimation s = tube(3, 0.1, 1e-3);
  RefineOptions dense, k8;
  dense.max_iterations = k8.max_iterations = 4;
  k8.max_influences = 8;
  Rig start = s.truth;
  start.weights = Eigen::MatrixXd::Constant(start.num_vertices(), 3, 1.0 / 3);
  const RefineResult a = refine_rig(s.animation, start, dense), b = refine_rig(s.animation, start, k8);
  EXPECT_EQ(a.rig.weights, b.rig.weights);
  EXPECT_EQ(a.history, b.history);
  EXPECT_TRUE(b.placement_history.empty());
}

TEST(Refine, RealDataPassesAreMonotoneAndMeetTheRigidTarget) {
  const std::string dir = std::string(HYPERSKIN_DATA_DIR) + "/pcow";
  if (!std::filesystem::exists(dir + "/rest.obj")) GTEST_SKIP() << dir << " not found";
  const Animation a = io::read_obj_animation(dir + "/rest.obj", {dir + "/poses"});
  FitOptions o;
  o.handles = 18;
  o.refine.rigid = true;
  o.refine.max_influences = 4;
  const FitResult r = fit(a, o);
  expect_monotone(r.refine_history);
  expect_monotone(r.refine_placement_history);
  expect_rigid(r.rig);
  EXPECT_LE(max_nonzeros(r.rig.weights), 4);
  EXPECT_LE(r.metrics.e_rms, 6.0);  // the target for pcow H=18 --rigid --max-influences 4
}

TEST(Refine, SameResultForOneAndTwoThreads) {
  SyntheticOptions so;  // more than 2 blocks of 256 vertices, so that the loops really run in parallel
  so.handles = 5;
  so.rings = 80;
  so.segments = 12;
  so.noise = 2e-3;
  const SyntheticAnimation s = make_synthetic_animation(so);
  const Rig start = unrefined_rig(s.animation, 5);
  RefineOptions o;
  o.rigid = true;
  o.max_influences = 3;
  o.smoothness = 100;
  o.solve_rest = true;
  o.max_iterations = 5;
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  const RefineResult one = refine_rig(s.animation, start, o);
  omp_set_num_threads(2);
  const RefineResult two = refine_rig(s.animation, start, o);
  omp_set_num_threads(threads);
  EXPECT_EQ(one.rig.weights, two.rig.weights);
  EXPECT_EQ(one.rig.transforms, two.rig.transforms);
  EXPECT_EQ(one.rig.rest, two.rig.rest);
}

TEST(Refine, RigidRigIsRigidEvenForHandlesWithoutWeight) {
  // Found by fuzz_fit: a handle that no vertex uses kept Step 3's (here: zero) transform, which is not a rotation.
  const SyntheticAnimation s = tube(3, 0.1, 1e-3);
  Rig start = unrefined_rig(s.animation, 3);
  start.weights.conservativeResize(Eigen::NoChange, 4);
  start.weights.col(3).setZero();
  start.transforms.conservativeResize(Eigen::NoChange, 4);
  start.transforms.col(3).setZero();
  for (int passes : {1, 2}) {
    RefineOptions o;
    o.rigid = true;
    o.max_iterations = passes;
    expect_rigid(refine_rig(s.animation, start, o).rig);
  }
}

TEST(Refine, WeightsStayOnTheSimplexWhenEveryPoseCollapsesToAPoint) {
  // Found by fuzz_fit: two vertices, both poses collapsed to the origin, one handle, --rigid. The weight QP of the
  // vertex at the origin is singular, and rounding in its solve set that vertex's only weight to 0.
  Animation a;
  a.rest = Eigen::MatrixXd::Zero(2, 3);
  a.rest(0, 0) = 0.75;
  a.poses = Eigen::MatrixXd::Zero(6, 2);
  FitOptions o;
  o.handles = 1;
  o.vertex_transforms.normal_weight = 0;
  o.closest_flat.lbfgs_memory = 0;  // the conditions of the fuzzer's find (the alternation)
  o.refine.rigid = true;
  o.refine.max_iterations = 4;
  const FitResult r = fit(a, o);
  ASSERT_EQ(r.rig.weights.rows(), 2);
  EXPECT_DOUBLE_EQ(r.rig.weights(0, 0), 1.0);
  EXPECT_DOUBLE_EQ(r.rig.weights(1, 0), 1.0);
  expect_rigid(r.rig);
}

// The Gauss–Newton system (detail/rig_newton.h) is the joint Gauss–Newton system of the motions and the weights with
// the weights eliminated: checked against Jacobians by finite differences of the residual, through rig_newton_move
// for the motions and along 1ᵀδw = 0 for each vertex's weights on its support (the last weight takes −Σ δw_k). With
// 9 handles, the supports of 2 take the entry-by-entry elimination and those of 3 the rank updates.
TEST(RigNewton, SystemIsTheJointSystemWithTheWeightsEliminated) {
  std::mt19937 rng(5);
  std::normal_distribution<double> gauss;
  const int n = 9, H = 9, P = 2;
  Eigen::MatrixXd vbar(4, n), poses(3 * P, n), coords = Eigen::MatrixXd::Zero(H, n);
  for (int i = 0; i < n; ++i) {
    for (int c = 0; c < 3; ++c) vbar(c, i) = gauss(rng);
    vbar(3, i) = 1;
    for (int r = 0; r < 3 * P; ++r) poses(r, i) = gauss(rng);
    // supports of 1, 2 and 3 handles
    const int s = 1 + i % 3;
    for (int k = 0; k < s; ++k) coords((i + k) % H, i) = 1.0 + k;
    coords.col(i) /= coords.col(i).sum();
  }
  for (bool rigid : {true, false}) {
    Eigen::MatrixXd transforms(12 * P, H);
    for (int p = 0; p < P; ++p)
      for (int j = 0; j < H; ++j) {
        Eigen::Matrix<double, 3, 4> t;
        t.setRandom();
        if (rigid) t.leftCols<3>() = Eigen::Quaterniond::UnitRandom().toRotationMatrix();
        set_transform_at(transforms, p, j, t);
      }
    const int u = detail::motion_unknowns(rigid), m = u * H * P;
    auto residual = [&](const Eigen::MatrixXd& t, const Eigen::MatrixXd& w, int i) {
      Eigen::VectorXd r = -poses.col(i);
      for (int p = 0; p < P; ++p)
        for (int j = 0; j < H; ++j) r.segment<3>(3 * p) += w(j, i) * transform_at(t, p, j) * vbar.col(i);
      return r;
    };
    const detail::RigNewtonSystem system = detail::rig_newton_system(vbar, poses, coords, transforms, rigid);
    Eigen::MatrixXd normal = Eigen::MatrixXd::Zero(m, m);
    Eigen::VectorXd gradient = Eigen::VectorXd::Zero(m);
    const double h = 1e-6;
    for (int i = 0; i < n; ++i) {
      Eigen::MatrixXd jt(3 * P, m);
      for (int k = 0; k < m; ++k) {
        const Eigen::VectorXd e = Eigen::VectorXd::Unit(m, k) * h;
        jt.col(k) = (residual(detail::rig_newton_move(transforms, e, rigid), coords, i) -
                     residual(detail::rig_newton_move(transforms, -e, rigid), coords, i)) / (2 * h);
      }
      std::vector<int> support;
      for (int j = 0; j < H; ++j)
        if (coords(j, i) > 0) support.push_back(j);
      const int s = static_cast<int>(support.size());
      const Eigen::VectorXd r = residual(transforms, coords, i);
      Eigen::MatrixXd projected = jt;
      Eigen::VectorXd projected_r = r;
      if (s > 1) {
        Eigen::MatrixXd jw(3 * P, s - 1);
        for (int k = 0; k + 1 < s; ++k) {
          Eigen::MatrixXd w = coords;
          w(support[k], i) += h, w(support[s - 1], i) -= h;
          jw.col(k) = (residual(transforms, w, i) - r) / h;  // (exact: linear in the weights)
        }
        // I − Jw (JwᵀJw)⁻¹ Jwᵀ applied to Jt and r
        const Eigen::MatrixXd g = jw.transpose() * jw;
        projected -= jw * g.ldlt().solve(jw.transpose() * jt);
        projected_r -= jw * g.ldlt().solve(jw.transpose() * r);
      }
      normal += jt.transpose() * projected;
      gradient += jt.transpose() * projected_r;
    }
    const double scale = normal.cwiseAbs().maxCoeff();
    EXPECT_LT((system.normal - normal).cwiseAbs().maxCoeff(), 1e-6 * scale) << (rigid ? "rigid" : "affine");
    EXPECT_LT((system.gradient - gradient).cwiseAbs().maxCoeff(), 1e-6 * scale) << (rigid ? "rigid" : "affine");
    // Rigid moves keep rotations.
    if (rigid) {
      const Eigen::MatrixXd moved = detail::rig_newton_move(transforms, Eigen::VectorXd::Constant(m, 0.3), true);
      for (int p = 0; p < P; ++p)
        for (int j = 0; j < H; ++j) {
          const Eigen::Matrix3d rot = transform_at(moved, p, j).leftCols<3>();
          EXPECT_LT((rot.transpose() * rot - Eigen::Matrix3d::Identity()).norm(), 1e-12);
          EXPECT_NEAR(rot.determinant(), 1.0, 1e-12);
        }
    }
  }
}

// The Gauss–Newton steps after the passes (RefineOptions::newton_steps), from Step 3's rig of exact rigs of 4
// separate pieces (9 bones) with 4 poses, bent up to 1.5 rad, where the weights and the motions are strongly coupled:
// the rigid passes crawl, the steps finish. The affine refinement's steps are only checked to lower the objective.
// (Step 3's rig from a fit without Step 2's extra starts: with them, Step 2's longer iterations took seed 1's flat
// so close that its rigid passes ended at E_RMS 9.9e-4, with nothing left for the steps to show.)
TEST(Refine, GaussNewtonStepsFinishRigsWhereThePassesCrawl) {
  for (unsigned seed : {1u, 7u}) {
    const Animation a = four_pieces(4, 100 * seed + 7, 1.5);
    const Rig start = unrefined_rig(a, 9, false);
    for (bool rigid : {true, false}) {
      RefineOptions o;
      o.rigid = rigid;
      o.newton_steps = 0;
      const RefineResult passes = refine_rig(a, start, o);
      o.newton_steps = 30;
      const RefineResult steps = refine_rig(a, start, o);
      EXPECT_TRUE(passes.newton_history.empty());
      EXPECT_EQ(steps.history, passes.history);  // the same passes first
      if (rigid) expect_rigid(steps.rig);
      expect_valid_weights(steps.rig.weights);
      std::vector<double> objectives = {passes.history.back()};
      objectives.insert(objectives.end(), steps.newton_history.begin(), steps.newton_history.end());
      for (size_t k = 1; k < objectives.size(); ++k) EXPECT_LT(objectives[k], objectives[k - 1]) << "step " << k;
      const double before = e_rms(a, passes.rig), after = e_rms(a, steps.rig);
      EXPECT_LE(after, before * (1 + 1e-9));
      std::printf("seed %u %s: %zu passes to E_RMS %.3g, then %zu steps to %.3g\n", seed, rigid ? "rigid" : "affine",
                  passes.history.size() - 1, before, steps.newton_history.size(), after);
      if (!rigid) continue;
      EXPECT_GT(before, 1e-3) << "seed " << seed;
      EXPECT_LT(after, 1e-5) << "seed " << seed;
    }
  }
}

// Near an exact fit (E_RMS below 0.02) the refinement's Gauss–Newton steps go on where three together gain less than
// 20 % and stop only below 5 % (refine.cpp, kNearExactERms): there they crawl while the supports change, towards an
// exact rig. Exact rigs of 4 separate pieces (9 rigid bones) with 4 poses bent up to 0.3 rad, from Step 3's rig:
// wherever the steps went on past the old stop, that was near exact. Of seeds 1–16, 5 went on from above E_RMS 1e-3
// (where the old stop left them: 0.0015–0.0062) to below it in GCC's build; 3 of them are here. Which do moves with
// rounding: in clang's sanitized build all 3 went on, and 1 ended below 1e-3.
TEST(Refine, GaussNewtonStepsGoOnNearAnExactRig) {
  int went_on = 0, recovered = 0;
  for (unsigned seed : {1u, 9u, 11u}) {
    // (Joined into one mesh: Step 2's start from the pieces fitted apart makes Step 3's rig exact already.)
    const Animation a = hyperskin::test::joined(four_pieces(4, 100 * seed + 7, 0.3), 4);
    RefineOptions o;
    o.rigid = true;
    const RefineResult r = refine_rig(a, unrefined_rig(a, 9), o);
    const int n = a.num_vertices(), P = a.num_poses();
    const double diagonal = bounding_box_diagonal(a.rest);
    auto e = [&](double objective) { return e_rms_from_squared_error(objective, n, P, diagonal); };
    std::vector<double> objectives = {r.history.back()};
    objectives.insert(objectives.end(), r.newton_history.begin(), r.newton_history.end());
    size_t old_stop = objectives.size() - 1;  // where a 20 % rule at any error would have stopped
    for (size_t k = 3; k < objectives.size(); ++k)
      if (objectives[k] > 0.8 * objectives[k - 3]) {
        old_stop = k;
        break;
      }
    std::printf("seed %u: %zu steps, E_RMS %.3g after the passes, %.3g at step %zu, %.3g at the end\n", seed,
                objectives.size() - 1, e(objectives[0]), e(objectives[old_stop]), old_stop, e(objectives.back()));
    if (old_stop + 1 == objectives.size()) continue;
    EXPECT_LT(e(objectives[old_stop]), 0.02) << "seed " << seed;
    ++went_on;
    recovered += e(objectives[old_stop]) > 1e-3 && e(objectives.back()) < 1e-3;
  }
  EXPECT_GE(went_on, 2);
  EXPECT_GE(recovered, 1);
}

// No Gauss–Newton steps where the system would be large: 6HP = 4800 motion unknowns (H = 20, 40 poses).
TEST(Refine, NoGaussNewtonStepsWithManyMotionUnknowns) {
  SyntheticOptions so;
  so.handles = 6;
  so.poses = 40;
  so.rings = 12;
  so.segments = 12;
  so.noise = 1e-3;
  const SyntheticAnimation s = make_synthetic_animation(so);
  RefineOptions o;
  o.rigid = true;
  const RefineResult r = refine_rig(s.animation, unrefined_rig(s.animation, 20), o);
  EXPECT_GT(r.rig.num_handles(), 0);
  EXPECT_TRUE(r.newton_history.empty());
  o.max_iterations = 5;  // with a smaller H the steps do run (noise: never exact)
  const RefineResult few = refine_rig(s.animation, unrefined_rig(s.animation, 4), o);
  EXPECT_FALSE(few.newton_history.empty());
}
