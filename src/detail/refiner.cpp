#include "refiner.h"

#include <hyperskin/metrics.h>
#include <hyperskin/skinning.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>

#include "parallel.h"
#include "rigid_clustering.h"
#include "simplex_qp.h"
#include "skinning_kernel.h"
#include "skinning_systems.h"

namespace hyperskin::detail {

/// A fit whose RMS distance per coordinate is below this fraction of the bounding-box diagonal (E_RMS 2e-6) is exact
/// (Refiner::exact): an OBJ file's 6 decimals and a float's 7 digits are coarser. Without it the relative stop tests
/// kept rigid refinements of exact rigs running all their passes at E_RMS 1e-8.
constexpr double kExactDistance = 1e-9;

/// The smallest squared error, as a fraction of Σ|v'_i|², that Refiner::weights reports from its quadratic forms
/// (each vertex's wᵀQw − 2ℓᵀw + |v'_i|² keeps about 16 − 8 digits of it there); below, squared_error() skins.
constexpr double kKnownErrorFloor = 1e-8;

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
  target_norms_ = poses_.colwise().squaredNorm().transpose();
  exact_objective_ = 3.0 * n_ * P_ * std::pow(kExactDistance * diagonal_, 2);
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
  if (known_error_ >= 0) return known_error_;
  // A block of mostly non-zero weights is skinned by the shared kernel (one matrix product); a sparse one vertex by
  // vertex over its non-zero weights only: with K influences that is K/H of the dense work. There the transforms are
  // 3P by 4H (column a·H + j: row a of handle j's 3 by 4 in every pose), so that a vertex costs 4K contiguous
  // multiply-adds over 3P rows (the 4 by 3P layout of a handle's column made them 3P dot products of length 4).
  const Eigen::MatrixXd columns = stacked_transforms(transforms_).transpose();
  return parallel_block_sum<double>(
      n_, kVertexBlock, [] { return 0.0; },
      [&](int b, int e, double& out) {
        const int rows = 3 * P_;
        const auto block = coords_.middleCols(b, e - b);
        if (3 * (block.array() != 0).count() > block.size()) {
          const Eigen::MatrixXd skinned =
              skin_block(transforms_, block, [&](Eigen::Index k) { return vbar_.col(b + k).head<3>(); });
          out += (skinned - poses_.middleCols(b, e - b)).squaredNorm();
          return;
        }
        thread_local Eigen::VectorXd skinned;  // kept from block to block
        skinned.resize(rows);
        for (int i = b; i < e; ++i) {
          skinned = -poses_.col(i);
          for (int j = 0; j < H_; ++j) {
            const double w = coords_(j, i);
            if (w == 0) continue;
            for (int a = 0; a < 4; ++a) skinned.noalias() += (w * vbar_(a, i)) * columns.col(a * H_ + j);
          }
          out += skinned.squaredNorm();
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

void Refiner::affine_transforms() {
  known_error_ = -1;
  std::vector<int> free, locked;
  for (int j = 0; j < H_; ++j) (j < static_cast<int>(locked_.size()) && locked_[j] ? locked : free).push_back(j);
  if (locked.empty()) {
    transforms_ = solve_transforms(vbar_, poses_, coords_, {});
    return;
  }
  if (free.empty()) return;
  // The free handles' least squares for what the locked ones leave of the poses.
  Rig kept;
  kept.weights = coords_(locked, Eigen::all).transpose();
  kept.transforms = transforms_(Eigen::all, locked);
  const Eigen::MatrixXd left = poses_ - skin(vbar_.topRows(3).transpose(), kept);
  transforms_(Eigen::all, free) = solve_transforms(vbar_, left, coords_(free, Eigen::all), {});
}

void Refiner::project_to_rotations() {
  known_error_ = -1;
  for (int j = 0; j < H_; ++j)
    for (int p = 0; p < P_ && !(j < static_cast<int>(locked_.size()) && locked_[j]); ++p)
      set_transform_at(transforms_, p, j, nearest_rotation(transform_at(transforms_, p, j).leftCols<3>()));
}

void Refiner::rotations_in_span(int iterations) {
  known_error_ = -1;
  // The linear parts as columns, lin(9p + 3c + r, j) = L_pj(r, c); a point of the span has affine coordinates a
  // (Σ a = 1) and linear parts L_p(a) = Σ_j a_j L_pj. Its distance to the rigid motions is f(a) = Σ_p |L_p(a) − R_p|²
  // with R_p the nearest rotation, i.e. Σ_p |S_p − I|² with L_p = R_p S_p the polar decomposition. Gauss–Newton on
  // that: with the R_p of the current a held, S_p ≈ sym(R_pᵀ L_p(a)), linear in a, so each step is the least squares
  // of sym(R_pᵀ L_p(a)) = I (6 equations per pose) with 1ᵀa = 1, damped (Levenberg–Marquardt) towards the current a
  // and kept only where f falls. It converges to the rigid point near the start in a few steps where alternating
  // projections (the least squares of L_p(a) = R_p, then new R_p) crawl: on a 6-bone tube with dense weights, 50
  // rounds of those left E_RMS 0.0068 at the start of the refinement and 1000 rounds 1.3e-5.
  Eigen::MatrixXd lin(9 * P_, H_);
  for (int j = 0; j < H_; ++j)
    for (int p = 0; p < P_; ++p) lin.block<9, 1>(9 * p, j) = transform_at(transforms_, p, j).leftCols<3>().reshaped();
  const double scale = lin.squaredNorm() / H_ + 1e-300;  // for the damping
  auto rotations = [&](const Eigen::VectorXd& a) {  // the nearest rotations of the linear parts at a, stacked as lin
    const Eigen::VectorXd linear = lin * a;
    Eigen::VectorXd rot(9 * P_);
    for (int p = 0; p < P_; ++p)
      rot.segment<9>(9 * p) = nearest_rotation(linear.segment<9>(9 * p).reshaped(3, 3)).reshaped();
    return rot;
  };
  Eigen::MatrixXd result = transforms_;
  parallel_blocks(H_, 1, [&](int j, int) {
    if (j < static_cast<int>(locked_.size()) && locked_[j]) return;
    Eigen::VectorXd a = Eigen::VectorXd::Unit(H_, j), rot = rotations(a);
    double f = (lin * a - rot).squaredNorm(), damping = 1e-6;
    // Rounding level of f (|L − R|² over 9P entries of size ~1): below it no step is an improvement.
    const double floor = 1e-28 * P_ * (1.0 + scale);
    Eigen::MatrixXd design(6 * P_, H_), kkt(H_ + 1, H_ + 1);
    Eigen::VectorXd target(6 * P_), rhs(H_ + 1);
    for (int p = 0; p < P_; ++p) target.segment<6>(6 * p) << 1, 1, 1, 0, 0, 0;  // sym(R_pᵀ L_p) = I
    bool settled = H_ < 2;  // a single handle's span is the handle itself
    for (int it = 0; it < iterations && !settled && f > floor; ++it) {
      // sym(R_pᵀ L_pj) per handle, as 6 numbers (off-diagonals times √2, so that the sum of squares is |·|²).
      for (int p = 0; p < P_; ++p) {
        const Eigen::Matrix3d r = rot.segment<9>(9 * p).reshaped(3, 3);
        for (int k = 0; k < H_; ++k) {
          const Eigen::Matrix3d m = r.transpose() * lin.block<9, 1>(9 * p, k).reshaped(3, 3);
          design.block<6, 1>(6 * p, k) << m(0, 0), m(1, 1), m(2, 2), std::sqrt(0.5) * (m(0, 1) + m(1, 0)),
              std::sqrt(0.5) * (m(0, 2) + m(2, 0)), std::sqrt(0.5) * (m(1, 2) + m(2, 1));
        }
      }
      const Eigen::MatrixXd gram = design.transpose() * design;
      const Eigen::VectorXd moment = design.transpose() * target;
      bool improved = false;
      for (int attempt = 0; attempt < 8 && !improved; ++attempt) {
        // min |design·a − target|² + μ|a − a_now|² subject to 1ᵀa = 1, by its KKT system.
        const double mu = damping * scale;
        kkt.setZero();
        kkt.topLeftCorner(H_, H_) = gram;
        kkt.topLeftCorner(H_, H_).diagonal().array() += mu;
        kkt.block(0, H_, H_, 1).setOnes();
        kkt.block(H_, 0, 1, H_).setOnes();
        rhs.head(H_) = moment + mu * a;
        rhs(H_) = 1.0;
        const Eigen::VectorXd next = kkt.partialPivLu().solve(rhs).head(H_);
        const Eigen::VectorXd next_rot = next.allFinite() ? rotations(next) : rot;
        const double next_f = next.allFinite() ? (lin * next - next_rot).squaredNorm() : f;
        if (next_f < f) {
          improved = true;
          const double change = (next - a).cwiseAbs().maxCoeff();
          settled = change < 1e-12 || f - next_f <= 1e-15 * f;
          a = next, rot = next_rot, f = next_f;
          damping = std::max(damping / 10, 1e-12);
        } else {
          damping *= 10;
        }
      }
      if (!improved) break;
    }
    result.col(j) = transforms_ * a;
    for (int p = 0; p < P_; ++p) {
      Eigen::Matrix<double, 3, 4> t = transform_at(result, p, j);
      t.leftCols<3>() = rot.segment<9>(9 * p).reshaped(3, 3);
      set_transform_at(result, p, j, t);
    }
  });
  transforms_ = std::move(result);
}

void Refiner::rigid_start(int rounds, bool from_weights, const RigidClusters* given) {
  known_error_ = -1;
  std::vector<int> label(n_);
  if (given && !from_weights) {  // that k-means' outcome (a handle no cluster fitted has its caller's transforms)
    label = given->labels;
    transforms_ = given->motions;
  } else {
    if (from_weights) {
      for (int i = 0; i < n_; ++i) {
        Eigen::Index j;
        coords_.col(i).maxCoeff(&j);
        label[i] = static_cast<int>(j);
      }
    } else {
      label = trajectory_clusters(vbar_, poses_, H_);
    }
    // The clusters' rigid motions, then rounds of k-means with rigid motions: every vertex joins the handle whose
    // motion explains its trajectory best, and every handle's motion is re-fitted to its vertices.
    rigid_kmeans(vbar_, poses_, rounds, from_weights ? &coords_ : nullptr, label, transforms_);
  }
  // A handle that no cluster fitted still has Step 3's affine transform (or none): make it a rotation too, so that
  // the rig is rigid whatever weights it gets later.
  project_to_rotations();
  // Hard weights: each vertex fully on its handle (the weight step that follows spreads them).
  coords_.setZero();
  for (int i = 0; i < n_; ++i) coords_(label[i], i) = 1.0;
}

PairSums pair_sums(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& coords) {
  const int n = static_cast<int>(coords.cols()), H = static_cast<int>(coords.rows());
  const int rows = static_cast<int>(poses.rows());
  // Each vertex's support (its non-zero weights), as lists.
  std::vector<int> offsets(n + 1, 0), handle;
  std::vector<double> weight;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < H; ++j)
      if (coords(j, i) > 0) handle.push_back(j), weight.push_back(coords(j, i));
    offsets[i + 1] = static_cast<int>(handle.size());
  }
  PairSums out;
  out.users.resize(H);
  for (int i = 0; i < n; ++i)
    for (int s = offsets[i]; s < offsets[i + 1]; ++s) out.users[handle[s]].push_back(i);
  out.neighbours.resize(H);
  out.moments.resize(H);
  out.targets.resize(H);
  if (4 * handle.size() > static_cast<size_t>(n) * H) {
    // Dense weights (on average more than H/4 per vertex: the passes that place the handles before a limit K): the
    // sums as two matrix products over blocks of vertices, with the 10 distinct products m_t = v̄_ia v̄_ib (a ≤ b) of
    // each vertex: C_kj(a, b) = Σ_i W(i,k) · W(i,j) m_t(i) and B_j(:, a) = Σ_i v'_i · W(i,j) v̄_ia. The sums per
    // vertex pair cost |support|² 4 by 4 updates each, which at 21 of 30 handles (horse-gallop's placement passes)
    // took longer than these products of all pairs.
    struct Sums {
      Eigen::MatrixXd c, b;  // H by 10H: column t·H + j, row k; 3P by 4H: column a·H + j
      Sums& operator+=(const Sums& o) {
        c += o.c;
        b += o.b;
        return *this;
      }
    };
    const Sums sums = parallel_block_sum<Sums>(
        n, kVertexBlock,
        [&] {
          return Sums{Eigen::MatrixXd::Zero(H, 10 * H), Eigen::MatrixXd::Zero(rows, 4 * H)};
        },
        [&](int b, int e, Sums& sum) {
          thread_local Eigen::MatrixXd wm, wv;  // kept from block to block
          const int count = e - b;
          wm.resize(count, 10 * H);
          wv.resize(count, 4 * H);
          const auto w = coords.middleCols(b, count).transpose();  // count by H
          for (int a = 0, t = 0; a < 4; ++a) {
            const auto va = vbar.row(a).segment(b, count).transpose().array();
            wv.middleCols(a * H, H) = w.array().colwise() * va;
            for (int c = a; c < 4; ++c, ++t)
              wm.middleCols(t * H, H) = w.array().colwise() * (va * vbar.row(c).segment(b, count).transpose().array());
          }
          sum.c.noalias() += coords.middleCols(b, count) * wm;
          sum.b.noalias() += poses.middleCols(b, count) * wv;
        });
    std::array<std::array<int, 4>, 4> pair{};  // pair[a][c] = t
    for (int a = 0, t = 0; a < 4; ++a)
      for (int c = a; c < 4; ++c, ++t) pair[a][c] = pair[c][a] = t;
    for (int j = 0; j < H; ++j) {
      out.targets[j].resize(rows, 4);
      for (int a = 0; a < 4; ++a) out.targets[j].col(a) = sums.b.col(a * H + j);
      for (int k = 0; k < H; ++k) {
        if (!(sums.c(k, 9 * H + j) > 0)) continue;  // m_9 = 1: Σ_i W(i,k) W(i,j) > 0 iff they share a vertex
        Eigen::Matrix4d m;
        for (int a = 0; a < 4; ++a)
          for (int c = 0; c < 4; ++c) m(a, c) = sums.c(k, pair[a][c] * H + j);
        out.neighbours[j].push_back(k);
        out.moments[j].push_back(m);
      }
    }
    return out;
  }
  parallel_blocks(H, 1, [&](int j, int) {
    std::vector<Eigen::Matrix4d> row(H, Eigen::Matrix4d::Zero());
    std::vector<char> shared(H, 0);
    const std::vector<int>& users = out.users[j];
    const int count = static_cast<int>(users.size());
    out.targets[j].setZero(rows, 4);
    // B_j = Σ_i v'_i x_iᵀ (x_i = W(i,j) v̄_i) as matrix products over chunks of users (gathered: x_iᵀ and v'_i).
    const int chunk = std::min(count, 256);
    Eigen::MatrixXd scaled(chunk, 4), targets_in(rows, chunk);
    for (int begin = 0; begin < count; begin += chunk) {
      const int size = std::min(chunk, count - begin);
      for (int u = 0; u < size; ++u) {
        const int i = users[begin + u];
        const Eigen::Vector4d v = vbar.col(i);
        const Eigen::Vector4d x = coords(j, i) * v;
        const Eigen::Matrix4d xv = x * v.transpose();
        for (int s = offsets[i]; s < offsets[i + 1]; ++s) {
          row[handle[s]].noalias() += weight[s] * xv;
          shared[handle[s]] = 1;
        }
        scaled.row(u) = x.transpose();
        targets_in.col(u) = poses.col(i);
      }
      out.targets[j].noalias() += targets_in.leftCols(size) * scaled.topRows(size);
    }
    for (int k = 0; k < H; ++k)
      if (shared[k]) out.neighbours[j].push_back(k), out.moments[j].push_back(row[k]);
  });
  return out;
}

void Refiner::rigid_transforms() {
  known_error_ = -1;
  // Handle j's Procrustes problem needs, per pose, S_j = Σ_i (v'_i − rec_i) x_iᵀ with x_i = W(i,j) v̄_i and rec_i the
  // current reconstruction. Expanding rec_i = Σ_k W(i,k) T_k v̄_i gives S_j = B_j − Σ_k T_k C_kj, with
  //   B_j = Σ_i v'_i x_iᵀ (3 by 4, per pose)  and  C_kj = Σ_i W(i,k) W(i,j) v̄_i v̄_iᵀ (4 by 4, the same for all poses),
  // so a pose's handle-by-handle sweep costs O(pairs of handles that share a vertex), not O(N): both are summed once.
  const PairSums pairs = pair_sums(vbar_, poses_, coords_);
  const std::vector<std::vector<int>>& users = pairs.users;
  const std::vector<std::vector<int>>& neighbours = pairs.neighbours;
  const std::vector<std::vector<Eigen::Matrix4d>>& moments = pairs.moments;
  const std::vector<Eigen::MatrixXd>& targets = pairs.targets;
  parallel_blocks(P_, 1, [&](int p, int) {
    for (int j = 0; j < H_; ++j) {
      if (users[j].empty() || (j < static_cast<int>(locked_.size()) && locked_[j])) continue;
      // sums = S_j + T_j C_jj = B_j − Σ_{k ≠ j} T_k C_kj: handle j explains r_i = v'_i − rec_i + W(i,j) T_j v̄_i,
      // min Σ W(i,j)² |R v̄_i + t − r_i / W(i,j)|², whose sums are Σ W(i,j) r_i v̄_iᵀ = sums and C_jj.
      Eigen::Matrix<double, 3, 4> sums = targets[j].middleRows<3>(3 * p);
      const Eigen::Matrix4d* own = nullptr;
      for (size_t t = 0; t < neighbours[j].size(); ++t) {
        const int k = neighbours[j][t];
        if (k == j)
          own = &moments[j][t];
        else
          sums.noalias() -= transform_at(transforms_, p, k) * moments[j][t];
      }
      const Eigen::Matrix4d& m = *own;
      set_transform_at(transforms_, p, j,
                       weighted_procrustes(m(3, 3), m.block<3, 1>(0, 3), sums.col(3), sums.leftCols<3>()));
    }
  });
}

void Refiner::weights(bool keep_supports) {
  known_error_ = -1;
  const VertexSystems systems(transforms_);
  // Each vertex's squared error comes with its weights: wᵀQw − 2ℓᵀw + |v'_i|² (without smoothness, whose terms are
  // in Q and ℓ), so that the objective after this step costs no pass over the animation (it was 19 % of a
  // horse-gallop `--rigid -K 4` run's limited passes).
  const bool track = smooth_ == 0;
  Eigen::VectorXd errors(track ? n_ : 0);
  const int K = options_.max_influences;
  const bool limited = K > 0 && K < H_;
  keep_supports = keep_supports && limited;
  // With a limit, every vertex's unconstrained solution is kept as the next pass's start for it (see
  // solve_vertex_weights); the limited weights are a poor one.
  if (limited && dense_.cols() != n_) dense_ = coords_;
  if (!limited) dense_.resize(0, 0);
  // Without a limit or smoothness, a block whose vertices mostly have dense weights (every handle > 0, as Step 3's
  // barycentric coordinates) goes sixteen vertices at a time (lane_cholesky.h), as Step 2's local step: each vertex's
  // minimiser over the affine hull (Σw = 1). Where it has no negative weight it is the simplex QP's optimum (no bound
  // is active, so the KKT conditions hold); only the other vertices go on to the active-set solver. Measured on the
  // bench's 200000 × 100 × 40 tube, where every vertex had taken one 40 by 40 factorisation in the active set: the
  // weight step 1.15 → 0.45 s. Sparse weights (a rigid refinement's) would mostly go on anyway: those blocks skip it.
  const bool lanes_apply = !limited && smooth_ == 0;
  std::vector<int> all(H_);
  std::iota(all.begin(), all.end(), 0);
  auto lane_block = [&](int b, int e) {
    thread_local Eigen::MatrixXd products, l;  // kept from block to block
    const int count = e - b, rows = (count + kLanes - 1) / kLanes * kLanes;
    systems.lane_inputs(vbar_, poses_, b, e, rows, products, l);
    VertexSystems::LaneRows q(kLanes, H_ * H_), z(kLanes, H_);
    VertexSystems::LaneValues lambda, ridge;
    Eigen::MatrixXd qi;
    Eigen::VectorXd li, w, none;
    for (int g = 0; g < rows; g += kLanes) {
      systems.lane_affine_minimisers(products, l, g, q.data(), z, lambda, ridge);
      for (int k = 0; k < std::min(kLanes, count - g); ++k) {
        const int i = b + g + k;
        // (Checked to sum to 1 as well: with a singular Q the solve can lose the constraint to rounding, as in
        // Refine.WeightsStayOnTheSimplexWhenEveryPoseCollapsesToAPoint under clang; the active set handles those.)
        if (z.row(k).allFinite() && z.row(k).minCoeff() >= 0 && std::abs(z.row(k).sum() - 1.0) <= 1e-9) {
          coords_.col(i) = z.row(k).transpose();
          // zᵀQz − 2ℓᵀz with (Q + εI) z = ℓ − λ1 and 1ᵀz = 1 (as in Step 2's local step).
          errors(i) = -l.row(g + k).dot(z.row(k)) - lambda(k) - ridge(k) * z.row(k).squaredNorm();
          continue;
        }
        systems.vertex_matrix(products, g + k, qi);
        li = l.row(g + k).transpose();
        w = coords_.col(i);
        errors(i) = solve_vertex_weights(qi, li, 0, all, w, Eigen::Ref<Eigen::VectorXd>(none));
        coords_.col(i) = w;
      }
    }
  };
  for (const std::vector<int>& members : colours_) {
    const int count = static_cast<int>(members.size());
    const bool contiguous = count == n_;
    parallel_blocks(count, kVertexBlock, [&](int b, int e) {
      if (lanes_apply && contiguous) {
        int dense = 0;
        for (int i = b; i < e; ++i) dense += (coords_.col(i).array() > 0).all();
        if (2 * dense >= e - b) return lane_block(b, e);
      }
      // Every vertex's Q and ℓ, for all handles (one product per block), or with keep_supports on its support alone.
      thread_local Eigen::MatrixXd q_all, l_all, vbar_g, poses_g;
      if (!keep_supports && contiguous) {
        systems.compute(vbar_, poses_, b, e, q_all, l_all);
      } else if (!keep_supports) {
        vbar_g.resize(4, e - b);
        poses_g.resize(poses_.rows(), e - b);
        for (int k = b; k < e; ++k) {
          vbar_g.col(k - b) = vbar_.col(members[k]);
          poses_g.col(k - b) = poses_.col(members[k]);
        }
        systems.compute(vbar_g, poses_g, 0, e - b, q_all, l_all);
      }
      Eigen::MatrixXd q(H_, H_);
      Eigen::VectorXd l(H_), w(H_), none;
      std::vector<int> support;
      for (int k = b; k < e; ++k) {
        const int i = members[k];
        w = coords_.col(i);
        if (keep_supports) {
          support.clear();
          for (int j = 0; j < H_; ++j)
            if (w(j) > 0) support.push_back(j);
          q.setZero();
          l.setZero();
          systems.vertex_on(vbar_.col(i), poses_.col(i), support, q, l);
        } else {
          q = Eigen::Map<const Eigen::MatrixXd>(q_all.col(k - b).data(), H_, H_);
          l = l_all.col(k - b);
        }
        if (smooth_ > 0) {
          q.diagonal().array() += smooth_ * graph_.degree(i);
          for (int t = graph_.offsets[i]; t < graph_.offsets[i + 1]; ++t) l += smooth_ * coords_.col(graph_.neighbors[t]);
        }
        const double value =
            keep_supports
                ? simplex_qp(q, l, support, w)
                : solve_vertex_weights(q, l, K, all, w, limited ? dense_.col(i) : Eigen::Ref<Eigen::VectorXd>(none));
        coords_.col(i) = w;
        if (track) errors(i) = value;
      }
    });
  }
  if (!track) return;
  // Summed in vertex order (the same for any thread count). Where the error is tiny against |v'|² the difference
  // above loses its digits: there squared_error() skins again.
  double total = 0;
  for (int i = 0; i < n_; ++i) total += std::max(errors(i) + target_norms_(i), 0.0);
  if (std::isfinite(total) && total >= kKnownErrorFloor * target_norms_.sum()) known_error_ = total;
}

RigNewtonSystem Refiner::rig_newton_system(bool rigid) const {
  return detail::rig_newton_system(vbar_, poses_, coords_, transforms_, rigid);
}

void Refiner::harden_weights() {
  known_error_ = -1;
  for (int i = 0; i < n_; ++i) {
    Eigen::Index j;
    coords_.col(i).maxCoeff(&j);
    coords_.col(i).setZero();
    coords_(j, i) = 1.0;
  }
}

void Refiner::rest_positions() {
  known_error_ = -1;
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

void Refiner::extrapolate_past(const Refiner& after, double step) {
  known_error_ = -1;
  transforms_ = transforms_ + step * (after.transforms_ - transforms_);
  if (options_.rigid) project_to_rotations();
  parallel_blocks(n_, kVertexBlock, [&](int b, int e) {
    Eigen::VectorXd x(H_);
    for (int i = b; i < e; ++i) {
      for (int j = 0; j < H_; ++j)
        x(j) =
            after.coords_(j, i) > 0 ? std::max(0.0, coords_(j, i) + step * (after.coords_(j, i) - coords_(j, i))) : 0.0;
      const double total = x.sum();
      coords_.col(i) = total > 0 && std::isfinite(total) ? (x / total).eval() : after.coords_.col(i).eval();
    }
  });
  if (options_.solve_rest) vbar_ = vbar_ + step * (after.vbar_ - vbar_);
}

Rig Refiner::rig(bool with_rest) const {
  Rig r;
  r.weights = coords_.transpose();
  r.transforms = transforms_;
  if (with_rest) r.rest = vbar_.topRows(3).transpose();
  return r;
}

}  // namespace hyperskin::detail
