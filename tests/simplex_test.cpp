// Tests of Step 3 (simplex.h): the minimum-volume enclosing simplex.
#include <gtest/gtest.h>
#include <hyperskin/simplex.h>

#include <Eigen/Dense>
#include <numeric>
#include <random>

#include "detail/row_lp.h"  // the choice of row-LP solver (src/detail), to test both

using namespace hyperskin;

namespace {

/// Random barycentric coordinates: `count` points, `corners` coordinates each, each point on a random face of
/// dimension at most `support − 1` (so that many points lie on the facets, which pins the simplex down).
Eigen::MatrixXd sparse_barycentric(int count, int corners, int support, unsigned seed) {
  std::mt19937 rng(seed);
  std::exponential_distribution<double> expo(1.0);
  Eigen::MatrixXd b = Eigen::MatrixXd::Zero(corners, count);
  std::vector<int> idx(corners);
  for (int i = 0; i < count; ++i) {
    std::iota(idx.begin(), idx.end(), 0);
    std::shuffle(idx.begin(), idx.end(), rng);
    for (int k = 0; k < support; ++k) b(idx[k], i) = expo(rng);
    b.col(i) /= b.col(i).sum();
  }
  return b;
}

/// Max over true corners of the distance to the nearest recovered corner, relative to the simplex's size.
double corner_error(const Eigen::MatrixXd& truth, const Eigen::MatrixXd& found) {
  double size = 0, worst = 0;
  for (int a = 0; a < truth.cols(); ++a)
    for (int b = 0; b < truth.cols(); ++b) size = std::max(size, (truth.col(a) - truth.col(b)).norm());
  for (int a = 0; a < truth.cols(); ++a) {
    double nearest = 1e300;
    for (int b = 0; b < found.cols(); ++b) nearest = std::min(nearest, (truth.col(a) - found.col(b)).norm());
    worst = std::max(worst, nearest);
  }
  return worst / size;
}

}  // namespace

/// Parameters: dimension d, and whether the row LPs use the dense solver (true) or Clp (false).
class SimplexRecovery : public ::testing::TestWithParam<std::tuple<int, bool>> {};

TEST_P(SimplexRecovery, CornersOfASampledSimplexAreRecovered) {
  const auto [d, dense] = GetParam();
  std::mt19937 rng(d);
  std::normal_distribution<double> gauss;
  Eigen::MatrixXd corners(d, d + 1);
  for (int k = 0; k < corners.size(); ++k) corners.data()[k] = gauss(rng);
  // Points inside, with the corners among them (the "pure pixel" case) and many on the facets.
  Eigen::MatrixXd bary(d + 1, 2000 + d + 1);
  bary << Eigen::MatrixXd::Identity(d + 1, d + 1), sparse_barycentric(2000, d + 1, std::min(d, 3), d + 100);
  const Eigen::MatrixXd points = corners * bary;
  const SimplexResult r = detail::min_volume_simplex_using(
      dense ? detail::RowLpSolver::dense : detail::RowLpSolver::clp, points, SimplexOptions{}, {});
  EXPECT_LT(corner_error(corners, r.corners), 1e-6);
  EXPECT_GE(r.weights.minCoeff(), 0.0);
  EXPECT_LT((r.weights.rowwise().sum().array() - 1.0).abs().maxCoeff(), 1e-12);
  // The weights reproduce the points.
  EXPECT_LT((r.corners * r.weights.transpose() - points).cwiseAbs().maxCoeff(), 1e-9);
}

INSTANTIATE_TEST_SUITE_P(Dimensions, SimplexRecovery,
                         ::testing::Combine(::testing::Values(1, 2, 3, 5, 9, 20), ::testing::Bool()));

TEST(Simplex, ManyPointsRecoverTheSimplexTooWhenTheNearestAreCheckedFirst) {
  // Above 20 000 points each row LP checks the tenth of the points nearest to its two facets first, and all of them
  // only when those hold (RowConstraints::nearest): the result must still be the true simplex, enclosing every point.
  const int d = 6;
  std::mt19937 rng(3);
  std::normal_distribution<double> gauss;
  Eigen::MatrixXd corners(d, d + 1);
  for (int k = 0; k < corners.size(); ++k) corners.data()[k] = gauss(rng);
  Eigen::MatrixXd bary(d + 1, 30000 + d + 1);
  bary << Eigen::MatrixXd::Identity(d + 1, d + 1), sparse_barycentric(30000, d + 1, 3, 17);
  const Eigen::MatrixXd points = corners * bary;
  const SimplexResult r = min_volume_simplex(points);
  EXPECT_LT(corner_error(corners, r.corners), 1e-6);
  EXPECT_GE(r.weights.minCoeff(), 0.0);
  EXPECT_LT((r.corners * r.weights.transpose() - points).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Simplex, CoarseOnlyKeepsTheCoarseLevelsSimplexGrownToEncloseEveryPoint) {
  // 10 000 points: a coarse level of 2000. With coarse_only every sweep runs there; the result still encloses and
  // reproduces every point, with a volume no smaller than the full run's. Without a coarse level nothing changes.
  const int d = 4;
  std::mt19937 rng(5);
  std::normal_distribution<double> gauss;
  Eigen::MatrixXd corners(d, d + 1);
  for (int k = 0; k < corners.size(); ++k) corners.data()[k] = gauss(rng);
  Eigen::MatrixXd bary(d + 1, 10000);
  bary << sparse_barycentric(10000, d + 1, 3, 23);
  const Eigen::MatrixXd points = corners * bary;
  auto volume = [](const Eigen::MatrixXd& c) {
    Eigen::MatrixXd h(c.rows() + 1, c.cols());
    h << c, Eigen::RowVectorXd::Ones(c.cols());
    return std::abs(h.determinant());
  };
  SimplexOptions o;
  o.coarse_only = true;
  int coarse_sweeps = 0, fine_sweeps = 0;
  const SimplexResult r = min_volume_simplex(points, o, [&](const Progress& p) {
    if (p.message.find("sweep") != std::string::npos) ++(p.message.rfind("coarse", 0) == 0 ? coarse_sweeps : fine_sweeps);
    return true;
  });
  EXPECT_GT(coarse_sweeps, 0);
  EXPECT_EQ(fine_sweeps, 0);
  EXPECT_GE(r.weights.minCoeff(), 0.0);
  EXPECT_LT((r.weights.rowwise().sum().array() - 1.0).abs().maxCoeff(), 1e-12);
  EXPECT_LT((r.corners * r.weights.transpose() - points).cwiseAbs().maxCoeff(), 1e-9);
  const SimplexResult full = min_volume_simplex(points);
  EXPECT_GE(volume(r.corners), (1 - 1e-9) * volume(full.corners));

  o.subsample_points = 0;
  const SimplexResult direct = min_volume_simplex(points, o);
  o.coarse_only = false;
  EXPECT_EQ(direct.corners, min_volume_simplex(points, o).corners);
}

TEST(RowLp, ChecksEveryPointOnceTheNearestOnesHold) {
  // The row LP of facet 0 (with the last facet) for points in a triangle, from a triangle twice as large. Told to
  // check first the points farthest from the facets (none of which an answer violates), it must still bring in the
  // others and reach the same optimum, feasible for every point.
  const Eigen::MatrixXd corners = (Eigen::MatrixXd(2, 3) << 0, 1, 0, 0, 0, 1).finished();
  const int n = 3000;
  Eigen::MatrixXd hom(3, n);
  hom.topRows(2) = corners * sparse_barycentric(n, 3, 3, 9);
  hom.row(2).setOnes();
  Eigen::MatrixXd big(3, 3);
  big.topRows(2) = (2.0 * corners).colwise() - Eigen::Vector2d(1.0 / 3, 1.0 / 3);
  big.row(2).setOnes();
  const Eigen::MatrixXd x = big.inverse();
  const Eigen::VectorXd now = (x.row(0) * hom).transpose(), upper = now + (x.row(2) * hom).transpose();
  Eigen::VectorXd objective = Eigen::VectorXd::Zero(3);
  objective.head(2) = x.topLeftCorner(2, 2).inverse().col(0);
  const std::vector<int> seed = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9};
  std::vector<int> farthest(n);
  std::iota(farthest.begin(), farthest.end(), 0);
  std::partial_sort(farthest.begin(), farthest.begin() + 100, farthest.end(), [&](int a, int b) {
    return std::min(now(a), upper(a) - now(a)) > std::min(now(b), upper(b) - now(b));
  });
  farthest.resize(100);
  const std::vector<std::vector<int>> all, screen = {farthest, {farthest.begin(), farthest.begin() + 10}};
  Eigen::VectorXd plain, screened;
  ASSERT_TRUE(detail::solve_row_lp(detail::RowLpSolver::dense, {hom, upper, all}, objective, x.row(0).transpose(), seed,
                                   plain));
  ASSERT_TRUE(detail::solve_row_lp(detail::RowLpSolver::dense, {hom, upper, screen}, objective,
                                   x.row(0).transpose(), seed, screened));
  const Eigen::VectorXd values = hom.transpose() * screened;
  EXPECT_GE(values.minCoeff(), -1e-9);
  EXPECT_LE((values - upper).maxCoeff(), 1e-9);
  EXPECT_NEAR(objective.dot(screened), objective.dot(plain), 1e-9 * std::abs(objective.dot(plain)));
  EXPECT_GT(objective.dot(plain), 1.5 * objective.dot(x.row(0).transpose()));  // the facet did move
}

TEST(Simplex, DenseAndClpRowLpsBothShrinkAnOversizedSimplex) {
  // No pure points and a start far from the answer, in 12 dimensions: with either LP solver the sweeps must enclose
  // every point and shrink the start (millions of times the true volume) to within twice the true volume. (The
  // cyclic row LPs can stall above the true volume, and ties broken differently lead to different stalls: measured
  // 1.03 to 1.12 times the true volume in -march=native builds on Intel CPUs, 1.35 (dense) and 1.42 (Clp) in
  // portable and sanitized ones, whose rounding differs, and 1.06 (dense) and 1.65 (Clp, the same after 100
  // sweeps) in a -march=native build on an AMD EPYC.)
  const int d = 12;
  std::mt19937 rng(7);
  std::normal_distribution<double> gauss;
  Eigen::MatrixXd corners(d, d + 1);
  for (int k = 0; k < corners.size(); ++k) corners.data()[k] = gauss(rng);
  const Eigen::MatrixXd points = corners * sparse_barycentric(4000, d + 1, 3, 11);
  auto volume = [&](const Eigen::MatrixXd& c) { return std::abs((c.rightCols(d).colwise() - c.col(0)).determinant()); };
  for (bool dense : {true, false}) {
    SimplexOptions o;
    o.max_sweeps = 20;
    o.joint_steps = 0;
    const SimplexResult r =
        detail::min_volume_simplex_using(dense ? detail::RowLpSolver::dense : detail::RowLpSolver::clp, points, o, {});
    EXPECT_GE(r.weights.minCoeff(), 0.0) << "dense " << dense;
    EXPECT_LT((r.corners * r.weights.transpose() - points).cwiseAbs().maxCoeff(), 1e-9) << "dense " << dense;
    EXPECT_LE(volume(r.corners), volume(corners) * 2.0) << "dense " << dense;
  }
}

TEST(Simplex, ShrinksAnOversizedStartWithoutPurePoints) {
  // No point sits at a corner; points on the facets still determine the simplex. The result must enclose every
  // point and be no larger than the true simplex (which is one enclosing simplex).
  const int d = 3;
  Eigen::MatrixXd corners(d, d + 1);
  corners << 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1;
  const Eigen::MatrixXd points = corners * sparse_barycentric(3000, d + 1, 2, 5);
  SimplexOptions o;
  o.max_sweeps = 500;
  o.relative_tolerance = 1e-10;
  const SimplexResult r = min_volume_simplex(points, o);
  auto volume = [&](const Eigen::MatrixXd& c) {
    const Eigen::MatrixXd edges = c.rightCols(d).colwise() - c.col(0);
    return std::abs(edges.determinant());
  };
  EXPECT_LE(volume(r.corners), volume(corners) * (1 + 1e-6));
  EXPECT_LT(corner_error(corners, r.corners), 0.02);
  EXPECT_GE(r.weights.minCoeff(), 0.0);
}

TEST(Simplex, RejectsDegeneratePoints) {
  Eigen::MatrixXd points = Eigen::MatrixXd::Zero(3, 50);
  points.row(0).setLinSpaced(50, 0, 1);  // all on a line in R^3
  EXPECT_THROW(min_volume_simplex(points), Error);
}

TEST(Simplex, RigFromFlatCoordinatesReproducesTheFlat) {
  // simplex_rig: handles are points of the flat, weights are barycentric, and W·handles = each vertex's point.
  std::mt19937 rng(3);
  std::normal_distribution<double> gauss;
  const int H = 4, dim = 24, n = 300;
  Eigen::MatrixXd flat(dim, H);
  for (int k = 0; k < flat.size(); ++k) flat.data()[k] = gauss(rng);
  Eigen::MatrixXd coords(H, n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < H; ++j) coords(j, i) = gauss(rng);
    coords(H - 1, i) = 1.0 - coords.col(i).head(H - 1).sum();  // affine coordinates: may be negative
  }
  const Rig rig = simplex_rig(flat, coords);
  EXPECT_GE(rig.weights.minCoeff(), 0.0);
  EXPECT_LT((rig.transforms * rig.weights.transpose() - flat * coords).cwiseAbs().maxCoeff(), 1e-9);
}
