// The rigid refinement's clustering (src/detail/rigid_clustering): k-means rounds with rigid motions, whose
// relabelling skips the vertices that Elkan's bounds settle.
#include <gtest/gtest.h>
#include <hyperskin/synthetic.h>
#include <hyperskin/types.h>

#include <Eigen/Dense>
#include <vector>

#include "detail/rigid_clustering.h"

using namespace hyperskin;
using namespace hyperskin::detail;

namespace {

/// |M_j v̄_i − v'_i| for every handle j: the direct sum, pose coordinate by pose coordinate.
Eigen::VectorXd distances(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& transforms,
                          int i) {
  const int H = static_cast<int>(transforms.cols()), rows = static_cast<int>(poses.rows());
  Eigen::VectorXd d(H);
  for (int j = 0; j < H; ++j) {
    double sum = 0;
    for (int r = 0; r < rows; ++r) {
      const double e = transforms.block<4, 1>(4 * r, j).dot(vbar.col(i)) - poses(r, i);
      sum += e * e;
    }
    d(j) = std::sqrt(sum);
  }
  return d;
}

}  // namespace

TEST(RigidClustering, BoundedRelabellingGivesTheSameLabelsAndSkipsSettledVertices) {
  // A noisy tube of 6 bones with dense weights, clustered into 8: every round, relabelled with the bounds and without,
  // from the same motions. The labels must agree, the bounds must hold for the true distances, and once the clusters
  // settle most vertices must be skipped.
  SyntheticOptions so;
  so.handles = 6;
  so.poses = 20;
  so.rings = 60;
  so.segments = 16;
  so.affine = 0.0;
  so.noise = 2e-3;
  so.seed = 11;
  const Animation a = make_synthetic_animation(so).animation;
  const int n = a.num_vertices(), P = a.num_poses(), H = 8;
  Eigen::MatrixXd vbar(4, n);
  vbar.topRows(3) = a.rest.transpose();
  vbar.row(3).setOnes();
  std::vector<int> label = trajectory_clusters(vbar, a.poses, H);
  Eigen::MatrixXd transforms = Eigen::MatrixXd::Zero(12 * P, H);
  fit_cluster_motions(vbar, a.poses, label, nullptr, transforms);
  MotionBounds bounds;
  int fewest = n, rounds = 0;
  for (; rounds < 30; ++rounds) {
    std::vector<int> plain = label;
    const int changed_plain = relabel_by_motion(vbar, a.poses, transforms, plain);
    const int changed = relabel_by_motion(vbar, a.poses, transforms, label, &bounds);
    ASSERT_EQ(label, plain) << "round " << rounds;
    EXPECT_EQ(changed, changed_plain);
    if (rounds == 0) {
      EXPECT_EQ(bounds.computed, n);
    }
    fewest = std::min(fewest, bounds.computed);
    for (int i = 0; i < n; ++i) {
      const Eigen::VectorXd d = distances(vbar, a.poses, transforms, i);
      ASSERT_LE(d(label[i]), bounds.upper[i] * (1 + 1e-12)) << "vertex " << i << ", round " << rounds;
      for (int j = 0; j < H; ++j) {
        if (j == label[i]) continue;
        ASSERT_GE(d(j), bounds.lower[static_cast<size_t>(i) * H + j] * (1 - 1e-12)) << i << ", " << j;
      }
    }
    if (changed == 0) break;
    fit_cluster_motions(vbar, a.poses, label, nullptr, transforms);
  }
  EXPECT_GE(rounds, 3);  // the clusters took some rounds to settle
  EXPECT_LT(fewest, n / 2);
}
