// quantize.h: weights that still sum to one, error feedback that beats plain rounding, transforms within half a step.
#include <gtest/gtest.h>
#include <hyperskin/metrics.h>
#include <hyperskin/quantize.h>
#include <hyperskin/synthetic.h>

#include "test_util.h"

namespace hyperskin {
namespace {

SyntheticAnimation tube(double cutoff) {
  SyntheticOptions o;
  o.handles = 5;
  o.poses = 6;
  o.rings = 16;
  o.segments = 8;
  o.weight_cutoff = cutoff;
  return make_synthetic_animation(o);
}

TEST(Quantize, WeightsStaySumsOfOneAndWithinAStep) {
  const SyntheticAnimation s = tube(0.0);
  for (const int bits : {1, 4, 8, 12, 20}) {
    const QuantizedWeights q = quantize_weights(s.truth.weights, bits);
    const Eigen::MatrixXd w = q.decoded();
    const double step = 1.0 / ((1 << bits) - 1);
    EXPECT_LT((w.rowwise().sum().array() - 1).abs().maxCoeff(), 1e-12) << bits;
    EXPECT_GE(w.minCoeff(), 0.0) << bits;
    // Largest remainders move a weight by less than one step.
    EXPECT_LT((w - s.truth.weights).cwiseAbs().maxCoeff(), step * (1 + 1e-9)) << bits;
  }
}

TEST(Quantize, ErrorFeedbackBeatsPlainRoundingAndKeepsZeros) {
  // Dense weights (5 per vertex), where feedback has room to work, and sparse ones (2 to 4), which must keep zeros.
  for (const double cutoff : {0.0, 0.02}) {
    const SyntheticAnimation s = tube(cutoff);
    const Animation& a = s.animation;
    for (const int bits : {4, 6, 8}) {
      Rig plain = s.truth, feedback = s.truth;
      plain.weights = quantize_weights(s.truth.weights, bits).decoded();
      feedback.weights = quantize_weights(s.truth.weights, bits, a.rest, s.truth.transforms).decoded();
      const double e_plain = compare_to_rig(a.rest, a.poses, plain).e_rms;
      const double e_feedback = compare_to_rig(a.rest, a.poses, feedback).e_rms;
      // Each vertex keeps the better of the two in its own metric, so feedback is never worse; with dense weights it
      // is better (on this tube by little: its transforms are well conditioned; on fitted rigs by a third).
      if (cutoff == 0.0) {
        EXPECT_LT(e_feedback, e_plain) << bits << " bits";
      } else {
        EXPECT_LE(e_feedback, e_plain) << bits << " bits";
      }
      EXPECT_LT((feedback.weights.rowwise().sum().array() - 1).abs().maxCoeff(), 1e-12);
      for (Eigen::Index i = 0; i < a.rest.rows(); ++i)
        for (Eigen::Index j = 0; j < s.truth.weights.cols(); ++j)
          if (s.truth.weights(i, j) == 0) {
            ASSERT_EQ(feedback.weights(i, j), 0.0) << i << ", " << j;
          }
    }
  }
}

TEST(Quantize, TransformsWithinHalfAStep) {
  const SyntheticAnimation s = tube(0.0);
  const Eigen::MatrixXd& t = s.truth.transforms;
  for (const int bits : {2, 8, 16, 24}) {
    const QuantizedTransforms q = quantize_transforms(t, bits);
    const Eigen::MatrixXd d = q.decoded();
    for (int j = 0; j < t.cols(); ++j)
      for (int r = 0; r < 12; ++r)
        for (int p = 0; p < t.rows() / 12; ++p) {
          const double step = q.step[12 * j + r];
          ASSERT_LE(std::abs(d(12 * p + r, j) - t(12 * p + r, j)), 0.5 * step + 1e-6 * (std::abs(t(12 * p + r, j)) + 1))
              << bits << " bits";
        }
  }
}

TEST(Quantize, BitsOutOfRangeAreErrors) {
  const SyntheticAnimation s = tube(0.0);
  test::expect_error([&] { quantize_weights(s.truth.weights, 0); }, ErrorCode::InvalidArgument, {"bits"});
  test::expect_error([&] { quantize_weights(s.truth.weights, 21); }, ErrorCode::InvalidArgument, {"bits"});
  test::expect_error([&] { quantize_transforms(s.truth.transforms, 25); }, ErrorCode::InvalidArgument, {"bits"});
}

}  // namespace
}  // namespace hyperskin
