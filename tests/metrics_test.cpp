// Tests of metrics.h and skinning.h.
#include <gtest/gtest.h>
#include <hyperskin/metrics.h>
#include <hyperskin/skinning.h>
#include <hyperskin/synthetic.h>

using namespace hyperskin;

TEST(Metrics, ERmsFollowsTheDefinition) {
  // Two vertices, one pose; rest diagonal |(3,4,0)| = 5. One coordinate off by 0.1.
  Eigen::MatrixXd rest(2, 3);
  rest << 0, 0, 0, 3, 4, 0;
  Eigen::MatrixXd poses(3, 2), recon(3, 2);
  poses << 0, 3, 0, 4, 0, 0;
  recon = poses;
  recon(0, 1) += 0.1;
  const Metrics m = compare_animations(rest, poses, recon);
  EXPECT_NEAR(m.e_rms, 1000.0 * std::sqrt(0.01 / 6.0) / 2.5, 1e-12);
  EXPECT_NEAR(m.max_distance, 0.1 / 5.0, 1e-15);
  EXPECT_NEAR(m.mean_distance, 0.05 / 5.0, 1e-15);
  // KG: spread around the pose centroid (1.5, 2, 0): 2 · (1.5² + 2²) = 12.5.
  EXPECT_NEAR(m.kg_error, 100.0 * std::sqrt(0.01 / 12.5), 1e-12);
}

TEST(Metrics, ZeroForAPerfectReconstruction) {
  const SyntheticAnimation s = make_synthetic_animation({});
  const Metrics m = compare_animations(s.animation.rest, s.animation.poses, skin(s.animation.rest, s.truth));
  EXPECT_LT(m.e_rms, 1e-9);
}

TEST(Metrics, WeightStatsAndBpvf) {
  Eigen::MatrixXd w(2, 3);
  w << 1, 0, 0, 0.5, 0.25, 0.25;
  const WeightStats s = weight_stats(w);
  EXPECT_EQ(s.max_nonzeros, 3);
  EXPECT_DOUBLE_EQ(s.mean_nonzeros, 2.0);
  EXPECT_DOUBLE_EQ(s.min, 0.0);
  EXPECT_DOUBLE_EQ(bits_per_vertex_frame(8431, 48, 30), 32.0 * 12 * 30 / 8431 + 32.0 * 30 / 48);
}

TEST(Skinning, BlendsTransformsByWeight) {
  Eigen::MatrixXd rest(1, 3);
  rest << 1, 2, 3;
  Rig rig;
  rig.weights.resize(1, 2);
  rig.weights << 0.25, 0.75;
  rig.transforms = Eigen::MatrixXd::Zero(12, 2);
  for (int k = 0; k < 3; ++k) rig.transforms(4 * k + k, 0) = 1.0;  // identity
  for (int k = 0; k < 3; ++k) rig.transforms(4 * k + 3, 1) = 4.0;  // collapse everything to (4,4,4)
  const Eigen::MatrixXd out = skin(rest, rig);
  EXPECT_NEAR(out(0, 0), 0.25 * 1 + 0.75 * 4, 1e-15);
  EXPECT_NEAR(out(2, 0), 0.25 * 3 + 0.75 * 4, 1e-15);
  EXPECT_THROW(skin(Eigen::MatrixXd::Zero(2, 3), rig), Error);
}
