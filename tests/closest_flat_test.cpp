// Tests of Step 2 (closest_flat.h).
#include <gtest/gtest.h>
#include <hyperskin/closest_flat.h>
#include <hyperskin/synthetic.h>
#include <hyperskin/vertex_transforms.h>

using namespace hyperskin;

namespace {
SyntheticAnimation noisy_tube(double noise) {
  SyntheticOptions so;
  so.handles = 4;
  so.poses = 8;
  so.noise = noise;
  return make_synthetic_animation(so);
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
  for (bool extrapolate : {false, true}) {
    ClosestFlatOptions o;
    o.extrapolate = extrapolate;
    o.start_fraction = 0.5;
    o.relative_tolerance = 0;
    o.max_iterations = 40;
    const ClosestFlatResult r = fit_closest_flat(s.animation, t.transforms, t.errors, 4, o);
    ASSERT_EQ(r.history.size(), 40u);
    for (size_t k = 1; k < r.history.size(); ++k)
      EXPECT_LE(r.history[k], r.history[k - 1] * (1 + 1e-9)) << "iteration " << k << " extrapolate " << extrapolate;
  }
}

TEST(ClosestFlat, ExtrapolationReachesALowerErrorInTheSameIterations) {
  const SyntheticAnimation s = noisy_tube(2e-3);
  const VertexTransformsResult t = estimate_vertex_transforms(s.animation);
  ClosestFlatOptions o;
  o.start_fraction = 0.5;
  o.relative_tolerance = 0;
  o.max_iterations = 15;
  o.extrapolate = false;
  const double plain = fit_closest_flat(s.animation, t.transforms, t.errors, 4, o).squared_error;
  o.extrapolate = true;
  const double fast = fit_closest_flat(s.animation, t.transforms, t.errors, 4, o).squared_error;
  EXPECT_LE(fast, plain);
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
