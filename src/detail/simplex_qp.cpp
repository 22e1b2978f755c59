#include "simplex_qp.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

namespace hyperskin::detail {

double qp_value(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, const Eigen::VectorXd& w) {
  // The support on the stack for up to 64 handles (this runs several times per vertex and pass: a thread_local
  // buffer's lookup cost more than the sum at K = 4).
  const int H = static_cast<int>(w.size());
  int local[64];
  std::vector<int> heap(H > 64 ? H : 0);
  int* support = H > 64 ? heap.data() : local;
  int m = 0;
  for (int a = 0; a < H; ++a)
    if (w(a) != 0) support[m++] = a;
  double value = 0;
  for (int s = 0; s < m; ++s) {
    const int a = support[s];
    double row = 0;
    for (int t = 0; t < m; ++t) row += q(support[t], a) * w(support[t]);
    value += w(a) * (row - 2 * l(a));
  }
  return value;
}

namespace {

/// Factors a small symmetric positive definite A (m by m, column-major with leading dimension ld) in place: its
/// Cholesky factor L in the lower triangle (the only part read), and 1 / L(c, c) in `inverse`. Left-looking by
/// columns: each column is updated by contiguous multiply-adds over its rows (which vectorise, and have no chain of
/// dependent operations), and divided once by its pivot. Plain loops: for the few weights of one vertex, a library
/// factorisation's set-up costs more than the arithmetic. A non-positive pivot leaves non-finite values, which the
/// callers reject.
void factor_in_place(double* data, int ld, int m, double* inverse) {
  for (int c = 0; c < m; ++c) {
    double* column = data + static_cast<long>(c) * ld;
    for (int k = 0; k < c; ++k) {
      const double* left = data + static_cast<long>(k) * ld;
      const double factor = left[c];
      for (int r = c; r < m; ++r) column[r] -= factor * left[r];
    }
    const double d = std::sqrt(column[c]), inv = 1.0 / d;
    column[c] = d;
    inverse[c] = inv;
    for (int r = c + 1; r < m; ++r) column[r] *= inv;
  }
}

/// x ← L⁻¹x (m), L and its inverse pivots from factor_in_place.
void forward_in_place(const double* a, int ld, int m, const double* inverse, double* x) {
  for (int r = 0; r < m; ++r) {
    const double v = x[r] * inverse[r];
    x[r] = v;
    const double* below = a + static_cast<long>(r) * ld;
    for (int k = r + 1; k < m; ++k) x[k] -= v * below[k];
  }
}

/// x ← L⁻ᵀx (m): column r of L below the diagonal, times x below r.
void backward_in_place(const double* a, int ld, int m, const double* inverse, double* x) {
  for (int r = m - 1; r >= 0; --r) {
    const double* below = a + static_cast<long>(r) * ld;
    double v = x[r];
    for (int k = r + 1; k < m; ++k) v -= below[k] * x[k];
    x[r] = v * inverse[r];
  }
}

/// Sorts [first, last) by `before` keeping equal elements in order, as std::stable_sort does, without its buffer
/// (an allocation per call: it ran several times per vertex and pass, on at most H elements).
template <class It, class Before>
void stable_insertion_sort(It first, It last, Before before) {
  for (It i = first; i != last; ++i) {
    auto value = std::move(*i);
    It j = i;
    for (; j != first && before(value, *(j - 1)); --j) *j = std::move(*(j - 1));
    *j = std::move(value);
  }
}

struct Candidate {
  int handle;
  double bound;  ///< at least the decrease of the objective that adding the handle can bring
  // The relaxation's step (greedy_bounds): multiplier ν, curvature s, half_mu, and column of Relaxation::ys.
  double nu = 0, s = 0, half_mu = 0;
  int column = -1;
};

/// What greedy_bounds computed for `chosen` (m handles), kept for Relaxation::optimum. Each buffer is sized for H
/// handles once (the first m rows or entries are the current ones): the greedy steps change m every time.
struct Relaxation {
  Eigen::MatrixXd factor;         // H by H (leading dimension H): L with Q_C + εI = L Lᵀ in the leading m by m block
  Eigen::VectorXd inverse, z, e;  // 1 / L(c, c); the sign-free optimum on C; L⁻¹1
  Eigen::MatrixXd ys;             // H by H: L⁻¹q_Cj in the first m rows of candidate j's column
  double z_value = 0;             // the objective at z

  /// The objective at optimum(c, …)'s point: z's less the relaxation's gain ν²/s (no pass over the weights).
  double optimum_value(const Candidate& c) const { return z_value - c.nu * c.nu / c.s; }

  /// The relaxation's optimum on chosen ∪ {j} (z + t·d, t = −ν/s): written to w (H, zero elsewhere) where it has no
  /// negative weight, which makes it the QP's optimum there too (the QP is convex and that point feasible); returns
  /// whether it was. d_C = −L⁻ᵀ(y_j + half_mu·e): one back substitution instead of an active-set solve.
  bool optimum(const Candidate& c, const std::vector<int>& chosen, Eigen::VectorXd& w) const {
    if (c.column < 0) return false;
    const int m = static_cast<int>(chosen.size()), ld = static_cast<int>(factor.rows());
    thread_local Eigen::VectorXd d;
    if (d.size() != ld) d.resize(ld);
    d.head(m) = -(ys.col(c.column).head(m) + c.half_mu * e.head(m));
    backward_in_place(factor.data(), ld, m, inverse.data(), d.data());
    const double t = -c.nu / c.s;
    if (!(t >= 0) || !std::isfinite(t)) return false;
    for (int a = 0; a < m; ++a)
      if (!(z(a) + t * d(a) >= 0)) return false;
    w.setZero();
    for (int a = 0; a < m; ++a) w(chosen[a]) = z(a) + t * d(a);
    w(c.handle) = t;
    return true;
  }
};

/// For the greedy selection: given the QP optimum x on the handles `chosen` (objective `value`), an upper bound for
/// each candidate j on the decrease that the QP on chosen ∪ {j} can bring. It is the decrease of the relaxation
/// without w ≥ 0 (only Σw = 1): first to z, the sign-free optimum on `chosen`, then along the best direction that
/// brings in j, which gains ν_j² / s_j, with ν_j = (Qz − ℓ)_j + λ_z the multiplier of j at z and s_j the curvature
/// min over d (d_j = 1, Σd = 0, supported on chosen ∪ {j}) of dᵀQd, in closed form from Q_C⁻¹q_Cj and Q_C⁻¹1.
/// A singular direction (s_j ≈ 0) gets an infinite bound, so that it is always tried.
void greedy_bounds(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, const std::vector<int>& chosen, double value,
                   std::vector<Candidate>& candidates, Relaxation& relaxation) {
  const int H = static_cast<int>(q.rows()), m = static_cast<int>(chosen.size());
  thread_local Eigen::VectorXd ell, y;  // L⁻¹ℓ_C; a candidate's L⁻¹q_Cj
  Eigen::MatrixXd& factor = relaxation.factor;
  Eigen::VectorXd &z = relaxation.z, &e = relaxation.e, &inverse = relaxation.inverse;
  if (factor.rows() != H) factor.resize(H, H), inverse.resize(H), z.resize(H), e.resize(H), relaxation.ys.resize(H, H);
  if (ell.size() != H) ell.resize(H), y.resize(H);
  double trace = 0;
  for (int r = 0; r < m; ++r) {
    for (int c = 0; c <= r; ++c) factor(r, c) = q(chosen[r], chosen[c]);
    trace += factor(r, r);
    ell(r) = l(chosen[r]);
    e(r) = 1.0;
  }
  const double ridge = 1e-12 * trace / m + 1e-300;
  for (int r = 0; r < m; ++r) factor(r, r) += ridge;
  factor_in_place(factor.data(), H, m, inverse.data());
  // With Q_C = L Lᵀ, e = L⁻¹1, ell = L⁻¹ℓ_C and y_j = L⁻¹q_Cj: 1ᵀQ_C⁻¹1 = |e|², 1ᵀQ_C⁻¹ℓ_C = e·ell, 1ᵀQ_C⁻¹q_Cj = e·y_j,
  // q_CjᵀQ_C⁻¹q_Cj = |y_j|², so each candidate needs one forward substitution, and z one back substitution.
  auto forward = [&](Eigen::VectorXd& v) { forward_in_place(factor.data(), H, m, inverse.data(), v.data()); };
  forward(ell);
  forward(e);
  const double ones = e.head(m).squaredNorm();  // 1ᵀQ_C⁻¹1
  const double lambda = (e.head(m).dot(ell.head(m)) - 1.0) / ones;
  z.head(m) = ell.head(m) - lambda * e.head(m);
  backward_in_place(factor.data(), H, m, inverse.data(), z.data());
  double& z_value = relaxation.z_value;
  z_value = 0;
  for (int a = 0; a < m; ++a) {
    double row = 0;
    for (int c = 0; c < m; ++c) row += q(chosen[a], chosen[c]) * z(c);
    z_value += z(a) * (row - 2 * l(chosen[a]));
  }
  const double first = std::max(0.0, value - z_value);
  const double slack = 1e-9 * (std::abs(value) + std::abs(z_value)) + 1e-300;  // rounding in the bound
  for (Candidate& candidate : candidates) {
    const int j = candidate.handle;
    double nu = lambda - l(j);
    for (int a = 0; a < m; ++a) {
      y(a) = q(chosen[a], j);
      nu += y(a) * z(a);
    }
    forward(y);
    const double ey = e.head(m).dot(y.head(m)), yy = y.head(m).squaredNorm();
    // d_C = −Q_C⁻¹(q_Cj + half_mu·1) with half_mu = (1 − e·y)/|e|², and s = q_jj − |y|² − half_mu·(e·y) + half_mu.
    const double half_mu = (1.0 - ey) / ones;
    const double s = q(j, j) - yy - half_mu * ey + half_mu;
    const bool finite = std::isfinite(s) && std::isfinite(nu) && std::isfinite(first);
    const bool curved = finite && s > 1e-12 * (std::abs(q(j, j)) + 1e-300);
    candidate.bound = curved ? (first + nu * nu / s) * (1 + 1e-6) + slack : std::numeric_limits<double>::infinity();
    const int column = static_cast<int>(&candidate - candidates.data());
    relaxation.ys.col(column).head(m) = y.head(m);
    candidate.nu = nu, candidate.s = s, candidate.half_mu = half_mu, candidate.column = curved ? column : -1;
  }
}

}  // namespace

double simplex_qp(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, const std::vector<int>& allowed,
                  Eigen::VectorXd& w, int entering) {
  // Everything below touches the allowed weights only (the others are zero and stay so): the K-sparse candidates of
  // solve_vertex_weights call this many times per vertex with a few allowed handles out of H.
  thread_local std::vector<double> start;  // per-thread buffers, kept from call to call
  thread_local std::vector<int> free, kept;
  thread_local std::vector<char> is_free;
  thread_local Eigen::MatrixXd qf, rhs;
  thread_local Eigen::VectorXd solution, row, inverse;  // (sized H once: the free set's size changes every iteration)
  // wᵀQw − 2ℓᵀw over the non-zero weights (all inside `allowed`).
  auto value_of = [&] { return qp_value(q, l, w); };
  start.resize(allowed.size());
  double scale = 1e-300;
  for (size_t k = 0; k < allowed.size(); ++k) {
    const int j = allowed[k];
    start[k] = w(j);
    scale = std::max(scale, std::abs(q(j, j)) + std::abs(l(j)));
  }
  const double start_value = value_of();
  const double tolerance = 1e-11 * scale;
  is_free.assign(w.size(), 0);
  free.clear();
  for (int j : allowed)
    if (w(j) > 0 || j == entering) free.push_back(j), is_free[j] = 1;
  const int max_iterations = 3 * static_cast<int>(allowed.size()) + 10;
  int factored = 0;  // the free weights that qf's factor holds (the first ones of `free`); 0: none
  double ridge = 0;  // ε of that factor
  const int ld = static_cast<int>(q.rows());
  if (qf.rows() != ld) qf.resize(ld, ld), rhs.resize(ld, 2), inverse.resize(ld), solution.resize(ld), row.resize(ld);
  for (int iteration = 0; iteration < max_iterations && !free.empty(); ++iteration) {
    // The equality-constrained minimiser on the free set: y = Q_F⁻¹(ℓ_F − λ1) with 1ᵀy = 1.
    const int m = static_cast<int>(free.size());
    auto y = solution.head(m);
    double lambda;
    if (m == 1) {  // the constraint alone fixes the single free weight (a solve would only add rounding)
      y(0) = 1.0;
      lambda = l(free[0]) - q(free[0], free[0]);
    } else {
      // The factor L of Q_F + εI (in qf, leading dimension H) and L⁻¹ℓ_F, L⁻¹1 (in rhs): where the last iteration
      // only added a weight, one row is appended (O(m²): the new row r = L⁻¹q_Fj and pivot √(q_jj + ε − |r|²));
      // else everything is factored again (O(m³)). Half of the iterations add a weight.
      bool appended = false;
      if (factored == m - 1) {
        const int j = free[m - 1];
        auto r = row.head(m - 1);
        for (int a = 0; a < m - 1; ++a) r(a) = q(free[a], j);
        forward_in_place(qf.data(), ld, m - 1, inverse.data(), r.data());
        const double pivot = q(j, j) + ridge - r.squaredNorm();
        if (pivot > 0 && std::isfinite(pivot)) {
          const double d = std::sqrt(pivot);
          for (int a = 0; a < m - 1; ++a) qf(m - 1, a) = r(a);
          qf(m - 1, m - 1) = d;
          inverse(m - 1) = 1.0 / d;
          rhs(m - 1, 0) = (l(j) - r.dot(rhs.col(0).head(m - 1))) / d;
          rhs(m - 1, 1) = (1.0 - r.dot(rhs.col(1).head(m - 1))) / d;
          appended = true;
        }
      }
      if (!appended) {
        double trace = 0;
        for (int a = 0; a < m; ++a) {
          for (int b = 0; b <= a; ++b) qf(a, b) = q(free[a], free[b]);  // (the lower triangle is all that is read)
          trace += qf(a, a);
          rhs(a, 0) = l(free[a]);
          rhs(a, 1) = 1.0;
        }
        ridge = 1e-12 * trace / m + 1e-300;
        for (int a = 0; a < m; ++a) qf(a, a) += ridge;
        factor_in_place(qf.data(), ld, m, inverse.data());
        forward_in_place(qf.data(), ld, m, inverse.data(), &rhs(0, 0));
        forward_in_place(qf.data(), ld, m, inverse.data(), &rhs(0, 1));
      }
      factored = m;
      // With a = L⁻¹ℓ_F and e = L⁻¹1: 1ᵀQ_F⁻¹ℓ_F = e·a and 1ᵀQ_F⁻¹1 = |e|², so λ needs no back substitution, and
      // y = L⁻ᵀ(a − λe) one.
      const auto a = rhs.col(0).head(m), e = rhs.col(1).head(m);
      lambda = (e.dot(a) - 1.0) / e.squaredNorm();
      y = a - lambda * e;
      backward_in_place(qf.data(), ld, m, inverse.data(), y.data());
    }
    if (y.minCoeff() >= 0) {
      for (int a = 0; a < m; ++a) w(free[a]) = y(a);
      // Optimal unless some zero weight has a negative multiplier ν_j = (Qw − ℓ)_j + λ: release the most negative.
      int next = -1;
      double most_negative = -tolerance;
      for (int j : allowed) {
        if (is_free[j] || w(j) > 0) continue;
        double g = -l(j) + lambda;
        for (int k : free) g += q(j, k) * w(k);
        if (g < most_negative) {
          most_negative = g;
          next = j;
        }
      }
      if (next < 0) break;
      free.push_back(next);
      is_free[next] = 1;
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
      kept.clear();
      for (int a = 0; a < m; ++a) {
        if (a == blocking || w(free[a]) <= 0) {
          w(free[a]) = 0;
          is_free[free[a]] = 0;
        } else {
          kept.push_back(free[a]);
        }
      }
      free.swap(kept);
      factored = 0;
    }
  }
  // Rounding in a nearly singular Q_F can drive every weight to zero (found by fuzz_fit): that is not feasible.
  double total = 0;
  bool finite_and_non_negative = true;
  for (int j : allowed) {
    total += w(j);
    finite_and_non_negative = finite_and_non_negative && std::isfinite(w(j)) && w(j) >= 0;
  }
  if (total > 0)
    for (int j : allowed) w(j) /= total;
  const double value = value_of();
  if (!(total > 0) || !(value <= start_value) || !finite_and_non_negative) {
    for (size_t k = 0; k < allowed.size(); ++k) w(allowed[k]) = start[k];
    return start_value;
  }
  return value;
}

double solve_vertex_weights(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, int max_influences,
                            std::vector<int>& all, Eigen::VectorXd& w, Eigen::Ref<Eigen::VectorXd> dense) {
  const int H = static_cast<int>(w.size());
  // Per-thread buffers, kept from vertex to vertex (this runs for every vertex in every pass).
  thread_local std::vector<int> current_support, ranked, chosen, trial;
  thread_local std::vector<Candidate> candidates;
  thread_local Relaxation relaxation;
  thread_local Eigen::VectorXd best, x, xt, pick_x, gradient;
  auto support_of = [](const Eigen::VectorXd& v, std::vector<int>& s) {
    s.clear();
    for (int j = 0; j < v.size(); ++j)
      if (v(j) > 0) s.push_back(j);
  };
  support_of(w, current_support);
  // The unconstrained solution, from the caller's warm start when it is feasible (the previous pass's unconstrained
  // solution: a K-sparse w is a poor start for it).
  const bool warm = dense.size() == H && dense.minCoeff() >= 0 && std::abs(dense.sum() - 1.0) < 1e-9;
  if (warm)
    x = dense;
  else
    x = w;
  const double dense_value = simplex_qp(q, l, all, x);
  if (dense.size() == H) dense = x;
  int dense_support = 0;
  for (int j = 0; j < H; ++j) dense_support += x(j) > 0;
  if (max_influences <= 0 || dense_support <= max_influences) {
    w = x;
    return dense_value;
  }
  const int K = max_influences;
  double best_value = std::numeric_limits<double>::infinity();
  auto consider = [&](const Eigen::VectorXd& v, double value) {
    if (value < best_value) {
      best_value = value;
      best = v;
    }
  };
  // The handles by decreasing unconstrained weight, ties in index order: the positive weights (about half) sorted,
  // then the others (all zero, as a rule: already in order). Every positive one comes before every other, so this is
  // the stable sort of all H, with a fraction of its moves.
  ranked.clear();
  for (int j = 0; j < H; ++j)
    if (x(j) > 0) ranked.push_back(j);
  const auto positive = static_cast<std::ptrdiff_t>(ranked.size());
  for (int j = 0; j < H; ++j)
    if (!(x(j) > 0)) ranked.push_back(j);
  auto larger = [&](int a, int b) { return x(a) > x(b); };
  stable_insertion_sort(ranked.begin(), ranked.begin() + positive, larger);
  stable_insertion_sort(ranked.begin() + positive, ranked.end(), larger);
  if (static_cast<int>(current_support.size()) <= K) {
    xt = w;
    consider(xt, simplex_qp(q, l, current_support, xt));
  }
  {
    trial.assign(ranked.begin(), ranked.begin() + K);
    xt.setZero(H);
    xt(trial[0]) = 1.0;
    consider(xt, simplex_qp(q, l, trial, xt));
  }
  {
    // Greedy forward selection among the 2K largest unconstrained weights: K times, add the handle that lowers the
    // objective most. Adding j can lower it only when its multiplier ν_j = (Qx − ℓ)_j + λ is negative (λ from any
    // weight in x's support), so only those are tried; one handle alone has the value Q_jj − 2ℓ_j.
    const int pool = std::min(H, 2 * K);
    chosen.clear();
    x.setZero(H);
    double value = std::numeric_limits<double>::infinity();
    for (int t = 0; t < pool; ++t) {
      const int j = ranked[t];
      const double v = q(j, j) - 2 * l(j);
      if (v < value) value = v, chosen.assign(1, j);
    }
    x(chosen[0]) = 1.0;
    for (int step = 1; step < K; ++step) {
      gradient = -l;  // Qx − ℓ, from the columns of x's non-zeros only
      for (int j : chosen)
        if (x(j) != 0) gradient += x(j) * q.col(j);
      int inside = chosen[0];
      for (int j : chosen)
        if (x(j) > 0) inside = j;
      const double lambda = -gradient(inside);
      const double tolerance = 1e-11 * (q.diagonal().maxCoeff() + l.cwiseAbs().maxCoeff() + 1e-300);
      // The candidates, each with an upper bound on what adding it can gain (greedy_bounds), tried in decreasing
      // order of it until the best gain found beats the next bound: the same pick as trying them all.
      candidates.clear();
      for (int t = 0; t < pool; ++t) {
        const int j = ranked[t];
        if (std::find(chosen.begin(), chosen.end(), j) == chosen.end() && gradient(j) + lambda < -tolerance)
          candidates.push_back({j, 0.0});
      }
      if (candidates.empty()) break;  // no single handle lowers the objective
      greedy_bounds(q, l, chosen, value, candidates, relaxation);
      stable_insertion_sort(candidates.begin(), candidates.end(),
                            [](const Candidate& a, const Candidate& b) { return a.bound > b.bound; });
      int pick = -1;
      bool pick_relaxed = false;
      double pick_value = value;
      for (const Candidate& c : candidates) {
        if (pick >= 0 && value - pick_value >= c.bound) break;
        // The relaxation's optimum where it is feasible (most candidates: no active-set solve; its value in closed
        // form), else the QP from x (optimal on `chosen`) with j free.
        double v;
        const bool relaxed = relaxation.optimum(c, chosen, xt);
        if (relaxed) {
          v = relaxation.optimum_value(c);
        } else {
          trial = chosen;
          trial.push_back(c.handle);
          xt = x;
          v = simplex_qp(q, l, trial, xt, c.handle);
        }
        if (v < pick_value) {
          pick_value = v;
          pick = c.handle;
          pick_relaxed = relaxed;
          pick_x = xt;
        }
      }
      if (pick < 0) break;
      chosen.push_back(pick);
      x = pick_x;
      // (The closed form carries the ridge's rounding: the chosen point's value is summed once, exactly.)
      value = pick_relaxed ? qp_value(q, l, x) : pick_value;
    }
    consider(x, value);
  }
  w = best;
  return best_value;
}

}  // namespace hyperskin::detail
