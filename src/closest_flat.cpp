#include <hyperskin/closest_flat.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <numeric>
#include <random>

#include "detail/lane_cholesky.h"
#include "detail/parallel.h"
#include "detail/sampling.h"
#include "detail/skinning_systems.h"

namespace hyperskin {
namespace {

constexpr int kBlock = detail::kVertexBlock;
constexpr int kLanes = detail::kLanes;
/// Coarse to fine: each coarse level has 1/kCoarseRatio of the vertices of the level above it (and at least
/// ClosestFlatOptions::subsample_vertices), so a huge mesh goes through several levels (200 000 → 20 000 → 2000).
constexpr int kCoarseRatio = 10;

/// Top `rank` principal directions (12P by rank, orthonormal columns) of the columns of `data` (12P by n, already
/// centred), by randomized subspace iteration (Halko, Martinsson, Tropp 2011) with a fixed seed.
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
    detail::parallel_blocks(dim, 64,
                            [&](int b, int e) { y.middleRows(b, e - b).noalias() = data.middleRows(b, e - b) * x; });
    return y;
  };
  auto times_data_t = [&](const Eigen::MatrixXd& y) {  // dataᵀ (n by dim) · y (dim by w)
    Eigen::MatrixXd x(n, y.cols());
    detail::parallel_blocks(
        n, kBlock, [&](int b, int e) { x.middleRows(b, e - b).noalias() = data.middleCols(b, e - b).transpose() * y; });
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

/// The solver: everything that is reused across iterations is precomputed in the constructor.
class FlatSolver {
 public:
  FlatSolver(const Animation& animation, int handles)
      : poses_(animation.poses), n_(animation.num_vertices()), rows_(3 * animation.num_poses()), h_(handles) {
    vbar_.resize(4, n_);
    vbar_.topRows(3) = animation.rest.transpose();
    vbar_.row(3).setOnes();
    target_norms_ = poses_.colwise().squaredNorm().transpose();
  }

  /// What one local step yields for a flat.
  struct State {
    Eigen::MatrixXd flat;    // 12P by H, normalised
    Eigen::MatrixXd coords;  // H by N
    Eigen::VectorXd errors;  // N unweighted squared errors
    Eigen::VectorXd omega;   // N vertex weights of the global step
    double objective = 0;    // Σ ω f / Σ ω
    double error = 0;        // Σ f
    bool weighted = false;   // omega is not all ones
  };

  /// Local step: optimal z_i of every vertex for `flat`, its squared error and (if weighted) ω_i = λ_min(Q_i).
  State evaluate(const Eigen::MatrixXd& flat, bool weighted) const {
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

  /// Global step: the W minimising Σ ω_i |V̄_i W z_i − v'_i|² for s's z and ω (not normalised).
  Eigen::MatrixXd global_step(const State& s) const {
    return detail::solve_transforms(vbar_, poses_, s.coords, s.weighted ? s.omega : Eigen::VectorXd());
  }

  /// The global step's normal equations for fixed coords (TransformSystem; its gradient is the energy's gradient).
  detail::TransformSystem system(const State& s) const {
    return detail::transform_system(vbar_, poses_, s.coords, s.weighted ? s.omega : Eigen::VectorXd());
  }

  /// Moves every column to unit distance from the columns' centroid (same affine hull, better conditioning).
  static void normalize(Eigen::MatrixXd& flat) {
    if (flat.cols() < 2) return;
    const Eigen::VectorXd centroid = flat.rowwise().mean();
    for (int j = 0; j < flat.cols(); ++j) {
      const double len = (flat.col(j) - centroid).norm();
      if (len > 0) flat.col(j) = centroid + (flat.col(j) - centroid) / len;
    }
  }

  double target_energy() const { return target_norms_.sum(); }

 private:
  void local_step(const Eigen::MatrixXd& flat, bool weighted, Eigen::MatrixXd& coords, Eigen::VectorXd& errors,
                  Eigen::VectorXd& omega) const {
    const int H = h_;
    const detail::VertexSystems systems(flat);
    detail::parallel_blocks(n_, kBlock, [&](int b, int e) {
      // Per-thread buffers, kept from block to block; vertex index innermost (see lane_cholesky.h).
      thread_local Eigen::MatrixXd products, l;
      const int count = e - b, rows = (count + kLanes - 1) / kLanes * kLanes;  // padded to whole groups of lanes
      systems.lane_inputs(vbar_, poses_, b, e, rows, products, l);
      // One group of kLanes vertices at a time, each group's systems contiguous (see lane_cholesky.h).
      Eigen::Matrix<double, kLanes, Eigen::Dynamic> q(kLanes, H * H), u(kLanes, H), v(kLanes, H), probe;
      Eigen::Array<double, kLanes, 1> ridge;
      for (int g = 0; g < rows; g += kLanes) {
        systems.lane_matrices(products, g, q.data());
        // min zᵀQz − 2ℓᵀz s.t. 1ᵀz = 1: z = Q⁻¹(ℓ − λ1). A tiny ridge keeps a singular Q (3P < H, or a vertex that
        // the flat cannot tell apart) solvable; it picks the minimum-norm-like answer there.
        ridge.setZero();
        for (int k = 0; k < H; ++k) ridge += q.col(k * H + k).array();
        ridge = 1e-12 * ridge / H + 1e-300;
        for (int k = 0; k < H; ++k) q.col(k * H + k).array() += ridge;
        u = l.middleRows(g, kLanes);  // becomes Q⁻¹ℓ
        v.setOnes();                  // becomes Q⁻¹1
        detail::lane_cholesky(H, kLanes, q.data(), ridge.data());
        detail::lane_solve2(H, kLanes, q.data(), u.data(), v.data());
        const int n = std::min(kLanes, count - g);  // real (not padding) lanes
        if (weighted) {
          // ω_i = λ_min(Q_i) by power iteration on Q_i⁻¹ (a weight needs no more precision, and a full eigenvalue
          // solve per vertex would cost more than the rest of the iteration). A fixed start vector, not orthogonal
          // to anything special.
          probe.resize(kLanes, H);
          for (int k = 0; k < H; ++k) probe.col(k).setConstant(1.0 + 0.5 * std::sin(1.7 * k + 0.3));
          for (int it = 0; it <= 8; ++it) {
            probe.array().colwise() /= probe.rowwise().norm().array();
            detail::lane_solve2(H, kLanes, q.data(), probe.data(), probe.data());
          }
          omega.segment(b + g, n) = (probe.rowwise().norm().array().inverse() - ridge).cwiseMax(0.0).head(n).matrix();
        }
        const Eigen::Array<double, kLanes, 1> lambda = (u.rowwise().sum().array() - 1.0) / v.rowwise().sum().array();
        u -= lambda.matrix().asDiagonal() * v;  // z, one row per vertex
        coords.middleCols(b + g, n) = u.topRows(n).transpose();
        // f = zᵀQz − 2ℓᵀz + |v'|², where (Q + εI) z = ℓ − λ1 and 1ᵀz = 1 give zᵀQz = ℓᵀz − λ − ε|z|².
        const Eigen::Array<double, kLanes, 1> f = -(l.middleRows(g, kLanes).array() * u.array()).rowwise().sum() -
                                                  lambda - ridge * u.rowwise().squaredNorm().array();
        errors.segment(b + g, n) = (target_norms_.segment(b + g, n).array() + f.head(n)).cwiseMax(0.0).matrix();
      }
    });
  }

  const Eigen::MatrixXd& poses_;  // 3P by N
  int n_, rows_, h_;              // N, 3P, H
  Eigen::MatrixXd vbar_;          // 4 by N homogeneous rest positions
  Eigen::VectorXd target_norms_;  // N: |v'_i|²
};

/// Anderson acceleration (type II; Walker and Ni 2011) of the fixed-point map x ↦ g(x), here one global step plus
/// normalisation. From the last `depth` pairs (x_k, g(x_k)) it proposes g_k − ΔG θ with θ minimising
/// |f_k − ΔF θ| (f = g(x) − x); the caller keeps the proposal only if it lowers the energy (Peng et al. 2018).
class Anderson {
 public:
  explicit Anderson(int depth) : depth_(depth) {}

  /// The accelerated point after x ↦ g, or an empty matrix while there is no history yet.
  Eigen::MatrixXd propose(const Eigen::MatrixXd& x, const Eigen::MatrixXd& g) {
    const Eigen::Map<const Eigen::VectorXd> gv(g.data(), g.size());
    Eigen::VectorXd f = gv - Eigen::Map<const Eigen::VectorXd>(x.data(), x.size());
    if (last_g_.size() == gv.size()) {
      dg_.push_back(gv - last_g_);
      df_.push_back(f - last_f_);
      if (static_cast<int>(dg_.size()) > depth_) dg_.erase(dg_.begin()), df_.erase(df_.begin());
    }
    last_g_ = gv;
    last_f_ = f;
    if (dg_.empty()) return {};
    const int m = static_cast<int>(df_.size());
    Eigen::MatrixXd normal(m, m);
    Eigen::VectorXd rhs(m);
    for (int a = 0; a < m; ++a) {
      rhs(a) = df_[a].dot(f);
      for (int b = 0; b <= a; ++b) normal(a, b) = normal(b, a) = df_[a].dot(df_[b]);
    }
    normal.diagonal().array() += 1e-10 * normal.diagonal().maxCoeff() + 1e-300;
    const Eigen::VectorXd theta = normal.ldlt().solve(rhs);
    Eigen::VectorXd out = gv;
    for (int a = 0; a < m; ++a) out -= theta(a) * dg_[a];
    if (!out.allFinite()) return {};
    return Eigen::Map<const Eigen::MatrixXd>(out.data(), g.rows(), g.cols());
  }

  /// Forget the differences (after a rejected proposal); the last pair stays as the start of the new history.
  void restart() { dg_.clear(), df_.clear(); }

 private:
  int depth_;
  std::vector<Eigen::VectorXd> dg_, df_;
  Eigen::VectorXd last_g_, last_f_;
};

/// Limited-memory BFGS (Nocedal 1980; Nocedal and Wright 2006, algorithm 7.4) on the variable-projection energy
/// E(W) = Σ_i min_z |V̄_i W z − v'_i|² (1ᵀz = 1), in the stacked layout x of TransformSystem.
/// - Gradient: 2(S x − B), with S and B the global step's normal equations at x's optimal coordinates (by the
///   envelope theorem the coordinates' own change does not enter), so it costs one global-step assembly.
/// - Initial inverse Hessian: γ (2S)⁻¹, γ from the newest pair (Nocedal and Wright's scaling, measured against this
///   metric). With no history the direction is exactly the global step: this is the alternation with curvature
///   learned from the last `memory` iterations, which the alternation's block-diagonal S misses wherever z and W
///   are strongly coupled (few poses: cat-poses H=25's coarse level reaches E_RMS 0.080 in about 50 iterations
///   instead of 240).
/// - Line search: the unit step, halved up to twice, kept on sufficient decrease (Armijo, 10⁻⁴); it is almost always
///   the unit step. Otherwise the history restarts with a plain global step, which never raises the energy.
/// Unweighted energy only (ω = 1): the authors' weights depend on W, so the weighted phase uses the alternation.
class Lbfgs {
 public:
  Lbfgs(const FlatSolver& solver, int memory, bool normalize)
      : solver_(solver), memory_(memory), normalize_(normalize) {}

  /// One iteration from s, which must be the state that the previous call returned (or a fresh start); the result
  /// is never worse than s.
  FlatSolver::State iterate(const FlatSolver::State& s) {
    const Eigen::MatrixXd x = detail::stacked_transforms(s.flat);
    const detail::TransformSystem system = solver_.system(s);
    const Eigen::LLT<Eigen::MatrixXd> llt(system.lhs);
    const Eigen::MatrixXd g = 2.0 * (system.lhs * x - system.rhs);
    if (have_last_) {  // the newest pair, kept if it has positive curvature (else BFGS would lose definiteness)
      Eigen::MatrixXd sv = x - last_x_, yv = g - last_g_;
      const double sy = dot(sv, yv);
      if (sy > 1e-12 * sv.norm() * yv.norm()) {
        s_.push_back(std::move(sv)), y_.push_back(std::move(yv)), rho_.push_back(1.0 / sy);
        if (static_cast<int>(s_.size()) > memory_) s_.erase(s_.begin()), y_.erase(y_.begin()), rho_.erase(rho_.begin());
      }
    }
    last_x_ = x, last_g_ = g, have_last_ = true;
    // Two-loop recursion: r = H g, with H₀ = γ (2S)⁻¹; the direction is −r.
    const int m = static_cast<int>(s_.size());
    Eigen::MatrixXd r = g;
    std::vector<double> alpha(m);
    for (int k = m - 1; k >= 0; --k) {
      alpha[k] = rho_[k] * dot(s_[k], r);
      r -= alpha[k] * y_[k];
    }
    const double gamma = m > 0 ? 1.0 / (rho_[m - 1] * dot(y_[m - 1], 0.5 * llt.solve(y_[m - 1]))) : 1.0;
    r = (0.5 * gamma) * llt.solve(r);
    for (int k = 0; k < m; ++k) r += (alpha[k] - rho_[k] * dot(y_[k], r)) * s_[k];
    const double slope = -dot(g, r);  // directional derivative along −r
    if (m > 0 && slope < 0) {
      double step = 1.0;
      for (int tries = 0; tries < 3; ++tries, step *= 0.5) {
        FlatSolver::State trial = solver_.evaluate(detail::unstacked_transforms(x - step * r), false);
        if (trial.error <= s.error + 1e-4 * step * slope) return trial;
      }
    }
    // The plain global step; the history restarts from it.
    s_.clear(), y_.clear(), rho_.clear();
    Eigen::MatrixXd next = detail::unstacked_transforms(llt.solve(system.rhs));
    if (normalize_ && m > 0) {  // re-condition the flat's points; it moves x along the gauge, so no pair across it
      FlatSolver::normalize(next);
      have_last_ = false;
    }
    return solver_.evaluate(next, false);
  }

 private:
  static double dot(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a.array() * b.array()).sum(); }

  const FlatSolver& solver_;
  int memory_;
  bool normalize_;
  std::vector<Eigen::MatrixXd> s_, y_;  // the last `memory` steps x_{k+1} − x_k and gradient changes
  std::vector<double> rho_;             // 1 / (sᵀy)
  Eigen::MatrixXd last_x_, last_g_;
  bool have_last_ = false;
};

/// The PCA start from the `count` vertices with the lowest Step-1 residual.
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

}  // namespace

void project_onto_flat(const Animation& animation, const Eigen::MatrixXd& flat, Eigen::MatrixXd& coords,
                       Eigen::VectorXd& errors) {
  FlatSolver solver(animation, static_cast<int>(flat.cols()));
  FlatSolver::State s = solver.evaluate(flat, false);
  coords = std::move(s.coords);
  errors = std::move(s.errors);
}

std::vector<int> coarse_vertices(int num_vertices, int num_poses, int count, int handles) {
  std::vector<int> picked;
  if (count <= 0) return picked;
  // The coarse level must determine the flat, not just fit its own vertices: its vertices' equations left over after
  // their own coordinates (3P − (H − 1) each) should outnumber the flat's 12P·H unknowns several times. With few
  // poses that takes more than `count` vertices (cat-poses, 9 poses and H = 25: 3 equations left per vertex, so
  // 3600 vertices; at 2000 the coarse flat gave E_RMS 0.082 on its own vertices but 0.121 on all of them).
  const long long spare = 3LL * num_poses - (handles - 1);
  if (spare <= 0) return picked;
  const long long needed = 4LL * 12 * num_poses * handles / spare;
  count = static_cast<int>(std::min<long long>(std::max<long long>(count, needed), num_vertices));
  if (num_vertices <= 2 * count || count < 20 * handles) return picked;
  count = std::max(count, num_vertices / kCoarseRatio);  // a level has at most kCoarseRatio times the next one's
  return detail::stratified_sample(num_vertices, count);
}

ClosestFlatResult fit_closest_flat(const Animation& animation, const Eigen::MatrixXd& vertex_transforms,
                                   const Eigen::VectorXd& vertex_errors, int handles, const ClosestFlatOptions& options,
                                   const ProgressCallback& progress) {
  const int n = animation.num_vertices(), P = animation.num_poses();
  if (handles < 1) throw Error(ErrorCode::InvalidArgument, "the number of handles must be at least 1");
  const std::vector<int> picked = coarse_vertices(n, P, options.subsample_vertices, handles);
  const bool coarse_only = !picked.empty() && vertex_transforms.cols() == static_cast<Eigen::Index>(picked.size());
  if (vertex_transforms.rows() != 12 * P || (vertex_transforms.cols() != n && !coarse_only) ||
      vertex_errors.size() != vertex_transforms.cols())
    throw Error(ErrorCode::InvalidArgument, "vertex transforms do not match the animation");
  if (options.lbfgs_memory < 0 || options.anderson_depth < 0)
    throw Error(ErrorCode::InvalidArgument, "lbfgs_memory and anderson_depth must not be negative");
  if (options.start_fraction < 0 || options.start_fraction > 1)
    throw Error(ErrorCode::InvalidArgument, "start_fraction must be in [0, 1]");

  const auto started = std::chrono::steady_clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count(); };
  const double diag = (animation.rest.colwise().maxCoeff() - animation.rest.colwise().minCoeff()).norm();
  auto e_rms = [&](double squared) { return 1000.0 * std::sqrt(squared / (3.0 * n * P)) * 2.0 / diag; };

  FlatSolver solver(animation, handles);
  ClosestFlatResult result;
  bool stop = false;
  auto report = [&](const std::string& message, int iteration, double squared) {
    if (progress && !progress(Progress{"closest_flat", message, iteration, e_rms(squared), seconds()})) stop = true;
  };

  // Vertices by increasing Step-1 residual.
  std::vector<int> order(vertex_errors.size());  // (used by the PCA start, where there is one per vertex)
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return vertex_errors(a) < vertex_errors(b); });

  // One iteration: L-BFGS on the unweighted energy, or else the global step, optionally extrapolated, then the
  // local step at the new flat.
  double step = 2.0;
  Anderson anderson(options.anderson_depth);
  auto iterate = [&](const FlatSolver::State& s, bool weighted, Lbfgs& lbfgs) {
    if (options.lbfgs_memory > 0 && !weighted) return lbfgs.iterate(s);
    const Eigen::MatrixXd next = solver.global_step(s);
    if (options.anderson_depth > 0) {
      Eigen::MatrixXd plain = next;
      if (options.normalize_columns) FlatSolver::normalize(plain);
      Eigen::MatrixXd accelerated = anderson.propose(s.flat, plain);
      if (accelerated.size() > 0) {
        if (options.normalize_columns) FlatSolver::normalize(accelerated);
        FlatSolver::State tried = solver.evaluate(accelerated, weighted);
        if (tried.objective < s.objective) return tried;
        anderson.restart();
      }
      return solver.evaluate(plain, weighted);
    }
    if (options.extrapolate) {
      Eigen::MatrixXd longer = s.flat + step * (next - s.flat);
      if (options.normalize_columns) FlatSolver::normalize(longer);
      FlatSolver::State tried = solver.evaluate(longer, weighted);
      if (tried.objective < s.objective) {
        step = std::min(step * 1.5, 64.0);
        return tried;
      }
      step = std::max(step / 2, 1.5);
    }
    Eigen::MatrixXd plain = next;
    if (options.normalize_columns) FlatSolver::normalize(plain);
    return solver.evaluate(plain, weighted);
  };

  FlatSolver::State best;
  double best_fraction = 0;
  if (!picked.empty()) {
    // Coarse to fine: converge on a spread subset of the vertices first (the flat depends on the shape of the whole
    // cloud of transforms, which a few thousand vertices already show), then finish on all of them from there.
    const int coarse_count = static_cast<int>(picked.size());
    Animation sub;
    sub.rest.resize(coarse_count, 3);
    sub.poses.resize(animation.poses.rows(), coarse_count);
    Eigen::MatrixXd sub_transforms(vertex_transforms.rows(), coarse_count);
    Eigen::VectorXd sub_errors(coarse_count);
    for (int k = 0; k < coarse_count; ++k) {
      sub.rest.row(k) = animation.rest.row(picked[k]);
      sub.poses.col(k) = animation.poses.col(picked[k]);
      sub_transforms.col(k) = vertex_transforms.col(coarse_only ? k : picked[k]);
      sub_errors(k) = vertex_errors(coarse_only ? k : picked[k]);
    }
    ClosestFlatOptions coarse_options = options;  // the coarse level has its own coarse level if it is large enough
    auto coarse_progress = [&](const Progress& event) {
      Progress e = event;
      e.message = "coarse (" + std::to_string(coarse_count) + " vertices) " + e.message;
      e.seconds = seconds();
      const bool go = !progress || progress(e);
      if (!go) stop = true;
      return go;
    };
    const ClosestFlatResult coarse =
        fit_closest_flat(sub, sub_transforms, sub_errors, handles, coarse_options, coarse_progress);
    result.coarse_iterations = coarse.iterations;
    if (coarse.flat.allFinite()) {
      best = solver.evaluate(coarse.flat, options.weight_by_min_singular);
    } else {  // a safety net: start from the coarse vertices' PCA instead
      std::vector<int> sub_order(coarse_count);
      std::iota(sub_order.begin(), sub_order.end(), 0);
      std::stable_sort(sub_order.begin(), sub_order.end(), [&](int a, int b) { return sub_errors(a) < sub_errors(b); });
      best = solver.evaluate(
          pca_start(sub_transforms, sub_order, std::max(coarse_count / 2, std::min(coarse_count, handles)), handles),
          options.weight_by_min_singular);
    }
    best_fraction = coarse.start_fraction;
    report("coarse flat on all vertices", -1, best.error);
  } else {
    // Start: PCA of the best-fitted fraction of the vertices; automatic = the best of several after a few iterations.
    std::vector<double> fractions = {options.start_fraction};
    if (options.start_fraction == 0) fractions = {0.25, 0.5, 0.75};
    for (double fraction : fractions) {
      if (stop && best.flat.size() > 0) break;
      const int count = std::clamp(static_cast<int>(std::ceil(fraction * n)), std::min(n, handles), n);
      FlatSolver::State s =
          solver.evaluate(pca_start(vertex_transforms, order, count, handles), options.weight_by_min_singular);
      step = 2.0;
      Lbfgs lbfgs(solver, options.lbfgs_memory, options.normalize_columns);
      const int trials = fractions.size() > 1 ? options.start_trial_iterations : 0;
      for (int it = 0; it < trials; ++it) s = iterate(s, options.weight_by_min_singular, lbfgs);
      report("start from the best " + std::to_string(static_cast<int>(std::lround(fraction * 100))) + "% of vertices",
             -1, s.error);
      if (best.flat.size() == 0 || s.error < best.error) {
        best = std::move(s);
        best_fraction = fraction;
      }
    }
  }
  result.start_fraction = best_fraction;

  // The main iteration: weighted phase (if enabled), then the unweighted phase, each until it stalls.
  FlatSolver::State current = std::move(best);
  FlatSolver::State best_unweighted = current;
  // An exact fit: below this the energy is rounding noise (the local step evaluates it as zᵀQz − 2ℓᵀz + |v'|²).
  const double floor = 1e-15 * solver.target_energy();
  std::vector<bool> phases;
  if (options.weight_by_min_singular) phases.push_back(true);
  if (!options.weight_by_min_singular || options.unweighted_finish) phases.push_back(false);
  int iteration = 0;
  for (bool weighted : phases) {
    if (!weighted && current.omega.minCoeff() != 1.0) current = solver.evaluate(current.flat, false);
    std::vector<double> objectives = {current.objective};
    step = 2.0;
    Lbfgs lbfgs(solver, options.lbfgs_memory, options.normalize_columns);
    while (iteration < options.max_iterations && !stop && current.error > floor) {
      current = iterate(current, weighted, lbfgs);
      ++iteration;
      objectives.push_back(current.objective);
      result.history.push_back(current.error);
      if (current.error < best_unweighted.error) best_unweighted = current;
      const std::string phase = options.weight_by_min_singular ? (weighted ? "weighted " : "unweighted ") : "";
      report(phase + "iteration " + std::to_string(iteration), iteration, current.error);
      const int k = static_cast<int>(objectives.size()) - 1;
      if (k >= options.tolerance_window &&
          objectives[k - options.tolerance_window] - objectives[k] < options.relative_tolerance * objectives[k])
        break;
    }
  }
  result.stopped_early = stop;
  result.iterations = iteration;

  // The flat with the lowest plain error seen, with every vertex projected onto it.
  FlatSolver::State final_state = solver.evaluate(best_unweighted.flat, false);
  result.flat = std::move(final_state.flat);
  result.coords = std::move(final_state.coords);
  result.squared_error = final_state.error;
  return result;
}

}  // namespace hyperskin
