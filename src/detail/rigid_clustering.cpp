#include "rigid_clustering.h"

#include <hyperskin/refine.h>
#include <hyperskin/types.h>

#include <algorithm>
#include <limits>

#include "parallel.h"

namespace hyperskin::detail {

Eigen::Matrix<double, 3, 4> weighted_procrustes(double sw, const Eigen::Vector3d& sx, const Eigen::Vector3d& sy,
                                                const Eigen::Matrix3d& syx) {
  const Eigen::Vector3d xbar = sx / sw, ybar = sy / sw;
  const Eigen::Matrix3d rot = nearest_rotation(syx - sw * ybar * xbar.transpose());
  Eigen::Matrix<double, 3, 4> motion;
  motion.leftCols<3>() = rot;
  motion.col(3) = ybar - rot * xbar;
  return motion;
}

std::vector<int> trajectory_clusters(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int handles) {
  const int n = static_cast<int>(vbar.cols()), H = handles;
  std::vector<int> label(n, 0);
  auto distance = [&](int a, int b) {
    return (vbar.col(a) - vbar.col(b)).squaredNorm() + (poses.col(a) - poses.col(b)).squaredNorm();
  };
  std::vector<double> nearest(n, std::numeric_limits<double>::infinity());
  int seed = 0;
  for (int j = 0; j < H; ++j) {
    for (int i = 0; i < n; ++i) {
      const double dist = distance(i, seed);
      if (dist < nearest[i]) nearest[i] = dist, label[i] = j;
    }
    seed = static_cast<int>(std::max_element(nearest.begin(), nearest.end()) - nearest.begin());
  }
  // Lloyd iterations on the trajectories: centroids, then every vertex to the nearest centroid (10 were measured to
  // help the rigid start; 30 were no better).
  const int lloyd = 10;
  const int dim = 3 + static_cast<int>(poses.rows());
  for (int it = 0; it < lloyd; ++it) {
    Eigen::MatrixXd centroids = Eigen::MatrixXd::Zero(dim, H);
    Eigen::VectorXd counts = Eigen::VectorXd::Zero(H);
    for (int i = 0; i < n; ++i) {
      centroids.col(label[i]).head(3) += vbar.col(i).head<3>();
      centroids.col(label[i]).tail(dim - 3) += poses.col(i);
      counts(label[i]) += 1;
    }
    for (int j = 0; j < H; ++j)
      if (counts(j) > 0) centroids.col(j) /= counts(j);
    parallel_blocks(n, kVertexBlock, [&](int b, int e) {
      Eigen::VectorXd traj(dim);
      for (int i = b; i < e; ++i) {
        traj.head(3) = vbar.col(i).head<3>();
        traj.tail(dim - 3) = poses.col(i);
        double best = std::numeric_limits<double>::infinity();
        for (int j = 0; j < H; ++j) {
          if (counts(j) == 0) continue;
          const double dd = (centroids.col(j) - traj).squaredNorm();
          if (dd < best) best = dd, label[i] = j;
        }
      }
    });
  }
  return label;
}

void fit_cluster_motions(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, const std::vector<int>& label,
                         const Eigen::MatrixXd* fallback, Eigen::MatrixXd& transforms) {
  const int n = static_cast<int>(vbar.cols()), H = static_cast<int>(transforms.cols());
  const int P = static_cast<int>(poses.rows() / 3);
  std::vector<std::vector<int>> members(H);
  for (int i = 0; i < n; ++i) members[label[i]].push_back(i);
  parallel_blocks(H, 1, [&](int j, int) {
    const bool few = members[j].size() < 3;
    if (few && !fallback) return;
    for (int p = 0; p < P; ++p) {
      double sa = 0;
      Eigen::Vector3d sx = Eigen::Vector3d::Zero(), sy = Eigen::Vector3d::Zero();
      Eigen::Matrix3d syx = Eigen::Matrix3d::Zero();
      auto accumulate = [&](int i, double a) {
        const Eigen::Vector3d x = vbar.col(i).head<3>(), y = poses.block<3, 1>(3 * p, i);
        sa += a;
        sx += a * x;
        sy += a * y;
        syx += a * y * x.transpose();
      };
      if (few) {
        for (int i = 0; i < n; ++i) accumulate(i, (*fallback)(j, i) * (*fallback)(j, i));
      } else {
        for (int i : members[j]) accumulate(i, 1.0);
      }
      if (!(sa > 0)) continue;
      set_transform_at(transforms, p, j, weighted_procrustes(sa, sx, sy, syx));
    }
  });
}

int relabel_by_motion(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& transforms,
                      std::vector<int>& label) {
  const int n = static_cast<int>(vbar.cols()), H = static_cast<int>(transforms.cols());
  const int rows = static_cast<int>(poses.rows());
  int changed = 0;
  parallel_blocks(n, kVertexBlock, [&](int b, int e) {
    for (int i = b; i < e; ++i) {
      double best = std::numeric_limits<double>::infinity();
      int pick = label[i];
      for (int j = 0; j < H; ++j) {
        double err = 0;
        for (int r = 0; r < rows && err < best; ++r) {
          const double d = transforms.block<4, 1>(4 * r, j).dot(vbar.col(i)) - poses(r, i);
          err += d * d;
        }
        if (err < best) {
          best = err;
          pick = j;
        }
      }
      if (pick != label[i]) {
        label[i] = pick;
#pragma omp atomic
        ++changed;
      }
    }
  });
  return changed;
}

}  // namespace hyperskin::detail
