#include <hyperskin/refine.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <numeric>

#include "detail/parallel.h"
#include "detail/skinning_systems.h"

namespace hyperskin {
namespace {

constexpr int kBlock = detail::kVertexBlock;

// ---- The per-vertex weight problem: min wᵀQw − 2ℓᵀw over the simplex, with a support limit.

/// Objective wᵀQw − 2ℓᵀw of a weight vector (H), skipping its zeros.
double qp_value(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, const Eigen::VectorXd& w) {
  double value = 0;
  for (int a = 0; a < w.size(); ++a) {
    if (w(a) == 0) continue;
    double row = 0;
    for (int b = 0; b < w.size(); ++b)
      if (w(b) != 0) row += q(b, a) * w(b);
    value += w(a) * (row - 2 * l(a));
  }
  return value;
}

/// min wᵀQw − 2ℓᵀw subject to w ≥ 0, Σw = 1 and w_j = 0 for j not in `allowed`, by a primal active-set method.
/// On entry w (H) is feasible with its support inside `allowed`; on return it is the minimiser (never worse than the
/// start). Returns the objective.
double simplex_qp(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, const std::vector<int>& allowed,
                  Eigen::VectorXd& w) {
  const Eigen::VectorXd start = w;
  const double start_value = qp_value(q, l, w);
  const double scale = q.diagonal().maxCoeff() + l.cwiseAbs().maxCoeff() + 1e-300;
  const double tolerance = 1e-11 * scale;
  std::vector<int> free;
  for (int j : allowed)
    if (w(j) > 0) free.push_back(j);
  Eigen::MatrixXd qf;
  Eigen::MatrixXd rhs;
  Eigen::VectorXd y;
  const int max_iterations = 3 * static_cast<int>(allowed.size()) + 10;
  for (int iteration = 0; iteration < max_iterations && !free.empty(); ++iteration) {
    // The equality-constrained minimiser on the free set: y = Q_F⁻¹(ℓ_F − λ1) with 1ᵀy = 1.
    const int m = static_cast<int>(free.size());
    double lambda;
    if (m == 1) {  // the constraint alone fixes the single free weight (a solve would only add rounding)
      y.setOnes(1);
      lambda = l(free[0]) - q(free[0], free[0]);
    } else {
      qf.resize(m, m);
      rhs.resize(m, 2);
      for (int a = 0; a < m; ++a) {
        for (int b = 0; b < m; ++b) qf(a, b) = q(free[a], free[b]);
        rhs(a, 0) = l(free[a]);
        rhs(a, 1) = 1.0;
      }
      qf.diagonal().array() += 1e-12 * qf.trace() / m + 1e-300;
      Eigen::LLT<Eigen::MatrixXd> llt(qf);
      llt.solveInPlace(rhs);
      lambda = (rhs.col(0).sum() - 1.0) / rhs.col(1).sum();
      y = rhs.col(0) - lambda * rhs.col(1);
    }
    if (y.minCoeff() >= 0) {
      for (int a = 0; a < m; ++a) w(free[a]) = y(a);
      // Optimal unless some zero weight has a negative multiplier ν_j = (Qw − ℓ)_j + λ: release the most negative.
      int entering = -1;
      double most_negative = -tolerance;
      for (int j : allowed) {
        if (w(j) > 0 || std::find(free.begin(), free.end(), j) != free.end()) continue;
        double g = -l(j) + lambda;
        for (int k : free) g += q(j, k) * w(k);
        if (g < most_negative) {
          most_negative = g;
          entering = j;
        }
      }
      if (entering < 0) break;
      free.push_back(entering);
    } else {
      // Step towards y until the first weight reaches zero; that weight leaves the free set.
      double alpha = 1.0;
      int blocking = -1;
      for (int a = 0; a < m; ++a) {
        if (y(a) >= 0) continue;
        const double wa = w(free[a]);
        const double t = wa / (wa - y(a));
        if (t < alpha) {
          alpha = t;
          blocking = a;
        }
      }
      for (int a = 0; a < m; ++a) w(free[a]) += alpha * (y(a) - w(free[a]));
      std::vector<int> kept;
      for (int a = 0; a < m; ++a) {
        if (a == blocking || w(free[a]) <= 0)
          w(free[a]) = 0;
        else
          kept.push_back(free[a]);
      }
      free.swap(kept);
    }
  }
  // Rounding in a nearly singular Q_F can drive every weight to zero (found by fuzz_fit): that is not feasible.
  const double total = w.sum();
  if (total > 0) w /= total;
  const double value = qp_value(q, l, w);
  if (!(total > 0) || !(value <= start_value) || !w.allFinite() || w.minCoeff() < 0) {
    w = start;
    return start_value;
  }
  return value;
}

/// The best weights for one vertex with at most `max_influences` non-zeros (0 = any), never worse than `w`.
/// Candidates with K set: the current support, the K largest of the unconstrained solution, and a greedy forward
/// selection (add the handle that lowers the objective most, K times) among its 2K largest.
void solve_vertex_weights(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, int max_influences, std::vector<int>& all,
                          Eigen::VectorXd& w) {
  const int H = static_cast<int>(w.size());
  auto support = [](const Eigen::VectorXd& x) {
    std::vector<int> s;
    for (int j = 0; j < x.size(); ++j)
      if (x(j) > 0) s.push_back(j);
    return s;
  };
  const std::vector<int> current_support = support(w);
  Eigen::VectorXd dense = w;
  simplex_qp(q, l, all, dense);
  if (max_influences <= 0 || static_cast<int>(support(dense).size()) <= max_influences) {
    w = dense;
    return;
  }
  const int K = max_influences;
  Eigen::VectorXd best;
  double best_value = std::numeric_limits<double>::infinity();
  auto consider = [&](const Eigen::VectorXd& x, double value) {
    if (value < best_value) {
      best_value = value;
      best = x;
    }
  };
  if (static_cast<int>(current_support.size()) <= K) {
    Eigen::VectorXd x = w;
    consider(x, simplex_qp(q, l, current_support, x));
  }
  std::vector<int> ranked(H);
  std::iota(ranked.begin(), ranked.end(), 0);
  std::stable_sort(ranked.begin(), ranked.end(), [&](int a, int b) { return dense(a) > dense(b); });
  {
    std::vector<int> top(ranked.begin(), ranked.begin() + K);
    Eigen::VectorXd x = Eigen::VectorXd::Zero(H);
    x(top[0]) = 1.0;
    consider(x, simplex_qp(q, l, top, x));
  }
  {
    const std::vector<int> pool(ranked.begin(), ranked.begin() + std::min(H, 2 * K));
    std::vector<int> chosen;
    Eigen::VectorXd x = Eigen::VectorXd::Zero(H);
    for (int step = 0; step < K; ++step) {
      int pick = -1;
      double pick_value = std::numeric_limits<double>::infinity();
      Eigen::VectorXd pick_x;
      for (int j : pool) {
        if (std::find(chosen.begin(), chosen.end(), j) != chosen.end()) continue;
        std::vector<int> trial = chosen;
        trial.push_back(j);
        Eigen::VectorXd xt = x;
        if (chosen.empty()) xt(j) = 1.0;
        const double v = simplex_qp(q, l, trial, xt);
        if (v < pick_value) {
          pick_value = v;
          pick = j;
          pick_x = xt;
        }
      }
      if (pick < 0) break;
      chosen.push_back(pick);
      x = pick_x;
    }
    consider(x, qp_value(q, l, x));
  }
  w = best;
}

// ---- The mesh graph, for smoothness.

/// Undirected vertex adjacency (CSR) from the faces.
struct Graph {
  std::vector<int> offsets, neighbors;  // neighbours of i: neighbors[offsets[i] .. offsets[i+1])
  int degree(int i) const { return offsets[i + 1] - offsets[i]; }
};

Graph mesh_graph(int n, const Eigen::MatrixXi& faces) {
  std::vector<std::pair<int, int>> edges;
  edges.reserve(6 * faces.rows());
  for (int f = 0; f < faces.rows(); ++f)
    for (int c = 0; c < faces.cols(); ++c) {
      const int a = faces(f, c), b = faces(f, (c + 1) % faces.cols());
      if (a == b || a < 0 || b < 0 || a >= n || b >= n) continue;
      edges.emplace_back(a, b);
      edges.emplace_back(b, a);
    }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  Graph g;
  g.offsets.assign(n + 1, 0);
  for (const auto& e : edges) ++g.offsets[e.first + 1];
  for (int i = 0; i < n; ++i) g.offsets[i + 1] += g.offsets[i];
  g.neighbors.resize(edges.size());
  for (size_t k = 0; k < edges.size(); ++k) g.neighbors[k] = edges[k].second;  // edges are sorted by source
  return g;
}

/// Greedy colouring: no two neighbours share a colour. Returns the vertices of each colour, in increasing order.
std::vector<std::vector<int>> colour_classes(const Graph& g, int n) {
  std::vector<int> colour(n, -1);
  std::vector<std::vector<int>> classes;
  std::vector<char> used;
  for (int i = 0; i < n; ++i) {
    used.assign(classes.size() + 1, 0);
    for (int k = g.offsets[i]; k < g.offsets[i + 1]; ++k)
      if (colour[g.neighbors[k]] >= 0) used[colour[g.neighbors[k]]] = 1;
    int c = 0;
    while (used[c]) ++c;
    colour[i] = c;
    if (c == static_cast<int>(classes.size())) classes.emplace_back();
    classes[c].push_back(i);
  }
  return classes;
}

// ---- The refinement state and its three steps.

class Refiner {
 public:
  Refiner(const Animation& animation, const Rig& start, const RefineOptions& options)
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
    const double diag = (animation.rest.colwise().maxCoeff() - animation.rest.colwise().minCoeff()).norm();
    squared_to_e_rms_ = 1000.0 * 2.0 / (diag > 0 ? diag : 1.0) / std::sqrt(3.0 * n_ * P_);
    // λ = 1: a unit weight jump across one edge costs an E_RMS of 1 at one vertex, 3P · (diag/2000)².
    smooth_ = options.smoothness * 3.0 * P_ * diag * diag / 4e6;
    if (smooth_ > 0) {
      graph_ = mesh_graph(n_, animation.faces);
      colours_ = colour_classes(graph_, n_);
    } else {
      colours_.assign(1, std::vector<int>(n_));
      std::iota(colours_[0].begin(), colours_[0].end(), 0);
    }
  }

  /// Squared skinning error Σ_i |Σ_j W(i,j) T_j v̄_i − v'_i|².
  double squared_error() const {
    return detail::parallel_block_sum<double>(
        n_, kBlock, [] { return 0.0; },
        [&](int b, int e, double& out) {
          const Eigen::MatrixXd blended = transforms_ * coords_.middleCols(b, e - b);  // 12P by block
          for (int i = b; i < e; ++i)
            for (int r = 0; r < 3 * P_; ++r) {
              const double d = blended.block<4, 1>(4 * r, i - b).dot(vbar_.col(i)) - poses_(r, i);
              out += d * d;
            }
        });
  }

  /// The smoothness term λ_s Σ_edges |W(i,:) − W(k,:)|² (each edge once).
  double smoothness_term() const {
    if (smooth_ == 0) return 0;
    double sum = 0;
    for (int i = 0; i < n_; ++i)
      for (int k = graph_.offsets[i]; k < graph_.offsets[i + 1]; ++k)
        if (graph_.neighbors[k] > i) sum += (coords_.col(i) - coords_.col(graph_.neighbors[k])).squaredNorm();
    return smooth_ * sum;
  }

  double objective() const { return squared_error() + smoothness_term(); }
  double e_rms() const { return squared_to_e_rms_ * std::sqrt(squared_error()); }

  /// Transforms given the weights: the exact affine least squares.
  void affine_transforms() { transforms_ = detail::solve_transforms(vbar_, poses_, coords_, {}); }

  /// Replaces every transform's linear part by its nearest rotation.
  void project_to_rotations() {
    for (int j = 0; j < H_; ++j)
      for (int p = 0; p < P_; ++p) {
        Eigen::Matrix3d m;
        for (int k = 0; k < 3; ++k)
          for (int c = 0; c < 3; ++c) m(k, c) = transforms_(12 * p + 4 * k + c, j);
        const Eigen::Matrix3d r = nearest_rotation(m);
        for (int k = 0; k < 3; ++k)
          for (int c = 0; c < 3; ++c) transforms_(12 * p + 4 * k + c, j) = r(k, c);
      }
  }

  /// The rigid start: every handle's transforms are the rigid motion (Procrustes, per pose) of the vertices whose
  /// largest weight is that handle's. Step 3's corners are extrapolated points of the flat, far from any rigid
  /// motion, so projecting their transforms onto rotations would start far off; the vertices that a handle
  /// dominates move nearly rigidly with it.
  /// from_weights: the clusters start as every vertex's largest weight; otherwise from H seeds spread out by
  /// farthest-point sampling over the vertices' trajectories (rest and deformed positions), each vertex joining the
  /// nearest seed.
  void rigid_start(int rounds, bool from_weights) {
    std::vector<int> label(n_);
    if (from_weights) {
      for (int i = 0; i < n_; ++i) {
        Eigen::Index j;
        coords_.col(i).maxCoeff(&j);
        label[i] = static_cast<int>(j);
      }
    } else {
      auto distance = [&](int a, int b) {
        return (vbar_.col(a) - vbar_.col(b)).squaredNorm() + (poses_.col(a) - poses_.col(b)).squaredNorm();
      };
      std::vector<double> nearest(n_, std::numeric_limits<double>::infinity());
      std::fill(label.begin(), label.end(), 0);
      int seed = 0;
      for (int j = 0; j < H_; ++j) {
        for (int i = 0; i < n_; ++i) {
          const double dist = distance(i, seed);
          if (dist < nearest[i]) nearest[i] = dist, label[i] = j;
        }
        seed = static_cast<int>(std::max_element(nearest.begin(), nearest.end()) - nearest.begin());
      }
      const int lloyd = 10;
      // Lloyd iterations on the trajectories: centroids, then every vertex to the nearest centroid. Measured on
      // horse-gallop H=30 K=4: the rigid start falls from E_RMS 2.78 to 2.18 with 10 of them, 1.54 → 1.41 after 20
      // passes (30 iterations: no better).
      const int dim = 3 + static_cast<int>(poses_.rows());
      for (int it = 0; it < lloyd; ++it) {
        Eigen::MatrixXd centroids = Eigen::MatrixXd::Zero(dim, H_);
        Eigen::VectorXd counts = Eigen::VectorXd::Zero(H_);
        for (int i = 0; i < n_; ++i) {
          centroids.col(label[i]).head(3) += vbar_.col(i).head<3>();
          centroids.col(label[i]).tail(dim - 3) += poses_.col(i);
          counts(label[i]) += 1;
        }
        for (int j = 0; j < H_; ++j)
          if (counts(j) > 0) centroids.col(j) /= counts(j);
        detail::parallel_blocks(n_, kBlock, [&](int b, int e) {
          Eigen::VectorXd traj(dim);
          for (int i = b; i < e; ++i) {
            traj.head(3) = vbar_.col(i).head<3>();
            traj.tail(dim - 3) = poses_.col(i);
            double best = std::numeric_limits<double>::infinity();
            for (int j = 0; j < H_; ++j) {
              if (counts(j) == 0) continue;
              const double dd = (centroids.col(j) - traj).squaredNorm();
              if (dd < best) best = dd, label[i] = j;
            }
          }
        });
      }
    }
    fit_clusters(label, from_weights);
    // Then a few rounds of k-means with rigid motions (as in Le & Deng 2012): every vertex joins the handle whose
    // motion explains its trajectory best, and every handle's motion is re-fitted to its vertices.
    for (int round = 0; round < rounds; ++round) {
      int changed = 0;
      detail::parallel_blocks(n_, kBlock, [&](int b, int e) {
        for (int i = b; i < e; ++i) {
          double best = std::numeric_limits<double>::infinity();
          int pick = label[i];
          for (int j = 0; j < H_; ++j) {
            double err = 0;
            for (int r = 0; r < 3 * P_ && err < best; ++r) {
              const double d = transforms_.block<4, 1>(4 * r, j).dot(vbar_.col(i)) - poses_(r, i);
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
      if (changed == 0) break;
      fit_clusters(label, false);
    }
    // A handle that no cluster fitted still has Step 3's affine transform (or none): make it a rotation too, so
    // that the rig is rigid whatever weights it gets later.
    project_to_rotations();
    // Hard weights: each vertex fully on its handle (the weight step that follows spreads them).
    coords_.setZero();
    for (int i = 0; i < n_; ++i) coords_(label[i], i) = 1.0;
  }

  /// Every handle's transforms: the rigid motion (Procrustes, per pose) of the vertices labelled with it. A handle
  /// with fewer than 3 vertices cannot fix a rotation: with `fallback` it uses every vertex weighted by W(i,j)²,
  /// otherwise it keeps its transforms.
  void fit_clusters(const std::vector<int>& label, bool fallback) {
    std::vector<std::vector<int>> members(H_);
    for (int i = 0; i < n_; ++i) members[label[i]].push_back(i);
    detail::parallel_blocks(H_, 1, [&](int j, int) {
      const bool few = members[j].size() < 3;
      if (few && !fallback) return;
      for (int p = 0; p < P_; ++p) {
        double sa = 0;
        Eigen::Vector3d sx = Eigen::Vector3d::Zero(), sy = Eigen::Vector3d::Zero();
        Eigen::Matrix3d syx = Eigen::Matrix3d::Zero();
        auto accumulate = [&](int i, double a) {
          const Eigen::Vector3d x = vbar_.col(i).head<3>(), y = poses_.block<3, 1>(3 * p, i);
          sa += a;
          sx += a * x;
          sy += a * y;
          syx += a * y * x.transpose();
        };
        if (few) {
          for (int i = 0; i < n_; ++i) accumulate(i, coords_(j, i) * coords_(j, i));
        } else {
          for (int i : members[j]) accumulate(i, 1.0);
        }
        if (!(sa > 0)) continue;
        const Eigen::Vector3d xbar = sx / sa, ybar = sy / sa;
        const Eigen::Matrix3d rot = nearest_rotation(syx - sa * ybar * xbar.transpose());
        const Eigen::Vector3d t = ybar - rot * xbar;
        for (int k = 0; k < 3; ++k) {
          for (int c = 0; c < 3; ++c) transforms_(12 * p + 4 * k + c, j) = rot(k, c);
          transforms_(12 * p + 4 * k + 3, j) = t(k);
        }
      }
    });
  }

  /// Rigid transforms given the weights: handle by handle, the rotation + translation minimising the error with the
  /// other handles fixed (weighted Procrustes), independently for every pose.
  void rigid_transforms() {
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
    detail::parallel_blocks(P_, 1, [&](int p, int) {
      // target: pose p's positions, rec: its current reconstruction (both 3 by N, contiguous).
      const Eigen::Matrix3Xd target = poses_.middleRows(3 * p, 3);
      Eigen::Matrix3Xd rec = Eigen::Matrix3Xd::Zero(3, n_);
      auto transform = [&](int j) {
        Eigen::Matrix<double, 3, 4> t;
        for (int k = 0; k < 3; ++k)
          for (int c = 0; c < 4; ++c) t(k, c) = transforms_(12 * p + 4 * k + c, j);
        return t;
      };
      // Adds w_i · t v̄_i to rec for every vertex of handle j.
      auto add = [&](int j, const Eigen::Matrix<double, 3, 4>& t) {
        for (size_t u = 0; u < users[j].size(); ++u) {
          const int i = users[j][u];
          rec.col(i).noalias() += user_weights[j][u] * (t * vbar_.col(i));
        }
      };
      for (int j = 0; j < H_; ++j) add(j, transform(j));
      for (int j = 0; j < H_; ++j) {
        if (users[j].empty()) continue;
        const Eigen::Matrix<double, 3, 4> old = transform(j);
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
        const double sw2 = m(3, 3);
        const Eigen::Vector3d xbar = m.block<3, 1>(0, 3) / sw2, rbar = sums.col(3) / sw2;
        const Eigen::Matrix3d cross = sums.leftCols<3>() - sw2 * rbar * xbar.transpose();
        const Eigen::Matrix3d rot = nearest_rotation(cross);
        Eigen::Matrix<double, 3, 4> next;
        next.leftCols<3>() = rot;
        next.col(3) = rbar - rot * xbar;
        add(j, next - old);
        for (int k = 0; k < 3; ++k)
          for (int c = 0; c < 4; ++c) transforms_(12 * p + 4 * k + c, j) = next(k, c);
      }
    });
  }

  /// Weights given the transforms, colour by colour (one colour without smoothness).
  void weights() {
    const detail::VertexSystems systems(transforms_);
    const int K = options_.max_influences;
    for (const std::vector<int>& members : colours_) {
      const int count = static_cast<int>(members.size());
      const bool contiguous = count == n_;
      detail::parallel_blocks(count, kBlock, [&](int b, int e) {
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
            for (int t = graph_.offsets[i]; t < graph_.offsets[i + 1]; ++t)
              l += smooth_ * coords_.col(graph_.neighbors[t]);
          }
          w = coords_.col(i);
          solve_vertex_weights(q, l, K, all, w);
          coords_.col(i) = w;
        }
      });
    }
  }

  /// Rest positions given the weights and transforms: per vertex Σ_p |L_p x + t_p − v'_p|², a 3 by 3 solve.
  void rest_positions() {
    detail::parallel_blocks(n_, kBlock, [&](int b, int e) {
      const Eigen::MatrixXd blended = transforms_ * coords_.middleCols(b, e - b);  // 12P by block
      for (int i = b; i < e; ++i) {
        Eigen::Matrix3d g = Eigen::Matrix3d::Zero();
        Eigen::Vector3d h = Eigen::Vector3d::Zero();
        for (int p = 0; p < P_; ++p) {
          Eigen::Matrix3d lin;
          Eigen::Vector3d trans;
          for (int k = 0; k < 3; ++k) {
            for (int c = 0; c < 3; ++c) lin(k, c) = blended(12 * p + 4 * k + c, i - b);
            trans(k) = blended(12 * p + 4 * k + 3, i - b);
          }
          g += lin.transpose() * lin;
          h += lin.transpose() * (poses_.block<3, 1>(3 * p, i) - trans);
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

  /// Moves the state from `before` (an earlier state of the same problem) past the current one: x ← before +
  /// step·(x − before), then back onto the constraints: rotations (rigid), and every vertex's weights ≥ 0 on its
  /// current support, rescaled to sum to 1 (a vertex whose extrapolated weights vanish keeps its current ones).
  void extrapolate_from(const Refiner& before, double step) {
    transforms_ = before.transforms_ + step * (transforms_ - before.transforms_);
    if (options_.rigid) project_to_rotations();
    detail::parallel_blocks(n_, kBlock, [&](int b, int e) {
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

  void set_max_influences(int k) { options_.max_influences = k; }

  Rig rig(bool with_rest) const {
    Rig r;
    r.weights = coords_.transpose();
    r.transforms = transforms_;
    if (with_rest) r.rest = vbar_.topRows(3).transpose();
    return r;
  }

 private:
  const Eigen::MatrixXd& poses_;
  int n_, P_, H_;
  RefineOptions options_;
  Eigen::MatrixXd transforms_;  // 12P by H
  Eigen::MatrixXd coords_;      // H by N: the weights, one column per vertex
  Eigen::MatrixXd vbar_;        // 4 by N homogeneous rest positions
  double squared_to_e_rms_ = 0, smooth_ = 0;
  Graph graph_;
  std::vector<std::vector<int>> colours_;
};

}  // namespace

Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& m) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d u = svd.matrixU();
  if ((u * svd.matrixV().transpose()).determinant() < 0) u.col(2) = -u.col(2);
  return u * svd.matrixV().transpose();
}

void solve_weights(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& transforms,
                   int max_influences, Eigen::MatrixXd& weights) {
  Animation animation;
  animation.rest = rest;
  animation.poses = poses;
  Rig start;
  start.weights = weights;
  start.transforms = transforms;
  RefineOptions options;
  options.max_influences = max_influences;
  Refiner refiner(animation, start, options);
  refiner.weights();
  weights = refiner.rig(false).weights;
}

RefineResult refine_rig(const Animation& animation, const Rig& start, const RefineOptions& options,
                        const ProgressCallback& progress) {
  const int n = animation.num_vertices(), P = animation.num_poses(), H = start.num_handles();
  if (start.weights.rows() != n || start.transforms.rows() != 12 * P || start.transforms.cols() != H ||
      (start.rest.size() > 0 && (start.rest.rows() != n || start.rest.cols() != 3)))
    throw Error(ErrorCode::InvalidArgument, "refine_rig: the rig does not match the animation's size");
  if (options.max_iterations < 0) throw Error(ErrorCode::InvalidArgument, "the refinement iterations must be ≥ 0");
  if (options.max_influences < 0 || options.max_influences > H)
    throw Error(ErrorCode::InvalidArgument, "--max-influences must be between 1 and the number of handles (" +
                                                std::to_string(H) + "), got " + std::to_string(options.max_influences));
  if (!(options.smoothness >= 0) || !std::isfinite(options.smoothness))
    throw Error(ErrorCode::InvalidArgument, "--smooth must be a finite number ≥ 0");
  if (!(options.relative_tolerance >= 0 && options.relative_tolerance < 1))
    throw Error(ErrorCode::InvalidArgument, "the refinement tolerance must be in [0, 1)");
  if (options.max_iterations == 0 && (options.rigid || options.max_influences > 0 || options.solve_rest))
    throw Error(ErrorCode::InvalidArgument,
                "--rigid, --max-influences and --solve-rest work inside the refinement; do not turn it off");

  const auto started = std::chrono::steady_clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count(); };
  const int K = options.max_influences;
  const bool limited = K > 0 && K < H;
  // With a limit K, the handles are first placed without it (see RefineOptions::max_influences).
  RefineOptions unlimited = options;
  unlimited.max_influences = 0;
  auto refiner = std::make_unique<Refiner>(animation, start, limited ? unlimited : options);
  RefineResult result;
  bool stop = false;
  auto report = [&](const std::string& message, int iteration) {
    if (progress && !progress(Progress{"refine", message, iteration, refiner->e_rms(), seconds()})) stop = true;
  };

  // The start: with rigid, the given rig made rigid.
  if (options.rigid) {
    // Three starts, keep the best: rigid motions of clusters (good when Step 3's corners are far from rigid, as on
    // real data) seeded by the largest weights or spread over the trajectories, and the nearest rotations of Step 3's
    // own transforms (exact when the animation is rigid and Step 3 found the true simplex).
    auto polar = std::make_unique<Refiner>(*refiner);
    polar->project_to_rotations();
    polar->rigid_transforms();
    polar->weights();
    auto spread = std::make_unique<Refiner>(*refiner);
    spread->rigid_start(options.cluster_rounds, false);
    spread->weights();
    refiner->rigid_start(options.cluster_rounds, true);
    refiner->weights();
    if (spread->objective() < refiner->objective()) refiner = std::move(spread);
    if (polar->objective() < refiner->objective()) refiner = std::move(polar);
  }

  // Passes until convergence, `budget` of them at most, each one also tried extrapolated: the state moved on along
  // the pass's own change, x + step·(x_pass − x), kept when its objective is lower than the pass's (as in Step 2;
  // measured on horse-gallop H=30 rigid K=4 after 50 limited passes: 1.165 against 1.172 without). Returns the passes
  // run.
  double step = 1.2;
  auto run_passes = [&](int budget, std::vector<double>& history, bool extrapolate, const char* name, int first) {
    double current = refiner->objective();
    history.push_back(current);
    int passes = 0;
    for (int it = 1; it <= budget && !stop; ++it) {
      auto before = std::make_unique<Refiner>(*refiner);
      if (options.rigid)
        refiner->rigid_transforms();
      else
        refiner->affine_transforms();
      refiner->weights();
      if (options.solve_rest) refiner->rest_positions();
      double next = refiner->objective();
      if (extrapolate) {
        auto longer = std::make_unique<Refiner>(*refiner);
        longer->extrapolate_from(*before, step);
        const double tried = longer->objective();
        if (tried < next) {
          refiner = std::move(longer);
          next = tried;
          step = std::min(step * 1.5, 8.0);
        } else {
          step = std::max(step / 2, 1.05);
        }
      }
      passes = it;
      if (!(next <= current)) {  // rounding can make a converged pass a hair worse: keep the better state
        refiner = std::move(before);
        history.push_back(current);  // one entry per pass, as RefineResult::history promises
        break;
      }
      history.push_back(next);
      report(std::string(name) + std::to_string(first + it), first + it);
      const bool converged = current - next <= options.relative_tolerance * next;
      current = next;
      if (converged) break;
    }
    return passes;
  };
  report("start", 0);
  int passes = 0;
  if (limited) {
    passes = run_passes(options.max_iterations / 2, result.placement_history, false, "placing the handles: pass ", 0);
    // Then the limit, from the better of two starts: the current transforms, and rigid motions re-fitted to the
    // clusters of the vertices' largest weights. Measured on horse-gallop H=30 K=4: rigid, after 20 placement passes,
    // E_RMS 2.27 against 2.49 at the start and 1.23 after 30 more passes; affine (whose dense transforms are Step 3's
    // extrapolated corners), 1.10 against 3.0 after 100 passes.
    auto kept = std::make_unique<Refiner>(*refiner);
    kept->set_max_influences(K);
    kept->weights();
    refiner->set_max_influences(K);
    refiner->rigid_start(0, true);
    refiner->weights();
    if (kept->objective() <= refiner->objective()) refiner = std::move(kept);
    report("at most " + std::to_string(K) + " influences", passes);
  }
  passes += run_passes(options.max_iterations - passes, result.history, true, "pass ", passes);
  result.iterations = passes;
  result.stopped_early = stop;
  result.rig = refiner->rig(options.solve_rest);
  return result;
}

}  // namespace hyperskin
