// A skeleton from a rigid rig (skeleton.h): joints of bone pairs, a minimum spanning tree, and the transforms under
// fixed bone lengths by subtree rotations about the joints.
#include <hyperskin/skeleton.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <string>

#include "detail/animation_checks.h"
#include "detail/parallel.h"
#include "detail/refiner.h"

namespace hyperskin {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

/// The joint of bones j and k: the rest point that their motions keep closest together (skeleton.h, step 1).
struct PairJoint {
  Eigen::Vector3d position;
  double drift = 0;  // RMS over the poses of |T_j c̄ − T_k c̄|
};

PairJoint pair_joint(const Eigen::MatrixXd& transforms, int j, int k, const Eigen::Vector3d& shared_centroid) {
  const int P = static_cast<int>(transforms.rows() / 12);
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  double ee = 0;
  for (int p = 0; p < P; ++p) {
    const Eigen::Matrix<double, 3, 4> d = transform_at(transforms, p, j) - transform_at(transforms, p, k);
    a += d.leftCols<3>().transpose() * d.leftCols<3>();
    b += d.leftCols<3>().transpose() * d.col(3);
    ee += d.col(3).squaredNorm();
  }
  // The least-squares point, in the directions the relative rotations determine; in the others (a hinge's axis,
  // or bones that hardly rotate against each other) the shared vertices' centroid. A direction counts as determined
  // when the relative rotation about the axes across it is at least 0.01 rad RMS over the poses (dimensionless, so
  // the joint does not depend on the units).
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(a);
  const double determined = 1e-4 * P;
  PairJoint out;
  out.position = shared_centroid;
  const Eigen::Vector3d residual = -b - a * shared_centroid;  // the gradient's negative at the centroid, halved
  for (int k = 0; k < 3; ++k) {
    const double lambda = eigen.eigenvalues()(k);
    if (lambda >= determined) out.position += eigen.eigenvectors().col(k) * (eigen.eigenvectors().col(k).dot(residual) / lambda);
  }
  const double data = out.position.dot(a * out.position) + 2 * b.dot(out.position) + ee;
  out.drift = std::sqrt(std::max(0.0, data) / std::max(1, P));
  return out;
}

struct UnionFind {
  std::vector<int> up;
  explicit UnionFind(int n) : up(n) { std::iota(up.begin(), up.end(), 0); }
  int find(int x) { return up[x] == x ? x : up[x] = find(up[x]); }
  bool join(int x, int y) {
    x = find(x), y = find(y);
    if (x == y) return false;
    up[x] = y;
    return true;
  }
};

/// Hops from `from` to every bone of its tree (−1 outside it).
std::vector<int> hops_from(const std::vector<std::vector<int>>& adjacent, int from) {
  std::vector<int> hops(adjacent.size(), -1), queue = {from};
  hops[from] = 0;
  for (size_t at = 0; at < queue.size(); ++at)
    for (int next : adjacent[queue[at]])
      if (hops[next] < 0) hops[next] = hops[queue[at]] + 1, queue.push_back(next);
  return hops;
}

void check_rigid(const Eigen::MatrixXd& transforms) {
  if (const auto [p, j] = detail::first_non_rotation(transforms); p >= 0)
    throw Error(ErrorCode::InvalidInput, "a skeleton needs a rigid rig, but the transform of handle " +
                                             std::to_string(j) + " in pose " + std::to_string(p) +
                                             " is not a rotation plus a translation (fit with --rigid)");
}

/// Each vertex's non-zero weights (CSR: vertex i's are entries offsets[i] .. offsets[i+1] − 1).
struct Influences {
  std::vector<int> offsets, bones;
  std::vector<double> weights;
  explicit Influences(const Eigen::MatrixXd& w) {
    offsets.push_back(0);
    for (int i = 0; i < w.rows(); ++i) {
      for (int j = 0; j < w.cols(); ++j)
        if (w(i, j) > 0) bones.push_back(j), weights.push_back(w(i, j));
      offsets.push_back(static_cast<int>(bones.size()));
    }
  }
};

/// The transforms under fixed bone lengths (skeleton.h, step 3), pose by pose.
class ConstrainedPoses {
 public:
  ConstrainedPoses(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses, const Rig& skeleton)
      : rest_(rest), poses_(poses), joints_(skeleton.joints), parents_(skeleton.parents),
        order_(parents_first(skeleton.parents)), H_(static_cast<int>(skeleton.parents.size())) {
    in_subtree_.assign(H_, std::vector<char>(H_, 0));  // in_subtree_[m][k]: k is m or below it
    for (int k = 0; k < H_; ++k)
      for (int m = k; m >= 0; m = parents_[m]) in_subtree_[m][k] = 1;
  }

  /// New weights: which vertices each subtree moves, and how much (S_m(i), the weight of vertex i on m's subtree);
  /// the sweeps' sums B_k (per pose) and C_lk (see sweep).
  void set_weights(const Eigen::MatrixXd& weights) {
    influences_ = Influences(weights);
    Eigen::MatrixXd vbar(4, weights.rows());
    vbar.topRows(3) = rest_.transpose();
    vbar.row(3).setOnes();
    detail::PairSums sums = detail::pair_sums(vbar, poses_, weights.transpose());
    targets_ = std::move(sums.targets);
    neighbours_ = std::move(sums.neighbours);  // C is symmetric: C_lk = C_kl
    moments_ = std::move(sums.moments);
    subtree_.assign(H_, {});
    for (int m = 0; m < H_; ++m)
      for (int k = 0; k < H_; ++k)
        if (in_subtree_[m][k]) subtree_[m].push_back(k);
    subtree_offsets_ = {0};
    subtree_bones_.clear();
    subtree_weights_.clear();
    gram_ = Eigen::MatrixXd::Zero(H_, H_);
    std::vector<double> subtree(H_, 0.0);
    std::vector<int> touched;
    for (int i = 0; i < weights.rows(); ++i) {
      touched.clear();
      for (int t = influences_.offsets[i]; t < influences_.offsets[i + 1]; ++t)
        for (int m = influences_.bones[t]; m >= 0; m = parents_[m]) {
          if (subtree[m] == 0) touched.push_back(m);
          subtree[m] += influences_.weights[t];
        }
      for (int u : touched) {
        subtree_bones_.push_back(u);
        subtree_weights_.push_back(subtree[u]);
        for (int v : touched) gram_(u, v) += subtree[u] * subtree[v];
      }
      for (int u : touched) subtree[u] = 0;
      subtree_offsets_.push_back(static_cast<int>(subtree_bones_.size()));
    }
  }

  /// Makes the transforms satisfy the constraint: every bone keeps its rotation, every child's joint follows its
  /// parent (a root keeps its own posed joint).
  void project(Eigen::MatrixXd& transforms) const {
    const int P = static_cast<int>(transforms.rows() / 12);
    for (int p = 0; p < P; ++p) {
      std::vector<Eigen::Vector3d> q(H_);
      for (int k : order_) {
        const Eigen::Matrix<double, 3, 4> t = transform_at(transforms, p, k);
        const Eigen::Vector3d c = joints_.row(k).transpose();
        q[k] = parents_[k] < 0 ? Eigen::Vector3d(t.leftCols<3>() * c + t.col(3))
                               : Eigen::Vector3d(transform_at(transforms, p, parents_[k]).leftCols<3>() *
                                                     (c - joints_.row(parents_[k]).transpose()) +
                                                 q[parents_[k]]);
        Eigen::Matrix<double, 3, 4> moved = t;
        moved.col(3) = q[k] - t.leftCols<3>() * c;
        set_transform_at(transforms, p, k, moved);
      }
    }
  }

  /// `sweeps` sweeps over the bones, parents first, in every pose: each bone and its subtree rotated about its joint
  /// (a root also translated) to minimise the error, the weights fixed. transforms must satisfy the constraint.
  ///
  /// Rotating subtree S about q (and moving it by d) maps y = T_k v̄ to R(y − q) + q + d for k ∈ S, and the best R is
  /// the polar factor of M = Σ_i (b_i − s_i d) A_iᵀ, with s_i = Σ_{k∈S} W(i,k), A_i = Σ_{k∈S} W(i,k) T_k v̄_i − s_i q
  /// and b_i = v'_i − Σ_{l∉S} W(i,l) T_l v̄_i − s_i q. Expanded, M needs only B_k = Σ_i W(i,k) v'_i v̄_iᵀ (per pose)
  /// and C_lk = Σ_i W(i,l) W(i,k) v̄_i v̄_iᵀ (pose-independent), both summed once per weights (set_weights), so a
  /// bone's step costs O(the pairs of bones in S and their neighbours), not O(its vertices).
  void sweep(Eigen::MatrixXd& transforms, int sweeps) const {
    const int P = static_cast<int>(transforms.rows() / 12);
#pragma omp parallel for schedule(dynamic, 1)
    for (int p = 0; p < P; ++p) {
      std::vector<Eigen::Matrix<double, 3, 4>> t(H_);
      std::vector<Eigen::Vector3d> q(H_);  // posed joints
      for (int k = 0; k < H_; ++k) {
        t[k] = transform_at(transforms, p, k);
        q[k] = t[k].leftCols<3>() * joints_.row(k).transpose() + t[k].col(3);
      }
      for (int it = 0; it < sweeps; ++it)
        for (int m : order_) {
          const std::vector<char>& inside = in_subtree_[m];
          Eigen::Matrix3d g1 = Eigen::Matrix3d::Zero(), g2 = Eigen::Matrix3d::Zero();
          Eigen::Vector3d b1 = Eigen::Vector3d::Zero(), b2 = Eigen::Vector3d::Zero(), h = Eigen::Vector3d::Zero();
          double sigma = 0;  // Σ_i s_i²
          for (int k : subtree_[m]) {
            const Eigen::Matrix<double, 3, 4> bk = targets_[k].middleRows<3>(3 * p);
            g1.noalias() += bk * t[k].transpose();
            b1 += bk.col(3);
            for (size_t n = 0; n < neighbours_[k].size(); ++n) {
              const int l = neighbours_[k][n];
              const Eigen::Matrix4d& c = moments_[k][n];  // C_lk
              if (inside[l]) {
                h.noalias() += t[l] * c.col(3);
                sigma += c(3, 3);
              } else {
                const Eigen::Matrix<double, 3, 4> x = t[l] * c;
                g2.noalias() += x * t[k].transpose();
                b2 += x.col(3);
              }
            }
          }
          if (!(sigma > 0)) continue;  // no vertex moves with this subtree
          const Eigen::Vector3d pivot = q[m];
          // M(0) = G1 − G2 − (b1 − b2) qᵀ − q hᵀ + σ q qᵀ;  Σ s_i b_i = b1 − b2 − σ q;  Σ s_i A_i = h − σ q.
          const Eigen::Matrix3d m0 =
              g1 - g2 - (b1 - b2) * pivot.transpose() - pivot * h.transpose() + sigma * pivot * pivot.transpose();
          const Eigen::Vector3d sb = b1 - b2 - sigma * pivot, sa = h - sigma * pivot;
          Eigen::Vector3d d = Eigen::Vector3d::Zero();
          Eigen::Matrix3d rotation = nearest_rotation(m0);
          if (parents_[m] < 0)  // a root also moves: alternate its translation and rotation (each exact)
            for (int inner = 0; inner < 4; ++inner) {
              d = (sb - rotation * sa) / sigma;
              rotation = nearest_rotation(m0 - d * sa.transpose());
            }
          for (int k : subtree_[m]) {
            t[k].leftCols<3>() = rotation * t[k].leftCols<3>();
            t[k].col(3) = rotation * (t[k].col(3) - pivot) + pivot + d;
            q[k] = rotation * (q[k] - pivot) + pivot + d;
          }
        }
      for (int k = 0; k < H_; ++k) set_transform_at(transforms, p, k, t[k]);
    }
  }

  /// The joints given the rotations: every child's joint c_m and every root's posed joint in every pose, the
  /// weights and rotations fixed. The posed vertices are affine in them (a child's joint moves vertex i by
  /// S_m(i) (R_parent − R_m) δc_m, S_m(i) the weight of i on m's subtree; a root's posed joint by S_r(i) δq), so one
  /// least-squares solve is exact (with a tiny pull towards the current joints where the rotations do not determine
  /// them, as along a hinge's axis). The root poses are eliminated pose by pose (Schur complement). Updates the
  /// joints and the transforms (which must satisfy the constraint).
  void solve_joints(Eigen::MatrixXd& transforms, Eigen::MatrixXd& joints) {
    const int P = static_cast<int>(transforms.rows() / 12), n = static_cast<int>(rest_.rows());
    std::vector<int> slot(H_, -1), root_slot(H_, -1);  // unknown index of a child's joint, of a root's posed joint
    int children = 0, roots = 0;
    for (int k = 0; k < H_; ++k) (parents_[k] < 0 ? root_slot[k] = roots++ : slot[k] = children++);
    if (children == 0) return;
    const int nc = 3 * children, nq = 3 * roots;
    Eigen::MatrixXd normal = Eigen::MatrixXd::Zero(nc, nc);  // Σ_p of the Schur complements
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(nc);
    struct PoseBlocks {
      Eigen::MatrixXd cq, qq_inverse;  // nc by nq, nq by nq
      Eigen::VectorXd bq;
    };
    std::vector<PoseBlocks> blocks(P);
    constexpr int kChunk = 16;  // poses whose normal equations exist at once (summed in pose order: deterministic)
    for (int begin = 0; begin < P; begin += kChunk) {
      const int end = std::min(P, begin + kChunk);
      std::vector<Eigen::MatrixXd> cc(end - begin);
      std::vector<Eigen::VectorXd> bc(end - begin);
#pragma omp parallel for schedule(dynamic, 1)
      for (int p = begin; p < end; ++p) {
        std::vector<Eigen::Matrix3d> r(H_);
        std::vector<Eigen::Vector3d> q(H_);
        for (int k = 0; k < H_; ++k) {
          const Eigen::Matrix<double, 3, 4> t = transform_at(transforms, p, k);
          r[k] = t.leftCols<3>();
          q[k] = r[k] * joints_.row(k).transpose() + t.col(3);
        }
        // J_u(i) = S_u(i) D_u with D_u = R_parent − R_u (a root: the identity), so that the normal equations'
        // blocks are G_uv D_uᵀ D_v, G = Σ_i S(i) S(i)ᵀ (pose-independent), and the right side −D_uᵀ Σ_i S_u(i) r_i.
        Eigen::Matrix3Xd e = Eigen::Matrix3Xd::Zero(3, H_);  // Σ_i S_u(i) r_i
        for (int i = 0; i < n; ++i) {
          const Eigen::Vector3d x = rest_.row(i).transpose();
          Eigen::Vector3d residual = -poses_.block<3, 1>(3 * p, i);
          for (int t = influences_.offsets[i]; t < influences_.offsets[i + 1]; ++t) {
            const int k = influences_.bones[t];
            residual += influences_.weights[t] * (r[k] * (x - joints_.row(k).transpose()) + q[k]);
          }
          for (int t = subtree_offsets_[i]; t < subtree_offsets_[i + 1]; ++t)
            e.col(subtree_bones_[t]) += subtree_weights_[t] * residual;
        }
        std::vector<Eigen::Matrix3d> d(H_);
        for (int k = 0; k < H_; ++k)
          d[k] = parents_[k] < 0 ? Eigen::Matrix3d::Identity() : Eigen::Matrix3d(r[parents_[k]] - r[k]);
        Eigen::MatrixXd a_cc = Eigen::MatrixXd::Zero(nc, nc), a_cq = Eigen::MatrixXd::Zero(nc, nq);
        Eigen::MatrixXd a_qq = Eigen::MatrixXd::Zero(nq, nq);
        Eigen::VectorXd b_c(nc), b_q(nq);
        for (int u = 0; u < H_; ++u) {
          const bool u_root = parents_[u] < 0;
          const int iu = u_root ? 3 * root_slot[u] : 3 * slot[u];
          (u_root ? b_q : b_c).segment<3>(iu) = -d[u].transpose() * e.col(u);
          for (int v = 0; v < H_; ++v) {
            if (gram_(u, v) == 0) continue;
            const bool v_root = parents_[v] < 0;
            if (u_root && !v_root) continue;  // the cq block is filled from the child's side
            const int iv = v_root ? 3 * root_slot[v] : 3 * slot[v];
            const Eigen::Matrix3d block = gram_(u, v) * d[u].transpose() * d[v];
            if (!u_root && !v_root) a_cc.block<3, 3>(iu, iv) = block;
            else if (!u_root) a_cq.block<3, 3>(iu, iv) = block;
            else a_qq.block<3, 3>(iu, iv) = block;
          }
        }
        // A root that moves no vertex in this pose keeps its posed joint.
        a_qq.diagonal().array() += 1e-12 * (a_qq.trace() / std::max(1, nq)) + 1e-300;
        PoseBlocks& out = blocks[p];
        out.qq_inverse = a_qq.inverse();
        out.cq = a_cq;
        out.bq = b_q;
        cc[p - begin] = a_cc - a_cq * out.qq_inverse * a_cq.transpose();
        bc[p - begin] = b_c - a_cq * out.qq_inverse * b_q;
      }
      for (int p = begin; p < end; ++p) normal += cc[p - begin], rhs += bc[p - begin];
    }
    normal.diagonal().array() += 1e-9 * normal.trace() / nc + 1e-300;
    const Eigen::VectorXd dc = normal.ldlt().solve(rhs);
    if (!dc.allFinite()) return;
    for (int k = 0; k < H_; ++k)
      if (slot[k] >= 0) joints_.row(k) += dc.segment<3>(3 * slot[k]).transpose();
    joints = joints_;
    // The new transforms: the rotations kept, the posed joints by forward kinematics from the roots' new ones.
#pragma omp parallel for schedule(dynamic, 1)
    for (int p = 0; p < P; ++p) {
      const Eigen::VectorXd dq = blocks[p].qq_inverse * (blocks[p].bq - blocks[p].cq.transpose() * dc);
      std::vector<Eigen::Vector3d> q(H_);
      for (int k : order_) {
        Eigen::Matrix<double, 3, 4> t = transform_at(transforms, p, k);
        const Eigen::Vector3d c = joints_.row(k).transpose();
        if (parents_[k] < 0) {
          // The root's posed joint: before, it was R c_old + t with c unchanged (a root's joint is not solved for).
          q[k] = t.leftCols<3>() * c + t.col(3) + dq.segment<3>(3 * root_slot[k]);
        } else {
          const int up = parents_[k];
          q[k] = q[up] + transform_at(transforms, p, up).leftCols<3>() * (c - joints_.row(up).transpose());
        }
        t.col(3) = q[k] - t.leftCols<3>() * c;
        set_transform_at(transforms, p, k, t);
      }
    }
  }

 private:
  const Eigen::MatrixXd& rest_;
  const Eigen::MatrixXd& poses_;
  Eigen::MatrixXd joints_;
  std::vector<int> parents_, order_;
  int H_;
  std::vector<std::vector<char>> in_subtree_;
  Influences influences_{Eigen::MatrixXd()};
  std::vector<std::vector<int>> subtree_;  // per bone: it and the bones below it
  // The sweeps' sums: per bone k, B_k for every pose (3P by 4: pose p in rows 3p..3p+2), and C_lk for the bones l
  // that share a vertex with it (neighbours_[k][n] = l, moments_[k][n] = C_lk).
  std::vector<Eigen::MatrixXd> targets_;
  std::vector<std::vector<int>> neighbours_;
  std::vector<std::vector<Eigen::Matrix4d>> moments_;
  // Per vertex (CSR) the bones m with S_m(i) > 0 and S_m(i); G = Σ_i S(i) S(i)ᵀ (H by H).
  std::vector<int> subtree_offsets_, subtree_bones_;
  std::vector<double> subtree_weights_;
  Eigen::MatrixXd gram_;
};

}  // namespace

std::vector<int> parents_first(const std::vector<int>& parents) {
  const int H = static_cast<int>(parents.size());
  std::vector<std::vector<int>> children(H);
  std::vector<int> order;
  for (int k = 0; k < H; ++k) (parents[k] < 0 ? order : children[parents[k]]).push_back(k);
  for (size_t at = 0; at < order.size(); ++at)
    for (int c : children[order[at]]) order.push_back(c);
  return order;
}

void check_skeleton(const std::vector<int>& parents, const Eigen::MatrixXd& joints, int bones) {
  if (parents.empty() && joints.size() == 0) return;
  const int H = bones;
  if (static_cast<int>(parents.size()) != H || joints.rows() != H || joints.cols() != 3)
    throw Error(ErrorCode::InvalidInput, "the skeleton has " + std::to_string(parents.size()) + " parents and " +
                                             std::to_string(joints.rows()) + " by " +
                                             std::to_string(joints.cols()) + " joints for " + std::to_string(H) +
                                             " bones (H parents and H by 3 joints expected)");
  if (!joints.allFinite()) throw Error(ErrorCode::InvalidInput, "the skeleton's joints have NaN or infinite values");
  for (int j = 0; j < H; ++j) {
    if (parents[j] < -1 || parents[j] >= H)
      throw Error(ErrorCode::InvalidInput, "the parent of bone " + std::to_string(j) + " is " +
                                               std::to_string(parents[j]) + ", not a bone (−1 for a root)");
    int steps = 0;
    for (int k = parents[j]; k >= 0; k = parents[k])
      if (++steps > H) throw Error(ErrorCode::InvalidInput, "bone " + std::to_string(j) + " is its own ancestor");
  }
}

Rig find_skeleton(const Eigen::MatrixXd& rest, const Rig& rig, std::vector<double>* drift) {
  const int n = rig.num_vertices(), H = rig.num_handles();
  if (rest.rows() != n || rest.cols() != 3 || rig.transforms.cols() != H || rig.transforms.rows() % 12 != 0)
    throw Error(ErrorCode::InvalidInput, "find_skeleton: the rest positions (" + std::to_string(rest.rows()) +
                                             " by " + std::to_string(rest.cols()) + "), weights (" +
                                             std::to_string(n) + " by " + std::to_string(H) + ") and transforms (" +
                                             std::to_string(rig.transforms.rows()) + " by " +
                                             std::to_string(rig.transforms.cols()) + ") disagree");
  // Which bones share vertices, and where: Wᵀ W and, per axis, Wᵀ diag(x) W.
  const Eigen::MatrixXd overlap = rig.weights.transpose() * rig.weights;
  std::array<Eigen::MatrixXd, 3> moments;
  for (int a = 0; a < 3; ++a) moments[a] = rig.weights.transpose() * rest.col(a).asDiagonal() * rig.weights;
  const Eigen::VectorXd mass = rig.weights.colwise().sum().transpose();

  struct Candidate {
    int j, k;
    PairJoint joint;
  };
  std::vector<Candidate> candidates;
  for (int j = 0; j < H; ++j)
    for (int k = j + 1; k < H; ++k) {
      if (!(overlap(j, k) > 1e-4 * std::min(mass(j), mass(k)))) continue;
      const Eigen::Vector3d centroid(moments[0](j, k), moments[1](j, k), moments[2](j, k));
      candidates.push_back({j, k, pair_joint(rig.transforms, j, k, centroid / overlap(j, k))});
    }
  std::stable_sort(candidates.begin(), candidates.end(),
                   [](const Candidate& x, const Candidate& y) { return x.joint.drift < y.joint.drift; });

  // Kruskal's minimum spanning forest.
  UnionFind pieces(H);
  std::vector<std::vector<int>> adjacent(H);
  std::vector<const Candidate*> edges;
  for (const Candidate& c : candidates)
    if (pieces.join(c.j, c.k)) adjacent[c.j].push_back(c.k), adjacent[c.k].push_back(c.j), edges.push_back(&c);

  // Each tree's root: its most central bone (the fewest hops to its farthest bone), then the heaviest.
  std::vector<int> root_of(H, -1);
  for (int j = 0; j < H; ++j) {
    const int piece = pieces.find(j);
    const std::vector<int> hops = hops_from(adjacent, j);
    const int eccentricity = *std::max_element(hops.begin(), hops.end());
    const int best = root_of[piece];
    if (best < 0) {
      root_of[piece] = j;
      continue;
    }
    const std::vector<int> best_hops = hops_from(adjacent, best);
    const int best_eccentricity = *std::max_element(best_hops.begin(), best_hops.end());
    if (eccentricity < best_eccentricity || (eccentricity == best_eccentricity && mass(j) > mass(best)))
      root_of[piece] = j;
  }

  Rig out = rig;
  out.parents.assign(H, -1);
  out.joints.resize(H, 3);
  std::vector<double> drifts(H, 0.0);
  const Eigen::RowVector3d centre = rest.colwise().mean();
  for (int j = 0; j < H; ++j)
    if (root_of[pieces.find(j)] == j)
      out.joints.row(j) = mass(j) > 0 ? Eigen::RowVector3d(rig.weights.col(j).transpose() * rest / mass(j)) : centre;
  // Parents by breadth-first search from the roots; a child's joint is the one it shares with its parent.
  for (int j = 0; j < H; ++j) {
    if (root_of[pieces.find(j)] != j) continue;
    std::vector<int> queue = {j};
    std::vector<char> seen(H, 0);
    seen[j] = 1;
    for (size_t at = 0; at < queue.size(); ++at)
      for (int next : adjacent[queue[at]])
        if (!seen[next]) {
          seen[next] = 1;
          out.parents[next] = queue[at];
          queue.push_back(next);
        }
  }
  for (const Candidate* c : edges) {
    const int child = out.parents[c->k] == c->j ? c->k : c->j;
    out.joints.row(child) = c->joint.position.transpose();
    drifts[child] = c->joint.drift;
  }
  if (drift) *drift = drifts;
  return out;
}

SkeletonResult fit_skeleton(const Animation& animation, const Rig& rigid, const SkeletonOptions& options,
                            const RefineOptions& refine, const ProgressCallback& progress) {
  validate_declared(options);
  validate(refine);
  const Eigen::MatrixXd& rest = rigid.rest_or(animation.rest);
  if (rigid.num_vertices() != animation.num_vertices() || rigid.num_poses() != animation.num_poses())
    throw Error(ErrorCode::InvalidInput, "fit_skeleton: the rig has " + std::to_string(rigid.num_vertices()) +
                                             " vertices and " + std::to_string(rigid.num_poses()) +
                                             " poses, the animation " + std::to_string(animation.num_vertices()) +
                                             " and " + std::to_string(animation.num_poses()));
  check_rigid(rigid.transforms);
  const auto started = std::chrono::steady_clock::now();
  SkeletonResult result;
  result.rig = find_skeleton(rest, rigid, &result.drift);
  Rig& rig = result.rig;
  RefineOptions weight_options = refine;
  weight_options.rigid = true;
  detail::Refiner refiner(animation, rig, weight_options);
  if (options.free_bone_lengths) {
    result.history.push_back(refiner.objective());
    return result;
  }
  ConstrainedPoses constrained(rest, animation.poses, rig);
  constrained.project(rig.transforms);
  refiner.set_transforms(rig.transforms);
  double current = refiner.objective();
  result.history.push_back(current);
  for (int pass = 1; pass <= options.skeleton_passes; ++pass) {
    constrained.set_weights(rig.weights);
    // The transforms and joints are cheap next to the weights (sums over bone pairs, not vertices): three rounds of
    // them per pass (measured on horse-gallop: E_RMS 1.549 after 30 passes in 3.1 s, against 1.599 in 2.3 s with one).
    for (int round = 0; round < 3; ++round) {
      constrained.sweep(rig.transforms, 2);
      constrained.solve_joints(rig.transforms, rig.joints);
    }
    refiner.set_transforms(rig.transforms);
    refiner.weights();
    rig.weights = refiner.rig(false).weights;
    const double next = refiner.objective();
    result.history.push_back(next);
    result.passes = pass;
    if (progress && !progress(Progress{"skeleton", "pass " + std::to_string(pass), pass, refiner.e_rms(),
                                       seconds_since(started)})) {
      result.stopped_early = true;
      break;
    }
    if (!(current - next > refine.relative_tolerance * next) || refiner.exact(next)) break;
    current = next;
  }
  return result;
}

Eigen::MatrixXd skeleton_transforms(const Animation& animation, const Rig& start, int most, double tolerance,
                                    int* sweeps) {
  check_skeleton(start.parents, start.joints, start.num_handles());
  check_rigid(start.transforms);
  const Eigen::MatrixXd& rest = start.rest_or(animation.rest);
  ConstrainedPoses constrained(rest, animation.poses, start);
  constrained.set_weights(start.weights);
  Eigen::MatrixXd transforms = start.transforms;
  constrained.project(transforms);
  Rig current = start;
  current.transforms = transforms;
  RefineOptions plain;
  plain.rigid = true;
  detail::Refiner refiner(animation, current, plain);
  double error = refiner.squared_error();
  int run = 0;
  for (int it = 1; it <= std::max(1, most); ++it) {
    constrained.sweep(transforms, 1);
    ++run;
    refiner.set_transforms(transforms);
    const double next = refiner.squared_error();
    if (!(error - next > tolerance * next) || refiner.exact(next)) break;
    error = next;
  }
  if (sweeps) *sweeps = run;
  return transforms;
}

Eigen::Matrix<double, 3, 4> local_transform(const Rig& rig, int p, int j) {
  auto frame = [&](int k) {  // G_{p,k}: rotation R_{p,k}, origin T_{p,k} c_k
    const Eigen::Matrix<double, 3, 4> t = rig.transform(p, k);
    Eigen::Matrix<double, 3, 4> g;
    g.leftCols<3>() = t.leftCols<3>();
    g.col(3) = t.leftCols<3>() * rig.joints.row(k).transpose() + t.col(3);
    return g;
  };
  const Eigen::Matrix<double, 3, 4> g = frame(j);
  const int parent = rig.parents[j];
  if (parent < 0) return g;
  const Eigen::Matrix<double, 3, 4> up = frame(parent);
  Eigen::Matrix<double, 3, 4> local;
  local.leftCols<3>() = up.leftCols<3>().transpose() * g.leftCols<3>();
  local.col(3) = up.leftCols<3>().transpose() * (g.col(3) - up.col(3));
  return local;
}

}  // namespace hyperskin
