#include "flat_solver.h"

#include <algorithm>
#include <cmath>

#include "lane_cholesky.h"
#include "parallel.h"

namespace hyperskin::detail {

namespace {

/// Every handle's 4 by R block of transform columns (Rig layout: row 4r + a, a < 4, of column j) times m (R by R').
Eigen::MatrixXd times_rows(const Eigen::MatrixXd& flat, const Eigen::MatrixXd& m) {
  const int H = static_cast<int>(flat.cols()), rows = static_cast<int>(flat.rows() / 4);
  const int out_rows = static_cast<int>(m.cols());
  Eigen::MatrixXd out(4 * out_rows, H);
  for (int j = 0; j < H; ++j)
    Eigen::Map<Eigen::MatrixXd>(out.col(j).data(), 4, out_rows).noalias() =
        Eigen::Map<const Eigen::MatrixXd>(flat.col(j).data(), 4, rows) * m;
  return out;
}

}  // namespace

FlatSolver::FlatSolver(const Animation& animation, int handles) : FlatSolver(animation, handles, Eigen::MatrixXd()) {}

FlatSolver::FlatSolver(const Animation& animation, int handles, const Eigen::MatrixXd& basis)
    : poses_(animation.poses), basis_(basis), n_(animation.num_vertices()), h_(handles) {
  vbar_.resize(4, n_);
  vbar_.topRows(3) = animation.rest.transpose();
  vbar_.row(3).setOnes();
  target_norms_ = poses_.colwise().squaredNorm().transpose();
  if (reduced()) {
    reduced_poses_.resize(basis_.cols(), n_);
    parallel_blocks(n_, kVertexBlock, [&](int b, int e) {
      reduced_poses_.middleCols(b, e - b).noalias() = basis_.transpose() * poses_.middleCols(b, e - b);
    });
  }
}

double FlatSolver::left_out_energy() const {
  return reduced() ? target_norms_.sum() - reduced_poses_.squaredNorm() : 0.0;
}

Eigen::MatrixXd FlatSolver::to_rows(const Eigen::MatrixXd& flat) const {
  return reduced() ? times_rows(flat, basis_) : flat;
}

Eigen::MatrixXd FlatSolver::to_poses(const Eigen::MatrixXd& flat) const {
  return reduced() ? times_rows(flat, basis_.transpose()) : flat;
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
  return solve_transforms(vbar_, rows(), s.coords, s.weighted ? s.omega : Eigen::VectorXd());
}

TransformSystem FlatSolver::system(const State& s) const {
  return transform_system(vbar_, rows(), s.coords, s.weighted ? s.omega : Eigen::VectorXd());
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
    const int count = e - b, padded = (count + kLanes - 1) / kLanes * kLanes;  // to whole groups of lanes
    systems.lane_inputs(vbar_, rows(), b, e, padded, products, l);
    // One group of kLanes vertices at a time, each group's systems contiguous (see lane_cholesky.h).
    Eigen::Matrix<double, kLanes, Eigen::Dynamic> q(kLanes, H * H), u(kLanes, H), probe;
    VertexSystems::LaneValues ridge, lambda;
    for (int g = 0; g < padded; g += kLanes) {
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
