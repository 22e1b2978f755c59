// Step 3: the driver of Chan et al.'s MVES (simplex.h). The row LPs are in detail/row_lp (solved by detail/dense_lp,
// with detail/clp_row_lp as the fallback), the joint steps for small H in detail/joint_polish.
#include <hyperskin/simplex.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <numeric>

#include "detail/joint_polish.h"
#include "detail/parallel.h"
#include "detail/row_lp.h"
#include "detail/sampling.h"

namespace hyperskin {
namespace {

/// Above this many points the row LPs check the points nearest to the moving facets first (RowConstraints::nearest).
constexpr int kNearestFrom = 20000;

/// Columns per block of simplex_rig's covariance of the affine coordinates.
constexpr int kCovarianceBlock = 16384;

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

}  // namespace

SimplexResult min_volume_simplex(const Eigen::MatrixXd& points, const SimplexOptions& options,
                                 const ProgressCallback& progress) {
  return detail::min_volume_simplex_using(detail::RowLpSolver::dense, points, options, progress);
}

namespace detail {

SimplexResult min_volume_simplex_using(RowLpSolver solver, const Eigen::MatrixXd& points,
                                       const SimplexOptions& options, const ProgressCallback& progress) {
  const int d = static_cast<int>(points.rows()), n = static_cast<int>(points.cols());
  Eigen::MatrixXd hom(d + 1, n);
  hom.topRows(d) = points;
  hom.row(d).setOnes();
  return min_volume_simplex_of(solver, hom, options, progress);
}

SimplexResult min_volume_simplex_of(RowLpSolver solver, const Eigen::MatrixXd& hom, const SimplexOptions& options,
                                    const ProgressCallback& progress) {
  validate_declared(options);
  const int d = static_cast<int>(hom.rows()) - 1, n = static_cast<int>(hom.cols());
  if (d < 1) throw Error(ErrorCode::InvalidArgument, "min_volume_simplex needs points of dimension at least 1");
  if (n < d + 1) throw Error(ErrorCode::InvalidInput, "fewer points than simplex corners");
  const auto started = std::chrono::steady_clock::now();

  Eigen::MatrixXd x;
  const bool coarse_level = options.subsample_points > 0 && n > 2 * options.subsample_points;
  // With coarse_only, the coarse level's simplex (grown to enclose every point) is the result.
  const int sweeps = coarse_level && options.coarse_only ? 0 : options.max_sweeps;
  if (coarse_level) {
    // Coarse to fine: the minimum-volume simplex of a spread subset of the points, grown to enclose them all, is a far better
    // start than the extreme points' simplex (whose first sweep dominated the cost: 2.5 of 4.9 s on horse-gallop).
    // max(subsample_points, N/10) points, which have a coarse level of their own by the same rule.
    const int m = std::max(options.subsample_points, n / 10);
    Eigen::MatrixXd sub(d, m);
    const std::vector<int> picked = detail::stratified_sample(n, m);
    for (int k = 0; k < m; ++k) sub.col(k) = hom.col(picked[k]).head(d);
    SimplexOptions coarse = options;
    coarse.joint_steps = 0;
    auto relabel = [&](const Progress& event) {
      if (!progress) return true;
      Progress e = event;
      e.message = "coarse (" + std::to_string(m) + " points) " + e.message;
      return progress(e);
    };
    const SimplexResult start = min_volume_simplex_using(solver, sub, coarse, relabel);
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
  for (int sweep = 0; sweep < sweeps; ++sweep) {
    // Each row LP moves facet j together with the last facet. Rotating which facet is last (a relabelling of the
    // corners: |det X| and 1ᵀX = e_lastᵀ are unchanged) lets every pair of facets move together over the sweeps,
    // which frees the cyclic scheme from points where no move of (j, fixed last) helps.
    if (sweep > 0) x.row(d).swap(x.row(sweep % (d + 1)));
    for (int j = 0; j < d; ++j) {
      // Row j of X moves facet j; the last facet (row d = e − Σ other rows) moves with it.
      // Barycentric coordinates j and d of every point (only these two rows of X·hom are needed: O(N·d), not
      // O(N·d²), which mattered at 200 000 points).
      Eigen::Matrix<double, 2, Eigen::Dynamic> moving(2, d + 1), coordinates(2, n);  // rows j and d; their products
      moving << x.row(j), x.row(d);
      detail::parallel_blocks(n, kPointBlock, [&](int b, int e) {
        coordinates.middleCols(b, e - b).noalias() = moving * hom.middleCols(b, e - b);
      });
      const Eigen::VectorXd now = coordinates.row(0).transpose(), last = coordinates.row(1).transpose();
      const Eigen::VectorXd upper = now + last;
      // With c = column j of B⁻¹ (B = X's leading d by d block), det B_new / det B = cᵀ y_new; the current row gives 1.
      const Eigen::MatrixXd b_inv = x.topLeftCorner(d, d).inverse();
      Eigen::VectorXd objective = Eigen::VectorXd::Zero(d + 1);
      objective.head(d) = b_inv.col(j);
      // Working set: the points closest to facet j and to the last facet.
      const int take = std::min(n, options.working_set);
      std::vector<int> seed;
      // And the points that the LP checks first: with many points, the hundredth nearest to each of the two facets,
      // then the tenth nearest (see RowConstraints::nearest).
      std::vector<int> sizes;  // decreasing
      if (n > kNearestFrom)
        for (int size : {n / 10, n / 100})
          if (size > take) sizes.push_back(size);
      std::vector<std::vector<int>> nearest(sizes.size());
      for (const Eigen::VectorXd* w : {&now, &last}) {
        std::vector<int> idx(n);
        std::iota(idx.begin(), idx.end(), 0);
        auto closer = [&](int a, int b) { return (*w)(a) < (*w)(b); };
        int end = n;
        for (int size : sizes) {  // then idx[0, size) are the `size` nearest, for each size
          std::nth_element(idx.begin(), idx.begin() + size, idx.begin() + end, closer);
          end = size;
        }
        for (size_t g = 0; g < sizes.size(); ++g) {  // the nearest group first
          std::vector<int>& group = nearest[sizes.size() - 1 - g];
          group.insert(group.end(), idx.begin() + (g + 1 < sizes.size() ? sizes[g + 1] : 0), idx.begin() + sizes[g]);
        }
        std::partial_sort(idx.begin(), idx.begin() + take, idx.begin() + end, closer);
        seed.insert(seed.end(), idx.begin(), idx.begin() + take);
      }
      // Each group in increasing order (memory order), and a point in one group only (the first it is in).
      std::vector<char> grouped(nearest.empty() ? 0 : n, 0);
      for (std::vector<int>& group : nearest) {
        std::sort(group.begin(), group.end());
        group.erase(std::unique(group.begin(), group.end()), group.end());
        group.erase(std::remove_if(group.begin(), group.end(), [&](int i) { return grouped[i]; }), group.end());
        for (int i : group) grouped[i] = 1;
      }
      const Eigen::VectorXd current = x.row(j).transpose();
      Eigen::VectorXd best = current;
      double best_ratio = 1.0;
      // Maximise cᵀy (keeps the orientation); only where that gains nothing, try the flipped orientation (minimise).
      // Measured on horse-gallop H=30 this halves the LPs at no loss in volume.
      const RowConstraints constraints{hom, upper, nearest};
      for (double sign : {1.0, -1.0}) {
        Eigen::VectorXd answer;
        if (!solve_row_lp(solver, constraints, sign * objective, current, seed, answer)) continue;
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
  if (sweeps > 0 && options.joint_steps > 0 && d + 1 <= options.joint_max_handles) {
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
  result.weights.resize(n, d + 1);
  result.weights.noalias() = hom.transpose() * x.transpose();  // (no N by d+1 temporary: 64 MB at 200 000 points)
  result.weights = result.weights.cwiseMax(0.0);
  result.weights.array().colwise() /= result.weights.rowwise().sum().array();
  return result;
}

}  // namespace detail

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
  // this only helps the LPs' conditioning). The covariance by blocks of centred columns, and the points straight into
  // their homogeneous form, so that no other N-column copy is made (each is 64 MB at 200 000 vertices, 40 handles).
  const Eigen::VectorXd mean = coords.rowwise().mean();
  Eigen::MatrixXd covariance = Eigen::MatrixXd::Zero(H, H);
  for (int b = 0; b < n; b += kCovarianceBlock) {
    const Eigen::MatrixXd centred = coords.middleCols(b, std::min(kCovarianceBlock, n - b)).colwise() - mean;
    covariance.noalias() += centred * centred.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(covariance / n);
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
  Eigen::MatrixXd hom(d + 1, n);                                                     // [points; 1], points d by N
  hom.topRows(d).noalias() = basis.transpose() * coords;
  hom.topRows(d).colwise() -= basis.transpose() * mean;
  const Eigen::VectorXd scale =
      (hom.topRows(d).rowwise().maxCoeff() - hom.topRows(d).rowwise().minCoeff()).cwiseMax(1e-300).cwiseInverse();
  hom.topRows(d) = scale.asDiagonal() * hom.topRows(d);
  hom.row(d).setOnes();

  SimplexResult simplex = detail::min_volume_simplex_of(detail::RowLpSolver::dense, hom, options, progress);
  hom = Eigen::MatrixXd();
  // Corners back to affine coordinates on the flat, then to 12P transforms.
  const Eigen::MatrixXd corner_coords =
      (basis * scale.cwiseInverse().asDiagonal() * simplex.corners).colwise() + mean;  // H by (d+1)
  rig.transforms.resize(flat.rows(), H);
  rig.transforms.leftCols(d + 1) = flat * corner_coords;
  if (d + 1 == H) {
    rig.weights = std::move(simplex.weights);
  } else {
    rig.weights = Eigen::MatrixXd::Zero(n, H);
    rig.weights.leftCols(d + 1) = simplex.weights;
  }
  for (int j = d + 1; j < H; ++j) rig.transforms.col(j) = rig.transforms.col(0);  // spare handles, weight 0
  return rig;
}

}  // namespace hyperskin
