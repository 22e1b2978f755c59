#include "flat_solver.h"

#include <algorithm>
#include <cmath>

#include "lane_cholesky.h"
#include "parallel.h"

namespace hyperskin::detail {

FlatSolver::FlatSolver(const Animation& animation, int handles)
    : poses_(animation.poses), n_(animation.num_vertices()), h_(handles) {
  vbar_.resize(4, n_);
  vbar_.topRows(3) = animation.rest.transpose();
  vbar_.row(3).setOnes();
  target_norms_ = poses_.colwise().squaredNorm().transpose();
}

FlatSolver::State FlatSolver::evaluate(const Eigen::MatrixXd& flat, bool weighted) const {
  State s;
  s.flat = flat;
  s.coords.resize(h_, n_);
  s.errors.resize(n_);
  s.omega.setOnes(n_);
  s.weighted = weighted;
  local_step(flat, weighted, s.coords, s.errors, s.omega);
  s.error = s.errors.sum();
  s.objective = s.omega.dot(s.errors) / std::max(s.omega.sum(), 1e-300);
  return s;
}

Eigen::MatrixXd FlatSolver::global_step(const State& s) const {
  return solve_transforms(vbar_, poses_, s.coords, s.weighted ? s.omega : Eigen::VectorXd());
}

TransformSystem FlatSolver::system(const State& s) const {
  return transform_system(vbar_, poses_, s.coords, s.weighted ? s.omega : Eigen::VectorXd());
}

void FlatSolver::normalize(Eigen::MatrixXd& flat) {
  if (flat.cols() < 2) return;
  const Eigen::VectorXd centroid = flat.rowwise().mean();
  for (int j = 0; j < flat.cols(); ++j) {
    const double len = (flat.col(j) - centroid).norm();
    if (len > 0) flat.col(j) = centroid + (flat.col(j) - centroid) / len;
  }
}

void FlatSolver::local_step(const Eigen::MatrixXd& flat, bool weighted, Eigen::MatrixXd& coords,
                            Eigen::VectorXd& errors, Eigen::VectorXd& omega) const {
  const int H = h_;
  const VertexSystems systems(flat);
  parallel_blocks(n_, kVertexBlock, [&](int b, int e) {
    // Per-thread buffers, kept from block to block; vertex index innermost (see lane_cholesky.h).
    thread_local Eigen::MatrixXd products, l;
    const int count = e - b, rows = (count + kLanes - 1) / kLanes * kLanes;  // padded to whole groups of lanes
    systems.lane_inputs(vbar_, poses_, b, e, rows, products, l);
    // One group of kLanes vertices at a time, each group's systems contiguous (see lane_cholesky.h).
    Eigen::Matrix<double, kLanes, Eigen::Dynamic> q(kLanes, H * H), u(kLanes, H), probe;
    VertexSystems::LaneValues ridge, lambda;
    for (int g = 0; g < rows; g += kLanes) {
      // min zᵀQz − 2ℓᵀz s.t. 1ᵀz = 1 (u becomes z, one row per vertex).
      systems.lane_affine_minimisers(products, l, g, q.data(), u, lambda, ridge);
      const int n = std::min(kLanes, count - g);  // real (not padding) lanes
      if (weighted) {
        // ω_i = λ_min(Q_i) by power iteration on Q_i⁻¹ (a weight needs no more precision, and a full eigenvalue
        // solve per vertex would cost more than the rest of the iteration). A fixed start vector, not orthogonal
        // to anything special.
        probe.resize(kLanes, H);
        for (int k = 0; k < H; ++k) probe.col(k).setConstant(1.0 + 0.5 * std::sin(1.7 * k + 0.3));
        for (int it = 0; it <= 8; ++it) {
          probe.array().colwise() /= probe.rowwise().norm().array();
          lane_solve2(H, kLanes, q.data(), probe.data(), probe.data());
        }
        omega.segment(b + g, n) = (probe.rowwise().norm().array().inverse() - ridge).cwiseMax(0.0).head(n).matrix();
      }
      coords.middleCols(b + g, n) = u.topRows(n).transpose();
      // f = zᵀQz − 2ℓᵀz + |v'|², where (Q + εI) z = ℓ − λ1 and 1ᵀz = 1 give zᵀQz = ℓᵀz − λ − ε|z|².
      const Eigen::Array<double, kLanes, 1> f = -(l.middleRows(g, kLanes).array() * u.array()).rowwise().sum() -
                                                lambda - ridge * u.rowwise().squaredNorm().array();
      errors.segment(b + g, n) = (target_norms_.segment(b + g, n).array() + f.head(n)).cwiseMax(0.0).matrix();
    }
  });
}

}  // namespace hyperskin::detail
