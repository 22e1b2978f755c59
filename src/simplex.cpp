#include <hyperskin/simplex.h>

#include <ClpSimplex.hpp>
#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <numeric>

#include "detail/sampling.h"

namespace hyperskin {
namespace {

/// Moves every facet of the simplex X out just far enough that all points are inside:
/// X ← (X + δ e_lastᵀ) / (1 + Σδ) with δ_j = max(0, −min_i w_ij). Keeps 1ᵀX = e_lastᵀ.
/// @param[in,out] x    (d+1) by (d+1) barycentric map
/// @param[in]     hom  (d+1) by N homogeneous points [u; 1]
void enclose(Eigen::MatrixXd& x, const Eigen::MatrixXd& hom) {
  const Eigen::VectorXd lowest = (x * hom).rowwise().minCoeff();
  const Eigen::VectorXd delta = (-lowest).cwiseMax(0.0);
  if (delta.maxCoeff() <= 0) return;
  x.col(x.cols() - 1) += delta;
  x /= 1.0 + delta.sum();
}

/// Start: the successive projection algorithm picks d+1 extreme points; their simplex, grown to enclose every point.
Eigen::MatrixXd initial_simplex(const Eigen::MatrixXd& hom) {
  const int m = static_cast<int>(hom.rows());
  Eigen::MatrixXd residual = hom;
  Eigen::MatrixXd corners(m, m);
  for (int k = 0; k < m; ++k) {
    Eigen::Index best;
    residual.colwise().squaredNorm().maxCoeff(&best);
    corners.col(k) = hom.col(best);
    const Eigen::VectorXd dir = residual.col(best).normalized();
    residual -= dir * (dir.transpose() * residual);
  }
  Eigen::FullPivLU<Eigen::MatrixXd> lu(corners);
  if (!lu.isInvertible())
    throw Error(ErrorCode::InvalidInput, "the points do not span their space (degenerate simplex)");
  Eigen::MatrixXd x = lu.inverse();
  enclose(x, hom);
  return x;
}

/// The row LPs with COIN-OR Clp: maximise cᵀy over y ∈ R^m subject to a box around a feasible point and the rows
/// that add() brings in (the interface of DenseRowLp, for cutting_planes).
class ClpRowLp {
 public:
  ClpRowLp(const Eigen::VectorXd& objective, const Eigen::VectorXd& centre, double radius)
      : m_(static_cast<int>(objective.size())), centre_(centre) {
    lp_.setLogLevel(0);
    lp_.setPrimalTolerance(1e-10);
    std::vector<double> col_lo(m_), col_hi(m_), obj(objective.data(), objective.data() + m_);
    for (int k = 0; k < m_; ++k) col_lo[k] = centre(k) - radius, col_hi[k] = centre(k) + radius;
    std::vector<CoinBigIndex> starts(m_ + 1, 0);
    lp_.loadProblem(m_, 0, starts.data(), nullptr, nullptr, col_lo.data(), col_hi.data(), obj.data(), nullptr,
                    nullptr);
    lp_.setOptimizationDirection(-1);  // Clp: 1 minimises, −1 maximises
  }

  /// Adds 0 ≤ hom.col(i)ᵀy ≤ upper(i) for every listed point, in one batch.
  void add(const Eigen::MatrixXd& hom, const Eigen::VectorXd& upper, const std::vector<int>& points) {
    std::vector<double> lo(points.size(), 0.0), hi, values;
    std::vector<int> columns;
    std::vector<CoinBigIndex> row_starts = {0};
    for (int i : points) {
      hi.push_back(upper(i));
      for (int k = 0; k < m_; ++k) columns.push_back(k), values.push_back(hom(k, i));
      row_starts.push_back(static_cast<CoinBigIndex>(columns.size()));
    }
    lp_.addRows(static_cast<int>(lo.size()), lo.data(), hi.data(), row_starts.data(), columns.data(), values.data());
  }

  void set_radius(double radius) {
    for (int k = 0; k < m_; ++k) lp_.setColumnBounds(k, centre_(k) - radius, centre_(k) + radius);
  }

  bool solve() {
    lp_.dual();
    return lp_.status() == 0;
  }

  Eigen::VectorXd solution() const { return Eigen::Map<const Eigen::VectorXd>(lp_.getColSolution(), m_); }

 private:
  ClpSimplex lp_;
  int m_;
  Eigen::VectorXd centre_;
};

/// A dense dual simplex method for the row LPs: maximise cᵀy over y ∈ R^m subject to lo_k ≤ g_kᵀy ≤ hi_k, where the
/// first m constraints are a box around a feasible point. m is small (H) and the constraints are few (a working set),
/// so the basis is kept as the explicit inverse of the m by m matrix of its m active constraints: one iteration is
/// O(m² + m·K) for K constraints, where Clp's general sparse machinery cost about 36 µs per iteration on these LPs
/// (horse-gallop H=30: 1.3 of Step 3's 1.5 s). Starting from the box, every basis is dual feasible; each iteration
/// brings in the most violated constraint (dual simplex), so constraints added later keep the basis dual feasible and
/// the solve continues where it stopped (cutting planes).
class DenseRowLp {
 public:
  /// @param[in] objective  c (m)
  /// @param[in] centre     the box centre (a feasible point), radius its half-width
  DenseRowLp(const Eigen::VectorXd& objective, const Eigen::VectorXd& centre, double radius)
      : m_(static_cast<int>(objective.size())), c_(objective), centre_(centre) {
    g_.resize(m_, 4 * m_ + 64);
    for (int k = 0; k < m_; ++k) {
      Eigen::VectorXd e = Eigen::VectorXd::Unit(m_, k);
      add(e.data(), centre(k) - radius, centre(k) + radius);
    }
    basic_.resize(m_);
    upper_side_.assign(m_, 0);
    for (int k = 0; k < m_; ++k) {
      basic_[k] = k;
      in_basis_[k] = 1;
      upper_side_[k] = c_(k) > 0;
    }
    refactor();
  }

  /// Adds 0 ≤ hom.col(i)ᵀy ≤ upper(i) for every listed point.
  void add(const Eigen::MatrixXd& hom, const Eigen::VectorXd& upper, const std::vector<int>& points) {
    for (int i : points) add(hom.col(i).data(), 0.0, upper(i));
  }

  /// Adds the constraint lo ≤ gᵀy ≤ hi (g: m values).
  void add(const double* g, double lo, double hi) {
    if (count_ == g_.cols()) g_.conservativeResize(Eigen::NoChange, 2 * g_.cols());
    g_.col(count_) = Eigen::Map<const Eigen::VectorXd>(g, m_);
    lo_.push_back(lo);
    hi_.push_back(hi);
    norm_.push_back(std::max(g_.col(count_).norm(), 1e-300));
    in_basis_.push_back(0);
    ++count_;
  }

  /// Moves the box (the first m constraints) to half-width `radius` around the centre.
  void set_radius(double radius) {
    for (int k = 0; k < m_; ++k) lo_[k] = centre_(k) - radius, hi_[k] = centre_(k) + radius;
    update_primal();  // box constraints in the basis move the vertex
  }

  /// Dual simplex iterations until every constraint holds (to 1e-11 of its normal's length). False if it fails (no
  /// limiting multiplier: the constraints look infeasible, which rounding alone can cause, or too many iterations).
  bool solve() {
    const double tolerance = 1e-11;
    for (int iteration = 0; iteration < 20 * m_ + 2 * count_ + 100; ++iteration) {
      if (++since_refactor_ >= 50) refactor();
      const Eigen::VectorXd values = g_.leftCols(count_).transpose() * y_;
      int enter = -1;
      double worst = tolerance;
      for (int k = 0; k < count_; ++k) {
        if (in_basis_[k]) continue;
        const double v = std::max(lo_[k] - values(k), values(k) - hi_[k]) / norm_[k];
        if (v > worst) worst = v, enter = k;
      }
      if (enter < 0) return true;
      const bool to_upper = values(enter) > hi_[enter];
      const double sigma = to_upper ? 1.0 : -1.0;
      const Eigen::VectorXd alpha = binv_.transpose() * g_.col(enter);  // g_enter = G_Bᵀ α
      // Ratio test on the multipliers μ_p = ±λ_p ≥ 0 (sign by the bound each basic constraint is at), with Harris's
      // two passes: the largest pivot among the (nearly) first multipliers to reach zero.
      auto mu = [&](int p) { return upper_side_[p] ? lambda_(p) : -lambda_(p); };
      auto rate = [&](int p) { return sigma * alpha(p) * (upper_side_[p] ? 1.0 : -1.0); };
      const double pivot_tol = 1e-9 * std::max(alpha.cwiseAbs().maxCoeff(), 1.0);
      double bound = std::numeric_limits<double>::infinity();
      for (int p = 0; p < m_; ++p)
        if (rate(p) > pivot_tol) bound = std::min(bound, (std::max(mu(p), 0.0) + 1e-12) / rate(p));
      if (!std::isfinite(bound)) return false;
      int leave = -1;
      for (int p = 0; p < m_; ++p)
        if (rate(p) > pivot_tol && std::max(mu(p), 0.0) / rate(p) <= bound && (leave < 0 || rate(p) > rate(leave)))
          leave = p;
      const double t = std::max(mu(leave), 0.0) / rate(leave);
      lambda_ -= (sigma * t) * alpha;
      lambda_(leave) = sigma * t;
      // G_B with row `leave` replaced by g_enterᵀ: B⁻¹ ← B⁻¹ − B⁻¹e_p (α − e_p)ᵀ / α_p (Sherman–Morrison).
      const Eigen::VectorXd column = binv_.col(leave);
      Eigen::VectorXd change = alpha;
      change(leave) -= 1.0;
      binv_.noalias() -= column * (change.transpose() / alpha(leave));
      in_basis_[basic_[leave]] = 0;
      in_basis_[enter] = 1;
      basic_[leave] = enter;
      upper_side_[leave] = to_upper;
      update_primal();
    }
    return false;
  }

  Eigen::VectorXd solution() const { return y_; }

 private:
  /// B⁻¹ from scratch, and the multipliers and primal point from it (rounding in the updates does not accumulate).
  void refactor() {
    Eigen::MatrixXd basis(m_, m_);
    for (int p = 0; p < m_; ++p) basis.row(p) = g_.col(basic_[p]).transpose();
    binv_ = basis.partialPivLu().inverse();
    lambda_ = binv_.transpose() * c_;
    since_refactor_ = 0;
    update_primal();
  }
  void update_primal() {
    Eigen::VectorXd bounds(m_);
    for (int p = 0; p < m_; ++p) bounds(p) = upper_side_[p] ? hi_[basic_[p]] : lo_[basic_[p]];
    y_ = binv_ * bounds;
  }

  int m_, count_ = 0, since_refactor_ = 0;
  Eigen::VectorXd c_, centre_, lambda_, y_;
  Eigen::MatrixXd g_, binv_;  // constraints (m by capacity, one per column); B⁻¹
  std::vector<double> lo_, hi_, norm_;
  std::vector<char> in_basis_, upper_side_;  // per constraint; per basis position: at its upper bound
  std::vector<int> basic_;                   // the constraint at each basis position
};

/// One row LP: the best cᵀy over rows y of X, subject to 0 ≤ ũ_iᵀy ≤ s_i for every point, by cutting planes around
/// either solver (Lp: DenseRowLp or ClpRowLp): solve on the working set (the seed points first), bring in the most
/// violated of all points, and grow the box around the current row whenever the answer touches it. Returns false if
/// the solver fails (the caller then tries the other solver, or keeps the current row).
template <class Lp>
bool cutting_planes(const Eigen::MatrixXd& hom, const Eigen::VectorXd& upper, const Eigen::VectorXd& objective,
                    const Eigen::VectorXd& current, const std::vector<int>& seed, Eigen::VectorXd& answer) {
  const int m = static_cast<int>(hom.rows()), n = static_cast<int>(hom.cols());
  double radius = 10.0 * (current.cwiseAbs().maxCoeff() + 1.0);
  Lp lp(objective, current, radius);
  std::vector<char> in_set(n, 0);
  auto add = [&](const std::vector<int>& points) {  // the points not yet in the working set; false if none
    std::vector<int> fresh;
    for (int i : points)
      if (!in_set[i]) in_set[i] = 1, fresh.push_back(i);
    if (!fresh.empty()) lp.add(hom, upper, fresh);
    return !fresh.empty();
  };
  add(seed);
  const double tolerance = 1e-9;
  for (int round = 0; round < 200; ++round) {
    if (!lp.solve()) return false;
    answer = lp.solution();
    const Eigen::VectorXd values = hom.transpose() * answer;
    std::vector<std::pair<double, int>> violated;
    for (int i = 0; i < n; ++i) {
      const double v = std::max(-values(i), values(i) - upper(i));
      if (v > tolerance) violated.emplace_back(-v, i);
    }
    const bool at_box = ((answer - current).cwiseAbs().array() >= radius * (1 - 1e-9)).any();
    if (violated.empty() && !at_box) return true;
    if (!violated.empty()) {
      const size_t take = std::min<size_t>(violated.size(), std::max(2 * m, 32));
      std::partial_sort(violated.begin(), violated.begin() + take, violated.end());
      std::vector<int> worst;
      for (size_t t = 0; t < take; ++t) worst.push_back(violated[t].second);
      if (!add(worst) && !at_box) return true;  // only solver-tolerance violations of points already in the set
    }
    if (at_box) {
      radius *= 10;
      lp.set_radius(radius);
    }
  }
  return false;
}

/// Sequential linear programming over the whole of X at once: maximise the linearisation of log|det X|,
/// tr(X⁻¹ Δ), over steps Δ inside a box trust region that keep every point inside the simplex, then line-search on
/// log|det X| itself. The row LPs move two facets at a time and can stall where only a joint move of several facets
/// helps; this step moves all of them. Returns the number of accepted steps.
int polish_jointly(Eigen::MatrixXd& x, const Eigen::MatrixXd& hom, int max_steps, double tolerance, int working,
                   const std::function<bool(int, double)>& report) {
  const int m = static_cast<int>(x.rows()), d = m - 1, n = static_cast<int>(hom.cols());
  // Δ(k, b) for every row k (index k·m + b), with Σ_k Δ(k, ·) = 0 as m equality rows so that the coordinates keep
  // summing to 1. (Eliminating the last row instead would make its constraints dense.)
  const int vars = m * m;
  double radius = 0.05 * x.cwiseAbs().maxCoeff();
  int accepted = 0;
  for (int step = 0; step < max_steps && radius > 1e-12; ++step) {
    const Eigen::MatrixXd w = x * hom;
    const Eigen::MatrixXd x_inv = x.inverse();
    // d log|det X| = tr(X⁻¹ Δ).
    std::vector<double> obj(vars), lo(vars, -radius), hi(vars, radius);
    for (int k = 0; k < m; ++k)
      for (int b = 0; b < m; ++b) obj[k * m + b] = x_inv(b, k);
    ClpSimplex lp;
    lp.setLogLevel(0);
    lp.setPrimalTolerance(1e-10);
    std::vector<CoinBigIndex> starts(vars + 1, 0);
    lp.loadProblem(vars, 0, starts.data(), nullptr, nullptr, lo.data(), hi.data(), obj.data(), nullptr, nullptr);
    lp.setOptimizationDirection(-1);
    {
      std::vector<double> zeros(m, 0.0), values(static_cast<size_t>(m) * m, 1.0);
      std::vector<int> columns;
      std::vector<CoinBigIndex> row_starts = {0};
      for (int b = 0; b < m; ++b) {
        for (int k = 0; k < m; ++k) columns.push_back(k * m + b);
        row_starts.push_back(static_cast<CoinBigIndex>(columns.size()));
      }
      lp.addRows(m, zeros.data(), zeros.data(), row_starts.data(), columns.data(), values.data());
    }
    // Constraint (k, i): barycentric coordinate k of point i stays ≥ 0 after the step.
    std::vector<char> in_set(static_cast<size_t>(m) * n, 0);
    auto add = [&](const std::vector<std::pair<int, int>>& pairs) {
      std::vector<double> rlo, rhi, values;
      std::vector<int> columns;
      std::vector<CoinBigIndex> row_starts = {0};
      for (auto [k, i] : pairs) {
        if (in_set[static_cast<size_t>(k) * n + i]) continue;
        in_set[static_cast<size_t>(k) * n + i] = 1;
        rlo.push_back(-w(k, i));
        rhi.push_back(COIN_DBL_MAX);
        for (int b = 0; b < m; ++b) columns.push_back(k * m + b), values.push_back(hom(b, i));
        row_starts.push_back(static_cast<CoinBigIndex>(columns.size()));
      }
      if (!rlo.empty())
        lp.addRows(static_cast<int>(rlo.size()), rlo.data(), rhi.data(), row_starts.data(), columns.data(),
                   values.data());
      return !rlo.empty();
    };
    std::vector<std::pair<int, int>> seed;
    const int take = std::min(n, working);
    std::vector<int> idx(n);
    for (int k = 0; k < m; ++k) {
      std::iota(idx.begin(), idx.end(), 0);
      std::partial_sort(idx.begin(), idx.begin() + take, idx.end(), [&](int a, int b) { return w(k, a) < w(k, b); });
      for (int t = 0; t < take; ++t) seed.emplace_back(k, idx[t]);
    }
    add(seed);
    Eigen::MatrixXd delta = Eigen::MatrixXd::Zero(m, m);
    bool solved = false;
    for (int round = 0; round < 100; ++round) {
      lp.primal();
      if (lp.status() != 0) break;
      const double* sol = lp.primalColumnSolution();
      for (int k = 0; k < m; ++k)
        for (int b = 0; b < m; ++b) delta(k, b) = sol[k * m + b];
      delta.row(d) = -delta.topRows(d).colwise().sum();  // exact Σ_k Δ(k, ·) = 0 despite Clp's tolerance
      const Eigen::MatrixXd moved = w + delta * hom;
      std::vector<std::pair<double, std::pair<int, int>>> violated;
      for (int i = 0; i < n; ++i)
        for (int k = 0; k < m; ++k)
          if (moved(k, i) < -1e-9) violated.push_back({moved(k, i), {k, i}});
      if (violated.empty()) {
        solved = true;
        break;
      }
      const size_t keep = std::min<size_t>(violated.size(), 4 * m);
      std::partial_sort(violated.begin(), violated.begin() + keep, violated.end());
      std::vector<std::pair<int, int>> more;
      for (size_t t = 0; t < keep; ++t) more.push_back(violated[t].second);
      if (!add(more)) {
        solved = true;  // only rows already in the set, violated within Clp's tolerance
        break;
      }
    }
    if (!solved) break;
    // Line search on the true objective (the feasible set is convex, so every shorter step stays feasible).
    const double current = std::log(std::abs(x.topLeftCorner(d, d).determinant()));
    double t = 1.0, gained = 0;
    for (; t > 1e-3; t /= 2) {
      const Eigen::MatrixXd trial = x + t * delta;
      gained = std::log(std::abs(trial.topLeftCorner(d, d).determinant())) - current;
      if (gained > 0) {
        x = trial;
        ++accepted;
        break;
      }
    }
    if (gained <= 0) {
      radius /= 4;
      continue;
    }
    radius = t == 1.0 ? radius * 2 : radius * t;
    if (report && !report(step + 1, gained)) break;
    if (gained < tolerance) break;
  }
  return accepted;
}

}  // namespace

SimplexResult min_volume_simplex(const Eigen::MatrixXd& points, const SimplexOptions& options,
                                 const ProgressCallback& progress) {
  const int d = static_cast<int>(points.rows()), n = static_cast<int>(points.cols());
  if (d < 1) throw Error(ErrorCode::InvalidArgument, "min_volume_simplex needs points of dimension at least 1");
  if (n < d + 1) throw Error(ErrorCode::InvalidInput, "fewer points than simplex corners");
  const auto started = std::chrono::steady_clock::now();
  Eigen::MatrixXd hom(d + 1, n);
  hom.topRows(d) = points;
  hom.row(d).setOnes();

  Eigen::MatrixXd x;
  if (options.subsample_points > 0 && n > 2 * options.subsample_points) {
    // Coarse to fine: the minimum-volume simplex of a spread subset of the points, grown to enclose them all, is a far better
    // start than the extreme points' simplex (whose first sweep dominated the cost: 2.5 of 4.9 s on horse-gallop).
    // max(subsample_points, N/10) points, which have a coarse level of their own by the same rule.
    const int m = std::max(options.subsample_points, n / 10);
    Eigen::MatrixXd sub(d, m);
    const std::vector<int> picked = detail::stratified_sample(n, m);
    for (int k = 0; k < m; ++k) sub.col(k) = points.col(picked[k]);
    SimplexOptions coarse = options;
    coarse.joint_steps = 0;
    auto relabel = [&](const Progress& event) {
      if (!progress) return true;
      Progress e = event;
      e.message = "coarse (" + std::to_string(m) + " points) " + e.message;
      return progress(e);
    };
    const SimplexResult start = min_volume_simplex(sub, coarse, relabel);
    Eigen::MatrixXd corners_h(d + 1, d + 1);
    corners_h.topRows(d) = start.corners;
    corners_h.row(d).setOnes();
    x = corners_h.inverse();
    enclose(x, hom);
  } else {
    x = initial_simplex(hom);
  }
  const double initial_det = std::abs(x.topLeftCorner(d, d).determinant());
  SimplexResult result;
  double last_det = initial_det;
  int stalled = 0;
  for (int sweep = 0; sweep < options.max_sweeps; ++sweep) {
    // Each row LP moves facet j together with the last facet. Rotating which facet is last (a relabelling of the
    // corners: |det X| and 1ᵀX = e_lastᵀ are unchanged) lets every pair of facets move together over the sweeps,
    // which frees the cyclic scheme from points where no move of (j, fixed last) helps.
    if (sweep > 0) x.row(d).swap(x.row(sweep % (d + 1)));
    for (int j = 0; j < d; ++j) {
      // Row j of X moves facet j; the last facet (row d = e − Σ other rows) moves with it.
      // Barycentric coordinates j and d of every point (only these two rows of X·hom are needed: O(N·d), not
      // O(N·d²), which mattered at 200 000 points).
      Eigen::MatrixXd w(2, n);
      w.row(0).noalias() = x.row(j) * hom;
      w.row(1).noalias() = x.row(d) * hom;
      const Eigen::VectorXd upper = (w.row(0) + w.row(1)).transpose();
      // With c = column j of B⁻¹ (B = X's leading d by d block), det B_new / det B = cᵀ y_new; the current row gives 1.
      const Eigen::MatrixXd b_inv = x.topLeftCorner(d, d).inverse();
      Eigen::VectorXd objective = Eigen::VectorXd::Zero(d + 1);
      objective.head(d) = b_inv.col(j);
      // Working set: the points closest to facet j and to the last facet.
      const int take = std::min(n, options.working_set);
      std::vector<int> seed;
      for (int row : {0, 1}) {
        std::vector<int> idx(n);
        std::iota(idx.begin(), idx.end(), 0);
        std::partial_sort(idx.begin(), idx.begin() + take, idx.end(),
                          [&](int a, int b) { return w(row, a) < w(row, b); });
        seed.insert(seed.end(), idx.begin(), idx.begin() + take);
      }
      const Eigen::VectorXd current = x.row(j).transpose();
      Eigen::VectorXd best = current;
      double best_ratio = 1.0;
      // Maximise cᵀy (keeps the orientation); only where that gains nothing, try the flipped orientation (minimise).
      // Measured on horse-gallop H=30 this halves the LPs at no loss in volume.
      for (double sign : {1.0, -1.0}) {
        Eigen::VectorXd answer;
        // The dense solver, with Clp as the fallback should it fail (it has not on the shared datasets).
        const Eigen::VectorXd c = sign * objective;  // maximised
        if (!(options.dense_lp && cutting_planes<DenseRowLp>(hom, upper, c, current, seed, answer)) &&
            !cutting_planes<ClpRowLp>(hom, upper, c, current, seed, answer))
          continue;
        const double ratio = std::abs(objective.dot(answer));
        if (ratio > best_ratio * (1 + 1e-12)) best_ratio = ratio, best = answer;
        if (best_ratio > 1.0 + 1e-9) break;
      }
      if (best_ratio > 1.0) {
        x.row(j) = best.transpose();
        x.row(d).setZero();
        x(d, d) = 1.0;
        for (int k = 0; k < d; ++k) x.row(d) -= x.row(k);
      }
    }
    ++result.sweeps;
    const double det = std::abs(x.topLeftCorner(d, d).determinant());
    if (progress) {
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
      char message[96];
      std::snprintf(message, sizeof message, "sweep %d, volume %.3g%% of the previous", sweep + 1,
                    100.0 * last_det / det);
      if (!progress(Progress{"simplex", message, sweep + 1, -1.0, seconds})) break;
    }
    stalled = det <= last_det * (1 + options.relative_tolerance) ? stalled + 1 : 0;
    last_det = det;
    if (stalled >= std::min(d + 1, 4)) break;  // sweeps with different last facets in a row gained nothing
  }
  if (options.joint_steps > 0 && d + 1 <= options.joint_max_handles) {
    enclose(x, hom);
    auto report = [&](int step, double gained) {
      if (!progress) return true;
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
      return progress(Progress{
          "simplex",
          "joint step " + std::to_string(step) + ", volume −" + std::to_string(100 * (1 - std::exp(-gained))) + "%", -1,
          -1.0, seconds});
    };
    result.joint_steps =
        polish_jointly(x, hom, options.joint_steps, options.relative_tolerance, options.working_set, report);
  }
  // Clp's tolerances can leave points a hair outside: grow the facets to enclose them exactly.
  enclose(x, hom);
  result.initial_volume_ratio = initial_det / std::abs(x.topLeftCorner(d, d).determinant());
  const Eigen::MatrixXd corners_h = x.inverse();  // columns are [corner; 1]
  result.corners = corners_h.topRows(d);
  result.weights = (x * hom).transpose().cwiseMax(0.0);
  result.weights.array().colwise() /= result.weights.rowwise().sum().array();
  return result;
}

Rig simplex_rig(const Eigen::MatrixXd& flat, const Eigen::MatrixXd& coords, const SimplexOptions& options,
                const ProgressCallback& progress) {
  const int H = static_cast<int>(flat.cols()), n = static_cast<int>(coords.cols());
  Rig rig;
  if (H == 1) {
    rig.weights = Eigen::MatrixXd::Ones(n, 1);
    rig.transforms = flat;
    return rig;
  }
  // Affine coordinates → whitened coordinates of the dimensions the points really span (MVES is affine-invariant;
  // this only helps the LPs' conditioning).
  const Eigen::VectorXd mean = coords.rowwise().mean();
  const Eigen::MatrixXd centred = coords.colwise() - mean;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(centred * centred.transpose() / n);
  const Eigen::VectorXd ev = eig.eigenvalues().reverse();
  int d = 0;
  while (d < H - 1 && ev(d) > 1e-20 * std::max(ev(0), 1e-300)) ++d;
  if (d == 0) {  // every vertex at the same point of the flat: one handle does it all
    rig.weights = Eigen::MatrixXd::Zero(n, H);
    rig.weights.col(0).setOnes();
    rig.transforms = flat * mean.replicate(1, H);
    return rig;
  }
  const Eigen::MatrixXd basis = eig.eigenvectors().rowwise().reverse().leftCols(d);  // H by d
  Eigen::MatrixXd points = basis.transpose() * centred;                              // d by N
  const Eigen::VectorXd scale =
      (points.rowwise().maxCoeff() - points.rowwise().minCoeff()).cwiseMax(1e-300).cwiseInverse();
  points = scale.asDiagonal() * points;

  SimplexResult simplex = min_volume_simplex(points, options, progress);
  // Corners back to affine coordinates on the flat, then to 12P transforms.
  const Eigen::MatrixXd corner_coords =
      (basis * scale.cwiseInverse().asDiagonal() * simplex.corners).colwise() + mean;  // H by (d+1)
  rig.transforms.resize(flat.rows(), H);
  rig.transforms.leftCols(d + 1) = flat * corner_coords;
  rig.weights = Eigen::MatrixXd::Zero(n, H);
  rig.weights.leftCols(d + 1) = simplex.weights;
  for (int j = d + 1; j < H; ++j) rig.transforms.col(j) = rig.transforms.col(0);  // spare handles, weight 0
  return rig;
}

}  // namespace hyperskin
