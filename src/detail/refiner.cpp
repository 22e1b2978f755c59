#include "refiner.h"

#include <hyperskin/metrics.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numeric>

#include "parallel.h"
#include "rigid_clustering.h"
#include "simplex_qp.h"
#include "skinning_kernel.h"
#include "skinning_systems.h"

namespace hyperskin::detail {

Refiner::Refiner(const Animation& animation, const Rig& start, const RefineOptions& options)
    : poses_(animation.poses),
      n_(animation.num_vertices()),
      P_(animation.num_poses()),
      H_(start.num_handles()),
      options_(options),
      transforms_(start.transforms),
      coords_(start.weights.transpose()) {
  const Eigen::MatrixXd& rest = start.rest_or(animation.rest);
  vbar_.resize(4, n_);
  vbar_.topRows(3) = rest.transpose();
  vbar_.row(3).setOnes();
  diagonal_ = bounding_box_diagonal(animation.rest);
  // λ = 1: a unit weight jump across one edge costs an E_RMS of 1 at one vertex, 3P · (diag/2000)².
  smooth_ = options.smoothness * 3.0 * P_ * diagonal_ * diagonal_ / 4e6;
  if (smooth_ > 0) {
    graph_ = mesh_graph(n_, animation.faces);
    colours_ = colour_classes(graph_, n_);
  } else {
    colours_.assign(1, std::vector<int>(n_));
    std::iota(colours_[0].begin(), colours_[0].end(), 0);
  }
}

double Refiner::squared_error() const {
  return parallel_block_sum<double>(
      n_, kVertexBlock, [] { return 0.0; },
      [&](int b, int e, double& out) {
        const Eigen::MatrixXd skinned = skin_block(transforms_, coords_.middleCols(b, e - b),
                                                   [&](Eigen::Index k) { return vbar_.col(b + k).head<3>(); });
        for (int i = b; i < e; ++i)
          for (int r = 0; r < 3 * P_; ++r) {
            const double d = skinned(r, i - b) - poses_(r, i);
            out += d * d;
          }
      });
}

double Refiner::smoothness_term() const {
  if (smooth_ == 0) return 0;
  double sum = 0;
  for (int i = 0; i < n_; ++i)
    for (int k = graph_.offsets[i]; k < graph_.offsets[i + 1]; ++k)
      if (graph_.neighbors[k] > i) sum += (coords_.col(i) - coords_.col(graph_.neighbors[k])).squaredNorm();
  return smooth_ * sum;
}

double Refiner::e_rms() const { return e_rms_from_squared_error(squared_error(), n_, P_, diagonal_); }

void Refiner::affine_transforms() { transforms_ = solve_transforms(vbar_, poses_, coords_, {}); }

void Refiner::project_to_rotations() {
  for (int j = 0; j < H_; ++j)
    for (int p = 0; p < P_; ++p)
      set_transform_at(transforms_, p, j, nearest_rotation(transform_at(transforms_, p, j).leftCols<3>()));
}

void Refiner::rigid_start(int rounds, bool from_weights) {
  std::vector<int> label(n_);
  if (from_weights) {
    for (int i = 0; i < n_; ++i) {
      Eigen::Index j;
      coords_.col(i).maxCoeff(&j);
      label[i] = static_cast<int>(j);
    }
  } else {
    label = trajectory_clusters(vbar_, poses_, H_);
  }
  fit_cluster_motions(vbar_, poses_, label, from_weights ? &coords_ : nullptr, transforms_);
  // Then rounds of k-means with rigid motions: every vertex joins the handle whose motion explains its trajectory
  // best, and every handle's motion is re-fitted to its vertices.
  for (int round = 0; round < rounds; ++round) {
    if (relabel_by_motion(vbar_, poses_, transforms_, label) == 0) break;
    fit_cluster_motions(vbar_, poses_, label, nullptr, transforms_);
  }
  // A handle that no cluster fitted still has Step 3's affine transform (or none): make it a rotation too, so that
  // the rig is rigid whatever weights it gets later.
  project_to_rotations();
  // Hard weights: each vertex fully on its handle (the weight step that follows spreads them).
  coords_.setZero();
  for (int i = 0; i < n_; ++i) coords_(label[i], i) = 1.0;
}

void Refiner::rigid_transforms() {
  // Every handle's vertices and their weights, contiguous, and its moments M_j = Σ_i w_i² v̄_i v̄_iᵀ (4 by 4); all
  // shared by the poses.
  std::vector<std::vector<int>> users(H_);
  std::vector<std::vector<double>> user_weights(H_);
  std::vector<Eigen::Matrix4d> moments(H_, Eigen::Matrix4d::Zero());
  for (int i = 0; i < n_; ++i)
    for (int j = 0; j < H_; ++j)
      if (coords_(j, i) > 0) {
        const double w = coords_(j, i);
        users[j].push_back(i);
        user_weights[j].push_back(w);
        moments[j].noalias() += (w * w) * vbar_.col(i) * vbar_.col(i).transpose();
      }
  parallel_blocks(P_, 1, [&](int p, int) {
    // target: pose p's positions, rec: its current reconstruction (both 3 by N, contiguous).
    const Eigen::Matrix3Xd target = poses_.middleRows(3 * p, 3);
    Eigen::Matrix3Xd rec = Eigen::Matrix3Xd::Zero(3, n_);
    // Adds w_i · t v̄_i to rec for every vertex of handle j.
    auto add = [&](int j, const Eigen::Matrix<double, 3, 4>& t) {
      for (size_t u = 0; u < users[j].size(); ++u) {
        const int i = users[j][u];
        rec.col(i).noalias() += user_weights[j][u] * (t * vbar_.col(i));
      }
    };
    for (int j = 0; j < H_; ++j) add(j, transform_at(transforms_, p, j));
    for (int j = 0; j < H_; ++j) {
      if (users[j].empty()) continue;
      const Eigen::Matrix<double, 3, 4> old = transform_at(transforms_, p, j);
      // Handle j should explain r_i = v'_i − rec_i + w_i T_j v̄_i, weighted by w_i = W(i,j):
      // min Σ w_i² |R x_i + t − r_i / w_i|². Its sums Σ w_i r_i v̄_iᵀ = S + T_j M_j, with S = Σ w_i (v'_i − rec_i)
      // v̄_iᵀ, and Σ w_i² v̄_i v̄_iᵀ = M_j.
      Eigen::Matrix<double, 3, 4> sums = Eigen::Matrix<double, 3, 4>::Zero();
      for (size_t u = 0; u < users[j].size(); ++u) {
        const int i = users[j][u];
        sums.noalias() += (user_weights[j][u] * (target.col(i) - rec.col(i))) * vbar_.col(i).transpose();
      }
      sums.noalias() += old * moments[j];
      const Eigen::Matrix4d& m = moments[j];
      const Eigen::Matrix<double, 3, 4> next =
          weighted_procrustes(m(3, 3), m.block<3, 1>(0, 3), sums.col(3), sums.leftCols<3>());
      add(j, next - old);
      set_transform_at(transforms_, p, j, next);
    }
  });
}

void Refiner::weights() {
  const VertexSystems systems(transforms_);
  const int K = options_.max_influences;
  for (const std::vector<int>& members : colours_) {
    const int count = static_cast<int>(members.size());
    const bool contiguous = count == n_;
    parallel_blocks(count, kVertexBlock, [&](int b, int e) {
      thread_local Eigen::MatrixXd q_all, l_all, vbar_g, poses_g;
      if (contiguous) {
        systems.compute(vbar_, poses_, b, e, q_all, l_all);
      } else {
        vbar_g.resize(4, e - b);
        poses_g.resize(poses_.rows(), e - b);
        for (int k = b; k < e; ++k) {
          vbar_g.col(k - b) = vbar_.col(members[k]);
          poses_g.col(k - b) = poses_.col(members[k]);
        }
        systems.compute(vbar_g, poses_g, 0, e - b, q_all, l_all);
      }
      Eigen::MatrixXd q(H_, H_);
      Eigen::VectorXd l(H_), w(H_);
      std::vector<int> all(H_);
      std::iota(all.begin(), all.end(), 0);
      for (int k = b; k < e; ++k) {
        const int i = members[k];
        q = Eigen::Map<const Eigen::MatrixXd>(q_all.col(k - b).data(), H_, H_);
        l = l_all.col(k - b);
        if (smooth_ > 0) {
          q.diagonal().array() += smooth_ * graph_.degree(i);
          for (int t = graph_.offsets[i]; t < graph_.offsets[i + 1]; ++t) l += smooth_ * coords_.col(graph_.neighbors[t]);
        }
        w = coords_.col(i);
        solve_vertex_weights(q, l, K, all, w);
        coords_.col(i) = w;
      }
    });
  }
}

void Refiner::rest_positions() {
  parallel_blocks(n_, kVertexBlock, [&](int b, int e) {
    const Eigen::MatrixXd blended = transforms_ * coords_.middleCols(b, e - b);  // 12P by block
    for (int i = b; i < e; ++i) {
      Eigen::Matrix3d g = Eigen::Matrix3d::Zero();
      Eigen::Vector3d h = Eigen::Vector3d::Zero();
      for (int p = 0; p < P_; ++p) {
        const Eigen::Matrix<double, 3, 4> t = transform_at(blended, p, i - b);
        const Eigen::Matrix3d lin = t.leftCols<3>();
        g += lin.transpose() * lin;
        h += lin.transpose() * (poses_.block<3, 1>(3 * p, i) - t.col(3));
      }
      // A tiny pull towards the current position keeps a vertex whose blended transforms are singular in place.
      const double mu = 1e-10 * g.trace() + 1e-300;
      const Eigen::Vector3d x0 = vbar_.col(i).head<3>();
      g.diagonal().array() += mu;
      const Eigen::Vector3d x = g.ldlt().solve(h + mu * x0);
      if (x.allFinite()) vbar_.col(i).head<3>() = x;
    }
  });
}

void Refiner::extrapolate_from(const Refiner& before, double step) {
  transforms_ = before.transforms_ + step * (transforms_ - before.transforms_);
  if (options_.rigid) project_to_rotations();
  parallel_blocks(n_, kVertexBlock, [&](int b, int e) {
    Eigen::VectorXd x(H_);
    for (int i = b; i < e; ++i) {
      for (int j = 0; j < H_; ++j)
        x(j) = coords_(j, i) > 0 ? std::max(0.0, before.coords_(j, i) + step * (coords_(j, i) - before.coords_(j, i)))
                                 : 0.0;
      const double total = x.sum();
      if (total > 0 && std::isfinite(total)) coords_.col(i) = x / total;
    }
  });
  if (options_.solve_rest) vbar_ = before.vbar_ + step * (vbar_ - before.vbar_);
}

Rig Refiner::rig(bool with_rest) const {
  Rig r;
  r.weights = coords_.transpose();
  r.transforms = transforms_;
  if (with_rest) r.rest = vbar_.topRows(3).transpose();
  return r;
}

}  // namespace hyperskin::detail
