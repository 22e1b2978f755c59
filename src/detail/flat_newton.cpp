#include "flat_newton.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "levenberg_marquardt.h"
#include "parallel.h"

namespace hyperskin::detail {
namespace {

/// JᵀJ = Σ_i P_i ⊗ k_ik_iᵀ (4H·R square; entry (r·4H + q, s·4H + q') for rows r, s and stacked indices q, q'), from
/// every vertex's orthonormal basis [A_i C_i] of R^R: A_i spans its affine directions (rank ≤ H − 1), C_i their
/// complement, P_i = C_iC_iᵀ = I − A_iA_iᵀ. Summed as symmetric rank updates per block of vertices with the columns
/// C_i(:, t) ⊗ k_i where C_i is no wider (R − H + 1 ≤ H − 1), else as I ⊗ Σ_i k_ik_iᵀ less the updates with the
/// columns A_i(:, t) ⊗ k_i: each vertex costs min(H − 1, R − H + 1) updates (newton_work).
Eigen::MatrixXd normal_matrix(const FlatSolver& solver, const FlatSolver::State& s, const Eigen::MatrixXd& x) {
  const Eigen::MatrixXd& vbar = solver.vbar();
  const int n = static_cast<int>(vbar.cols()), H = static_cast<int>(s.coords.rows()), R = static_cast<int>(x.cols());
  const int m = 4 * H, size = m * R;
  const bool complement = R - H + 1 <= H - 1;  // which basis the rank updates use
  struct Sums {
    Eigen::MatrixXd updates, kk;  // Σ of the rank updates (lower triangle); Σ_i k_ik_iᵀ (m by m, lower triangle)
    Sums& operator+=(const Sums& o) {
      updates += o.updates;
      kk += o.kk;
      return *this;
    }
  };
  Sums sums = parallel_block_sum<Sums>(
      n, kVertexBlock,
      [&] {
        return Sums{Eigen::MatrixXd::Zero(size, size), Eigen::MatrixXd::Zero(complement ? 0 : m, complement ? 0 : m)};
      },
      [&](int b, int e, Sums& out) {
        // The columns of kChunk vertices at a time (at most R each): 19 MB at the largest size allowed.
        constexpr int kChunk = 32;
        Eigen::MatrixXd points(H, R), directions(R, H - 1), columns(size, kChunk * R), ks(m, e - b);
        Eigen::VectorXd k(m);
        int used = 0;
        // (Not with no columns: Eigen's blocking heuristic divides by the depth. A vertex whose handles all predict
        // the same point has no affine directions, so a block can have none.)
        auto flush = [&] {
          if (used > 0) out.updates.selfadjointView<Eigen::Lower>().rankUpdate(columns.leftCols(used));
          used = 0;
        };
        for (int i = b; i < e; ++i) {
          if (used + R > columns.cols()) flush();
          for (int a = 0; a < 4; ++a) k.segment(a * H, H) = vbar(a, i) * s.coords.col(i);
          ks.col(i - b) = k;
          // Row j of `points`: handle j's prediction at v̄_i; the affine directions are the differences from the
          // last handle's.
          points = vbar(0, i) * x.topRows(H);
          for (int a = 1; a < 4; ++a) points += vbar(a, i) * x.middleRows(a * H, H);
          for (int j = 0; j + 1 < H; ++j) directions.col(j) = (points.row(j) - points.row(H - 1)).transpose();
          const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(directions);
          const int rank = static_cast<int>(qr.rank());
          const Eigen::MatrixXd q = qr.householderQ();  // R by R: A_i, then C_i
          const int first = complement ? rank : 0, last = complement ? R : rank;
          for (int t = first; t < last; ++t, ++used)
            for (int r = 0; r < R; ++r) columns.col(used).segment(r * m, m) = q(r, t) * k;
        }
        flush();
        if (!complement && e > b) out.kk.selfadjointView<Eigen::Lower>().rankUpdate(ks);
      });
  if (complement) return std::move(sums.updates);
  Eigen::MatrixXd normal = -sums.updates;
  for (int r = 0; r < R; ++r) normal.block(r * m, r * m, m, m) += sums.kk;
  return normal;
}

}  // namespace

double newton_work(int vertices, int handles, int rows) {
  const double m = 4.0 * handles * rows;
  return static_cast<double>(vertices) * std::max(std::min(handles - 1, rows - handles + 1), 0) * m * m;
}

FlatSolver::State newton_steps(const FlatSolver& solver, FlatSolver::State s, int max_steps, double min_gain,
                               double floor, const std::function<bool(int, const FlatSolver::State&)>& report) {
  const int H = static_cast<int>(s.coords.rows());
  if (H < 2 || s.weighted) return s;
  LevenbergMarquardt damping;
  for (int step = 1; step <= max_steps && s.error > floor; ++step) {
    const Eigen::MatrixXd x = stacked_transforms(s.flat);  // 4H by R
    const TransformSystem system = solver.system(s);
    // Σ_i k_i r_iᵀ: half the energy's gradient (P_i r_i = r_i at the optimal coordinates).
    const Eigen::MatrixXd gradient = system.lhs * x - system.rhs;
    double gain = 0;
    const bool improved = damping.step(normal_matrix(solver, s, x), gradient.reshaped(), [&](const Eigen::VectorXd& d) {
      Eigen::MatrixXd flat = unstacked_transforms(x + d.reshaped(x.rows(), x.cols()));
      FlatSolver::normalize(flat);
      if (!flat.allFinite()) return false;
      FlatSolver::State trial = solver.evaluate(flat, false);
      if (trial.error >= s.error) return false;
      gain = (s.error - trial.error) / s.error;
      s = std::move(trial);
      return true;
    });
    if (!improved) break;
    if (report && !report(step, s)) return s;
    if (gain < min_gain) return s;
  }
  return s;
}

}  // namespace hyperskin::detail
