#include "rigid_clustering.h"

#include <hyperskin/refine.h>
#include <hyperskin/types.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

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
    parallel_blocks(n, kVertexBlock, [&](int b, int e) {
      for (int i = b; i < e; ++i) {
        const double dist = distance(i, seed);
        if (dist < nearest[i]) nearest[i] = dist, label[i] = j;
      }
    });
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
    // The sums of every pose at once: [Σ a y xᵀ | Σ a y] = Y A [X 1] over the vertices used (Y: their deformed
    // positions, 3P by m; A their weights), one matrix product instead of a loop per pose.
    std::vector<int> used;
    Eigen::VectorXd a;
    if (few) {
      for (int i = 0; i < n; ++i)
        if ((*fallback)(j, i) != 0) used.push_back(i);
      a.resize(static_cast<int>(used.size()));
      for (size_t k = 0; k < used.size(); ++k) a(k) = (*fallback)(j, used[k]) * (*fallback)(j, used[k]);
    } else {
      used = members[j];
      a.setOnes(static_cast<int>(used.size()));
    }
    const int m = static_cast<int>(used.size());
    const double sa = a.sum();
    if (!(sa > 0)) return;
    Eigen::MatrixXd y(poses.rows(), m), xa(m, 4);
    for (int k = 0; k < m; ++k) {
      y.col(k) = poses.col(used[k]);
      xa.row(k) << a(k) * vbar.col(used[k]).head<3>().transpose(), a(k);
    }
    const Eigen::Vector3d sx = xa.leftCols<3>().colwise().sum().transpose();
    const Eigen::MatrixXd sums = y * xa;  // 3P by 4: pose p's Σ a y xᵀ and Σ a y in rows 3p..3p+2
    for (int p = 0; p < P; ++p)
      set_transform_at(transforms, p, j,
                       weighted_procrustes(sa, sx, sums.block<3, 1>(3 * p, 3), sums.block<3, 3>(3 * p, 0)));
  });
}

void rigid_kmeans(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int rounds, const Eigen::MatrixXd* fallback,
                  std::vector<int>& label, Eigen::MatrixXd& transforms) {
  fit_cluster_motions(vbar, poses, label, fallback, transforms);
  // After the first rounds few vertices change cluster (pcow H=18: 250, 143, 89, ... 4, 0 of 2904), and the bounds
  // spare most of the others their distances.
  MotionBounds bounds;
  for (int round = 0; round < rounds; ++round) {
    if (relabel_by_motion(vbar, poses, transforms, label, &bounds) == 0) break;
    fit_cluster_motions(vbar, poses, label, nullptr, transforms);
  }
}

int relabel_by_motion(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& transforms,
                      std::vector<int>& label, MotionBounds* bounds) {
  const int n = static_cast<int>(vbar.cols()), H = static_cast<int>(transforms.cols());
  const int rows = static_cast<int>(poses.rows());
  // Handle j's error at vertex i, |M_j v̄_i − v'_i|² with M_j its 3P by 4 transforms, is v̄_iᵀ G_j v̄_i − 2 v̄_iᵀ M_jᵀ v'_i
  // + |v'_i|² with G_j = M_jᵀ M_j: one matrix product (M_jᵀ v'_i for all handles and vertices of a block) instead of
  // 3P by 4 multiply-adds per vertex and handle. That expansion loses digits to cancellation, so the handles within a
  // rounding margin of the smallest are compared again by the direct sum (the same pick as computing them all so).
  Eigen::MatrixXd stacked(rows, 4 * H);  // column 4j + a: row a of every pose's 3 by 4 of handle j
  std::vector<Eigen::Matrix4d> gram(H);
  for (int j = 0; j < H; ++j) {
    const Eigen::Map<const Eigen::Matrix<double, 4, Eigen::Dynamic>> t(transforms.col(j).data(), 4, rows);
    stacked.middleCols(4 * j, 4) = t.transpose();
    gram[j] = t * t.transpose();
  }
  // The vertices to compute: all, or those whose bounds, moved by the motions' changes, no longer separate their
  // handle from the others. Handle j's motion change D_j (3P by 4) moves vertex i's distance by at most |D_j v̄_i|
  // (the triangle inequality), which is √(v̄_iᵀ D_jᵀD_j v̄_i): a 4 by 4 quadratic form per handle.
  const bool bounded = bounds && bounds->transforms.rows() == transforms.rows() &&
                       bounds->transforms.cols() == H && static_cast<int>(bounds->upper.size()) == n;
  std::vector<int> todo;
  if (bounded) {
    std::vector<Eigen::Matrix4d> moved(H);  // D_jᵀD_j
    for (int j = 0; j < H; ++j) {
      const Eigen::VectorXd d = transforms.col(j) - bounds->transforms.col(j);
      const Eigen::Map<const Eigen::Matrix<double, 4, Eigen::Dynamic>> dj(d.data(), 4, rows);
      moved[j] = dj * dj.transpose();
    }
    std::vector<char> compute(n, 0);
    parallel_blocks(n, kVertexBlock, [&](int b, int e) {
      for (int i = b; i < e; ++i) {
        const Eigen::Vector4d v = vbar.col(i);
        double* lower = bounds->lower.data() + static_cast<size_t>(i) * H;
        // (a hair more than each change, for its rounding)
        auto change = [&](int j) { return std::sqrt(std::max(v.dot(moved[j] * v), 0.0)) * (1 + 1e-9) + 1e-300; };
        const double upper = bounds->upper[i] += change(label[i]);
        bool settled = true;
        for (int j = 0; j < H; ++j) {
          if (j == label[i]) continue;
          lower[j] -= change(j);
          settled = settled && upper < lower[j];
        }
        compute[i] = !settled;
      }
    });
    for (int i = 0; i < n; ++i)
      if (compute[i]) todo.push_back(i);
  } else {
    todo.resize(n);
    std::iota(todo.begin(), todo.end(), 0);
    if (bounds) bounds->upper.assign(n, 0.0), bounds->lower.assign(static_cast<size_t>(n) * H, 0.0);
  }
  const int count = static_cast<int>(todo.size());
  const bool all = count == n;
  int changed = 0;
  parallel_blocks(count, kVertexBlock, [&](int b, int e) {
    thread_local Eigen::MatrixXd projections, gathered;  // 4H by block: M_jᵀ v'_i; the block's poses
    thread_local std::vector<int> close;
    thread_local Eigen::VectorXd estimate;
    if (all) {
      projections.noalias() = stacked.transpose() * poses.middleCols(b, e - b);
    } else {
      gathered.resize(rows, e - b);
      for (int k = b; k < e; ++k) gathered.col(k - b) = poses.col(todo[k]);
      projections.noalias() = stacked.transpose() * gathered;
    }
    for (int k = b; k < e; ++k) {
      const int i = todo[k];
      const Eigen::Vector4d v = vbar.col(i);
      const double target = poses.col(i).squaredNorm();
      estimate.resize(H);
      for (int j = 0; j < H; ++j)
        estimate(j) = v.dot(gram[j] * v) - 2 * v.dot(projections.block<4, 1>(4 * j, k - b)) + target;
      const double margin = 1e-9 * (target + estimate.cwiseAbs().maxCoeff()) + 1e-300;
      const double smallest = estimate.minCoeff();
      close.clear();
      for (int j = 0; j < H; ++j)
        if (estimate(j) <= smallest + margin) close.push_back(j);
      int pick = label[i];
      if (close.size() == 1) {
        pick = close[0];
      } else {
        double best = std::numeric_limits<double>::infinity();
        for (int j : close) {
          double err = 0;
          for (int r = 0; r < rows && err < best; ++r) {
            const double d = transforms.block<4, 1>(4 * r, j).dot(v) - poses(r, i);
            err += d * d;
          }
          if (err < best) best = err, pick = j;
        }
      }
      if (bounds) {  // each estimate is within the margin of the true squared distance
        bounds->upper[i] = std::sqrt(std::max(estimate(pick) + margin, 0.0));
        double* lower = bounds->lower.data() + static_cast<size_t>(i) * H;
        for (int j = 0; j < H; ++j) lower[j] = std::sqrt(std::max(estimate(j) - margin, 0.0));
      }
      if (pick != label[i]) {
        label[i] = pick;
#pragma omp atomic
        ++changed;
      }
    }
  });
  if (bounds) {
    bounds->transforms = transforms;
    bounds->computed = count;
  }
  return changed;
}

}  // namespace hyperskin::detail
