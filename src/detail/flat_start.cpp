#include "flat_start.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

#include "parallel.h"
#include "sampling.h"
#include "skinning_systems.h"

namespace hyperskin::detail {

Eigen::MatrixXd principal_directions(const Eigen::MatrixXd& data, int rank) {
  const int dim = static_cast<int>(data.rows()), n = static_cast<int>(data.cols());
  const int width = std::min({rank + 10, dim, n});
  std::mt19937 rng(12345);
  std::normal_distribution<double> gauss;
  Eigen::MatrixXd omega(n, width);
  for (int k = 0; k < omega.size(); ++k) omega.data()[k] = gauss(rng);
  // Y = data · omega, computed in fixed row blocks; then alternate Y ← data · (dataᵀ · Y) with re-orthonormalisation.
  auto times_data = [&](const Eigen::MatrixXd& x) {  // data (dim by n) · x (n by w)
    Eigen::MatrixXd y(dim, x.cols());
    parallel_blocks(dim, 64, [&](int b, int e) { y.middleRows(b, e - b).noalias() = data.middleRows(b, e - b) * x; });
    return y;
  };
  auto times_data_t = [&](const Eigen::MatrixXd& y) {  // dataᵀ (n by dim) · y (dim by w)
    Eigen::MatrixXd x(n, y.cols());
    parallel_blocks(n, kVertexBlock, [&](int b, int e) {
      x.middleRows(b, e - b).noalias() = data.middleCols(b, e - b).transpose() * y;
    });
    return x;
  };
  auto orthonormal = [](const Eigen::MatrixXd& y) {
    Eigen::HouseholderQR<Eigen::MatrixXd> qr(y);
    return Eigen::MatrixXd(qr.householderQ() * Eigen::MatrixXd::Identity(y.rows(), y.cols()));
  };
  Eigen::MatrixXd basis = orthonormal(times_data(omega));
  for (int it = 0; it < 4; ++it) basis = orthonormal(times_data(times_data_t(basis)));
  // Rayleigh–Ritz: the small matrix basisᵀ·data·dataᵀ·basis gives the directions within the basis.
  const Eigen::MatrixXd projected = times_data_t(basis);  // n by width
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(projected.transpose() * projected);
  const Eigen::MatrixXd rotated = basis * eig.eigenvectors().rowwise().reverse();  // largest first
  return rotated.leftCols(std::min(rank, width));
}

Eigen::MatrixXd pca_start(const Eigen::MatrixXd& transforms, const std::vector<int>& order, int count, int handles) {
  Eigen::MatrixXd kept(transforms.rows(), count);
  for (int k = 0; k < count; ++k) kept.col(k) = transforms.col(order[k]);
  const Eigen::VectorXd mean = kept.rowwise().mean();
  kept.colwise() -= mean;
  Eigen::MatrixXd flat = mean.replicate(1, handles);
  if (handles > 1) {
    const Eigen::MatrixXd dirs = principal_directions(kept, handles - 1);
    for (int j = 0; j < dirs.cols(); ++j) flat.col(j + 1) += dirs.col(j);
  }
  return flat;
}

/// Most handles for blend_coordinates.
constexpr int kMaxBlendHandles = 64;
/// For blend_coordinates' bone count: a direction of the trajectories whose squared singular value is below this
/// fraction of the largest one does not count (1e-6 in the singular values). Rounding to the 6 decimals of an OBJ
/// file lifts the directions that an exact rig's trajectories lack above the 1e-20 of rounding alone: 90 fits of
/// exact rigs of 5 kinds with 1 or 3 handles more than bones, positions rounded so, had 9 above E_RMS 1e-3 with 1e-20
/// here, none with 1e-12. The threshold is relative: a model rounded more coarsely than about 2e-5 of its
/// diagonal gets no count.
constexpr double kBoneSpanPower = 1e-12;
/// For the bone count: the factor by which the dimensions left out must lie below the smallest one counted.
constexpr double kBoneSpanGap = 1e6;
/// Most vertices whose equations blend_coordinates sums (a stratified sample beyond): enough to fix the 16H unknowns
/// many times over, and a bound on its cost (the sums cost N·(16H)²/2 and N·(3P)² multiply-adds).
constexpr int kMaxBlendVertices = kMaxTrajectoryVertices;

namespace {

/// The number of distinct rows of `m` (rows equal in every entry count once).
int distinct_rows(const Eigen::MatrixXd& m) {
  std::vector<int> order(m.rows());
  std::iota(order.begin(), order.end(), 0);
  auto less = [&](int a, int b) {
    for (Eigen::Index c = 0; c < m.cols(); ++c)
      if (m(a, c) != m(b, c)) return m(a, c) < m(b, c);
    return false;
  };
  std::sort(order.begin(), order.end(), less);
  int count = order.empty() ? 0 : 1;
  for (size_t k = 1; k < order.size(); ++k) count += less(order[k - 1], order[k]);
  return count;
}

}  // namespace

TrajectoryGram trajectory_gram(const Eigen::MatrixXd& poses, const std::vector<int>& vertices) {
  const int rows = static_cast<int>(poses.rows());
  const int count = vertices.empty() ? static_cast<int>(poses.cols()) : static_cast<int>(vertices.size());
  TrajectoryGram result;
  std::vector<int> sample = vertices;  // the columns summed; empty: 0 .. count − 1
  if (count > kMaxTrajectoryVertices) {
    const std::vector<int> picked = stratified_sample(count, kMaxTrajectoryVertices);
    sample.resize(picked.size());
    for (size_t k = 0; k < picked.size(); ++k) sample[k] = vertices.empty() ? picked[k] : vertices[picked[k]];
  }
  result.sampled = sample.empty() ? count : static_cast<int>(sample.size());
  // Symmetric rank updates (the lower triangle: half a product's arithmetic) over a fixed number of parts, summed in
  // order: the same result for any thread count, and a bounded number of 3P by 3P partial sums in memory.
  constexpr int kParts = 4;
  std::vector<Eigen::MatrixXd> parts(kParts);
#pragma omp parallel for schedule(static, 1)
  for (int part = 0; part < kParts; ++part) {
    const int b = static_cast<int>(static_cast<long long>(result.sampled) * part / kParts);
    const int e = static_cast<int>(static_cast<long long>(result.sampled) * (part + 1) / kParts);
    parts[part] = Eigen::MatrixXd::Zero(rows, rows);
    Eigen::MatrixXd block;
    for (int s = b; s < e; s += kVertexBlock) {
      const int t = std::min(e, s + kVertexBlock);
      if (sample.empty()) {
        parts[part].selfadjointView<Eigen::Lower>().rankUpdate(poses.middleCols(s, t - s));
        continue;
      }
      block.resize(rows, t - s);
      for (int k = s; k < t; ++k) block.col(k - s) = poses.col(sample[k]);
      parts[part].selfadjointView<Eigen::Lower>().rankUpdate(block);
    }
  }
  for (int part = 1; part < kParts; ++part) parts[0] += parts[part];
  result.matrix = parts[0].selfadjointView<Eigen::Lower>();
  result.values = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(result.matrix, Eigen::EigenvaluesOnly).eigenvalues();
  return result;
}

void add_eigenvectors(TrajectoryGram& gram) {
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(gram.matrix);
  gram.values = eig.eigenvalues();
  gram.vectors = eig.eigenvectors();
}

BlendCoordinates blend_coordinates(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int handles,
                                   bool homogeneous_row, const TrajectoryGram* shared) {
  BlendCoordinates result;
  const int n = static_cast<int>(poses.cols()), pose_rows = static_cast<int>(poses.rows()), H = handles, r = 4 * H;
  const int rows = pose_rows + (homogeneous_row ? 1 : 0);  // of the trajectories as used
  // X has 16H unknowns, each vertex gives 3 equations, and H solutions must remain: N ≥ 5H. (The eigensolve below is
  // of a 16H by 16H matrix: 0.08 s at H = 40, 1.3 s at H = 100; beyond kMaxBlendHandles it would cost more than the
  // trial is worth.) With 4H > rows the trajectories cannot tell the 4H columns apart: only the bone count is of use.
  if (H < 2 || H > kMaxBlendHandles || n < 5 * H) return result;
  const int width = std::min(r, rows);
  std::vector<int> sample;
  if (n > kMaxBlendVertices) sample = stratified_sample(n, kMaxBlendVertices);
  const int m_all = sample.empty() ? n : static_cast<int>(sample.size());
  auto vertex = [&](int k) { return sample.empty() ? k : sample[k]; };
  Eigen::MatrixXd sampled_poses;
  if (!sample.empty()) {
    sampled_poses.resize(pose_rows, m_all);
    for (int k = 0; k < m_all; ++k) sampled_poses.col(k) = poses.col(vertex(k));
  }
  const Eigen::MatrixXd& summed = sample.empty() ? poses : sampled_poses;
  // U: the trajectories' top r left singular vectors (all of them where there are fewer rows); c_i = Uᵀ v'_i. From the
  // eigenvectors of their rows' Gram matrix up to 1024 rows (at most 0.3 s); by randomized subspace iteration beyond,
  // which loses the smallest of the 4H directions sooner (on 216 exact tubes of 20 poses, before the whitening below:
  // 7 fits above E_RMS 1e-3 against 3). The homogeneous row (1 for every vertex) is one more row and column of the
  // Gram matrix, and its part of c_i is U's last row.
  Eigen::MatrixXd span;
  if (shared && !homogeneous_row) {
    span = shared->vectors.size() > 0
               ? Eigen::MatrixXd(shared->vectors.rightCols(width))
               : Eigen::MatrixXd(
                     Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(shared->matrix).eigenvectors().rightCols(width));
  } else if (rows <= 1024) {
    Eigen::MatrixXd gram(rows, rows);
    gram.topLeftCorner(pose_rows, pose_rows).noalias() = summed * summed.transpose();
    if (homogeneous_row) {
      gram.col(pose_rows).head(pose_rows) = summed.rowwise().sum();
      gram.row(pose_rows).head(pose_rows) = gram.col(pose_rows).head(pose_rows).transpose();
      gram(pose_rows, pose_rows) = m_all;
    }
    span = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(gram).eigenvectors().rightCols(width);
  } else if (homogeneous_row) {
    Eigen::MatrixXd with_row(rows, m_all);
    with_row << summed, Eigen::RowVectorXd::Ones(m_all);
    span = principal_directions(with_row, width);
  } else {
    span = principal_directions(summed, width);
  }
  Eigen::MatrixXd c = span.topRows(pose_rows).transpose() * poses;  // width by N
  if (homogeneous_row) c.colwise() += span.row(pose_rows).transpose();
  const Eigen::VectorXd power = c.rowwise().squaredNorm();  // the squared singular values
  {
    // Rank k < 4H: an exact rig with these trajectories has at least ⌈k/4⌉ bones. Reported where that is fewer than
    // H, where the rows tell that many bones' columns apart, and where identical rows (identical poses) do not
    // explain the missing dimensions. (Near repeats of poses, as horse-gallop's second half, leave no clear gap
    // below; the caller also drops a start that is not nearly exact.)
    const double top = power.maxCoeff();
    const int rank = static_cast<int>((power.array() > kBoneSpanPower * top).count());
    const int bones = (rank + 3) / 4;
    // And only across a clear gap: the dimensions left out at least kBoneSpanGap below the smallest one counted.
    double counted = top, left = 0;  // the smallest power counted, the largest left out
    for (int q = 0; q < width; ++q) {
      if (power(q) > kBoneSpanPower * top)
        counted = std::min(counted, power(q));
      else
        left = std::max(left, power(q));
    }
    result.rank_deficient = rank < width && left * kBoneSpanGap <= counted;
    if (result.rank_deficient && rank >= 8 && bones < H && 4 * bones <= rows &&
        rank < distinct_rows(summed) + (homogeneous_row ? 1 : 0))
      result.fewer_bones = bones;
  }
  // The trajectories must span all r dimensions: identical poses, or fewer distinct bones than H, leave some at
  // rounding level, and the eigenvectors below would mix them in.
  if (r > rows || !(power.minCoeff() > 1e-20 * power.maxCoeff())) return result;
  // The normal matrix of X c_i ∥ v̄_i over vec(X) (X 4 by r, column-major): Σ_i c_i c_iᵀ ⊗ (I − v̂_i v̂_iᵀ)
  // = (C Cᵀ) ⊗ I − K Kᵀ, with K's column i = c_i ⊗ v̂_i (built a block of vertices at a time), over the sample.
  const Eigen::RowVectorXd lengths = vbar.colwise().norm();
  Eigen::MatrixXd cc = Eigen::MatrixXd::Zero(r, r);
  Eigen::MatrixXd normal = Eigen::MatrixXd::Zero(4 * r, 4 * r);
  constexpr int kBlock = 512;
  Eigen::MatrixXd k(4 * r, kBlock), cb(r, kBlock);
  for (int b = 0; b < m_all; b += kBlock) {
    const int m = std::min(kBlock, m_all - b);
    for (int t = 0; t < m; ++t) {
      const int i = vertex(b + t);
      const Eigen::Vector4d v = vbar.col(i) / lengths(i);
      cb.col(t) = c.col(i);
      for (int q = 0; q < r; ++q) k.col(t).segment<4>(4 * q) = c(q, i) * v;
    }
    cc.selfadjointView<Eigen::Lower>().rankUpdate(cb.leftCols(m));
    normal.selfadjointView<Eigen::Lower>().rankUpdate(k.leftCols(m), -1.0);
  }
  for (int q = 0; q < r; ++q)
    for (int p = q; p < r; ++p) normal.block<4, 4>(4 * p, 4 * q).diagonal().array() += cc(p, q);
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> blocks(normal.selfadjointView<Eigen::Lower>());
  // u_iq = v̂_iᵀ X_q c_i / |v̄_i|, X_q from the q-th smallest eigenvector.
  Eigen::MatrixXd u(H, n);
  for (int q = 0; q < H; ++q) {
    const Eigen::Map<const Eigen::MatrixXd> x(blocks.eigenvectors().col(q).data(), 4, r);
    const Eigen::MatrixXd y = x * c;  // 4 by N
    u.row(q) = (vbar.array() * y.array()).colwise().sum() / lengths.array().square();
  }
  // ℓ with ℓᵀu_i ≈ 1 (the weights sum to 1); then η_i = ℓ⊥ᵀu_i, u_i's coordinates within that hyperplane (an
  // invertible map there), centred and whitened: the eigenvectors' arbitrary scale would otherwise set the flat's,
  // and with it the conditioning of the global step (its ridge) and of Step 3 (the short tube's --rigid fit of seed
  // 102: 1.5e-5 → 9.4e-6 with GCC, 1.01e-3 → at most 2.9e-5 in the clang ASan build). Then z_i = (1 − Σ η_i, η_i).
  // Vertices whose η do not span H − 1 dimensions give no start.
  const Eigen::VectorXd ell = (u * u.transpose()).ldlt().solve(u * Eigen::VectorXd::Ones(n));
  if (!ell.allFinite() || ell.norm() == 0) return result;
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(ell);
  const Eigen::MatrixXd basis = qr.householderQ();  // H by H orthogonal, first column ∥ ℓ
  Eigen::MatrixXd eta = basis.rightCols(H - 1).transpose() * u;
  eta.colwise() -= eta.rowwise().mean();
  const Eigen::MatrixXd covariance = eta * eta.transpose() / n;
  const Eigen::LLT<Eigen::MatrixXd> spread(covariance);
  const double reference = u.squaredNorm() / n;  // ≥ 1 / |ℓ|², since ℓᵀu_i ≈ 1
  if (spread.info() != Eigen::Success ||
      !(spread.matrixL().toDenseMatrix().diagonal().array().square() > 1e-12 * reference).all())
    return result;
  Eigen::MatrixXd coords(H, n);
  coords.bottomRows(H - 1) = spread.matrixL().solve(eta);
  coords.row(0) = Eigen::RowVectorXd::Ones(n) - coords.bottomRows(H - 1).colwise().sum();
  if (coords.allFinite()) result.coords = std::move(coords);
  return result;
}

}  // namespace hyperskin::detail
