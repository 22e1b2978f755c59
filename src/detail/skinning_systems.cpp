#include "skinning_systems.h"

#include <Eigen/Dense>

#include "parallel.h"

namespace hyperskin::detail {

VertexSystems::VertexSystems(const Eigen::MatrixXd& transforms) : h_(static_cast<int>(transforms.cols())) {
  const int H = h_, rows = static_cast<int>(transforms.rows() / 4);  // 3P
  std::array<Eigen::MatrixXd, 4> wa;
  for (int a = 0; a < 4; ++a) {
    wa[a].resize(rows, H);
    for (int r = 0; r < rows; ++r) wa[a].row(r) = transforms.row(4 * r + a);
  }
  gram_.resize(H * H, 10);
  int t = 0;
  for (int a = 0; a < 4; ++a)
    for (int b = a; b < 4; ++b, ++t) {
      pairs_[t] = {a, b};
      const Eigen::MatrixXd g = wa[a].transpose() * wa[b];
      Eigen::Map<Eigen::MatrixXd>(gram_.col(t).data(), H, H) = a == b ? g : Eigen::MatrixXd(g + g.transpose());
    }
  gram_t_ = gram_.transpose();
  wcat_.resize(rows, 4 * H);
  for (int a = 0; a < 4; ++a) wcat_.middleCols(a * H, H) = wa[a];
}

void VertexSystems::compute(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int b, int e,
                            Eigen::MatrixXd& q_all, Eigen::MatrixXd& l_all) const {
  const int H = h_, count = e - b;
  // Per-thread buffers, kept from call to call: fresh allocations of this size would go to mmap and cost a page
  // fault per page every time.
  thread_local Eigen::MatrixXd projections, products;
  projections.resize(4 * H, count);
  products.resize(10, count);
  projections.noalias() = wcat_.transpose() * poses.middleCols(b, count);  // row a·H + j: T^(a)_jᵀ v'_i
  for (int i = 0; i < count; ++i)
    for (int k = 0; k < 10; ++k) products(k, i) = vbar(pairs_[k].first, b + i) * vbar(pairs_[k].second, b + i);
  q_all.resize(H * H, count);
  q_all.noalias() = gram_ * products;
  l_all.resize(H, count);
  for (int i = 0; i < count; ++i) {
    auto l = l_all.col(i);
    l = vbar(0, b + i) * projections.block(0, i, H, 1);
    for (int a = 1; a < 4; ++a) l += vbar(a, b + i) * projections.block(a * H, i, H, 1);
  }
}

void VertexSystems::lane_inputs(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int b, int e, int rows,
                                Eigen::MatrixXd& products, Eigen::MatrixXd& l_lanes) const {
  const int H = h_, count = e - b;
  thread_local Eigen::MatrixXd projections;  // kept from call to call (see compute)
  projections.resize(count, 4 * H);
  projections.noalias() = poses.middleCols(b, count).transpose() * wcat_;  // column a·H + j: T^(a)_jᵀ v'_i
  products.resize(rows, 10);
  for (int k = 0; k < 10; ++k)
    products.col(k).head(count) =
        (vbar.row(pairs_[k].first).segment(b, count).array() * vbar.row(pairs_[k].second).segment(b, count).array())
            .transpose();
  l_lanes.resize(rows, H);
  for (int j = 0; j < H; ++j) {
    auto l = l_lanes.col(j).head(count).array();
    l = vbar.row(0).segment(b, count).transpose().array() * projections.col(j).array();
    for (int a = 1; a < 4; ++a)
      l += vbar.row(a).segment(b, count).transpose().array() * projections.col(a * H + j).array();
  }
  for (int r = count; r < rows; ++r) products.row(r) = products.row(0), l_lanes.row(r) = l_lanes.row(0);
}

void VertexSystems::lane_matrices(const Eigen::MatrixXd& products, int first, double* q) const {
  // Q(r, c) = Σ_t products(·, t) gram(rc, t) on the lower triangle only (lane_cholesky reads no more), as plain loops
  // over the lanes: a general matrix product would repack gram for every group.
  double p[10][kLanes];
  for (int t = 0; t < 10; ++t)
    for (int l = 0; l < kLanes; ++l) p[t][l] = products(first + l, t);
  for (int c = 0; c < h_; ++c)
    for (int r = c; r < h_; ++r) {
      const double* g = gram_t_.col(c * h_ + r).data();
      double* out = q + static_cast<long>(c * h_ + r) * kLanes;
      for (int l = 0; l < kLanes; ++l) {
        double acc = 0;
        for (int t = 0; t < 10; ++t) acc += p[t][l] * g[t];
        out[l] = acc;
      }
    }
}

void VertexSystems::lane_affine_minimisers(const Eigen::MatrixXd& products, const Eigen::MatrixXd& l_lanes, int first,
                                           double* q, LaneRows& z, LaneValues& lambda, LaneValues& ridge) const {
  const int H = h_;
  lane_matrices(products, first, q);
  Eigen::Map<LaneRows> matrices(q, kLanes, H * H);
  ridge.setZero();
  for (int k = 0; k < H; ++k) ridge += matrices.col(k * H + k).array();
  ridge = 1e-12 * ridge / H + 1e-300;
  for (int k = 0; k < H; ++k) matrices.col(k * H + k).array() += ridge;
  thread_local LaneRows v;  // becomes Q⁻¹1 (kept from call to call)
  z = l_lanes.middleRows(first, kLanes);  // becomes Q⁻¹ℓ
  v.setOnes(kLanes, H);
  lane_cholesky(H, kLanes, q, ridge.data());
  lane_solve2(H, kLanes, q, z.data(), v.data());
  lambda = (z.rowwise().sum().array() - 1.0) / v.rowwise().sum().array();
  z -= lambda.matrix().asDiagonal() * v;
}

void VertexSystems::vertex_on(const Eigen::Vector4d& vbar_i, const Eigen::Ref<const Eigen::VectorXd>& pose_i,
                              const std::vector<int>& handles, Eigen::MatrixXd& q, Eigen::VectorXd& l) const {
  Eigen::Matrix<double, 10, 1> products;
  for (int t = 0; t < 10; ++t) products(t) = vbar_i(pairs_[t].first) * vbar_i(pairs_[t].second);
  for (size_t a = 0; a < handles.size(); ++a) {
    const int j = handles[a];
    for (size_t c = 0; c <= a; ++c) {
      const int k = handles[c];
      q(j, k) = q(k, j) = gram_t_.col(k * h_ + j).dot(products);
    }
    double value = 0;
    for (int c = 0; c < 4; ++c) value += vbar_i(c) * wcat_.col(c * h_ + j).dot(pose_i);
    l(j) = value;
  }
}

void VertexSystems::vertex_matrix(const Eigen::MatrixXd& products, int row, Eigen::MatrixXd& q) const {
  q.resize(h_, h_);
  Eigen::Map<Eigen::VectorXd>(q.data(), h_ * h_).noalias() = gram_ * products.row(row).transpose();
}

TransformSystem transform_system(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses,
                                 const Eigen::MatrixXd& coords, const Eigen::VectorXd& omega) {
  const int n = static_cast<int>(coords.cols()), H = static_cast<int>(coords.rows());
  const int rows = static_cast<int>(poses.rows()), m = 4 * H;
  struct Sums {
    Eigen::MatrixXd lhs, rhs;
    Sums& operator+=(const Sums& o) {
      lhs += o.lhs;
      rhs += o.rhs;
      return *this;
    }
  };
  // S = Σ ω_i k_i k_iᵀ and B = Σ ω_i k_i v'_iᵀ with k_i = v̄_i ⊗ c_i (4H): the normal equations of all 3P rows. S is
  // one symmetric rank update per block with the columns √ω_i k_i (lower triangle only). Measured on cat-poses H=25,
  // 100 Step-2 iterations on 2 threads: 0.60 s, against 0.66 s for S from its 10 distinct H by H blocks (a third of
  // the arithmetic, but ten small triangular products).
  const bool weighted = omega.size() > 0;
  Sums sums = parallel_block_sum<Sums>(
      n, kVertexBlock,
      [&] {
        return Sums{Eigen::MatrixXd::Zero(m, m), Eigen::MatrixXd::Zero(m, rows)};
      },
      [&](int b, int e, Sums& out) {
        thread_local Eigen::MatrixXd kw;  // kept across blocks (see VertexSystems::compute)
        thread_local Eigen::ArrayXd root;
        const int count = e - b;
        const auto c = coords.middleCols(b, count);
        kw.resize(m, count);
        if (weighted) root = omega.segment(b, count).array().sqrt();
        for (int a = 0; a < 4; ++a) {
          const auto va = vbar.row(a).segment(b, count).transpose().array();
          if (weighted)
            kw.middleRows(a * H, H) = c * (root * va).matrix().asDiagonal();
          else
            kw.middleRows(a * H, H) = c * va.matrix().asDiagonal();
        }
        out.lhs.selfadjointView<Eigen::Lower>().rankUpdate(kw);
        if (weighted)
          out.rhs.noalias() += kw * (poses.middleCols(b, count) * root.matrix().asDiagonal()).transpose();
        else
          out.rhs.noalias() += kw * poses.middleCols(b, count).transpose();
      });
  {
    Eigen::MatrixXd full = sums.lhs.selfadjointView<Eigen::Lower>();
    sums.lhs = std::move(full);
  }
  const double ridge = 1e-13 * sums.lhs.trace() / m + 1e-300;
  sums.lhs.diagonal().array() += ridge;
  return {std::move(sums.lhs), std::move(sums.rhs)};
}

Eigen::MatrixXd stacked_transforms(const Eigen::MatrixXd& transforms) {
  const int H = static_cast<int>(transforms.cols()), rows = static_cast<int>(transforms.rows() / 4);
  Eigen::MatrixXd x(4 * H, rows);
  for (int r = 0; r < rows; ++r)
    for (int a = 0; a < 4; ++a) x.block(a * H, r, H, 1) = transforms.row(4 * r + a).transpose();
  return x;
}

Eigen::MatrixXd unstacked_transforms(const Eigen::MatrixXd& x) {
  const int H = static_cast<int>(x.rows() / 4), rows = static_cast<int>(x.cols());
  Eigen::MatrixXd transforms(4 * rows, H);
  for (int r = 0; r < rows; ++r)
    for (int a = 0; a < 4; ++a) transforms.row(4 * r + a) = x.block(a * H, r, H, 1).transpose();
  return transforms;
}

Eigen::MatrixXd solve_transforms(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses,
                                 const Eigen::MatrixXd& coords, const Eigen::VectorXd& omega) {
  const TransformSystem system = transform_system(vbar, poses, coords, omega);
  return unstacked_transforms(system.lhs.llt().solve(system.rhs));
}

}  // namespace hyperskin::detail
