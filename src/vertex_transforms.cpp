#include <hyperskin/metrics.h>
#include <hyperskin/vertex_transforms.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numeric>

#include "detail/parallel.h"

namespace hyperskin {
namespace {

/// k nearest neighbours (by rest position) of each vertex in `queries`, with a uniform grid over the bounding box.
std::vector<std::vector<int>> nearest_neighbors(const Eigen::MatrixXd& points, const std::vector<int>& queries, int k) {
  const int n = static_cast<int>(points.rows());
  k = std::min(k, n - 1);
  std::vector<std::vector<int>> result(queries.size());
  if (k <= 0) return result;
  const Eigen::RowVector3d lo = points.colwise().minCoeff(), hi = points.colwise().maxCoeff();
  const double extent = std::max((hi - lo).maxCoeff(), 1e-300);
  const int cells = std::clamp(static_cast<int>(std::cbrt(n / 2.0)), 1, 128);  // about 2 points per cell
  const double cell = extent / cells * (1 + 1e-9);
  auto cell_of = [&](const Eigen::RowVector3d& p, int axis) {
    return std::clamp(static_cast<int>((p(axis) - lo(axis)) / cell), 0, cells - 1);
  };
  std::vector<std::vector<int>> grid(static_cast<size_t>(cells) * cells * cells);
  auto index = [&](int x, int y, int z) { return (static_cast<size_t>(x) * cells + y) * cells + z; };
  for (int i = 0; i < n; ++i)
    grid[index(cell_of(points.row(i), 0), cell_of(points.row(i), 1), cell_of(points.row(i), 2))].push_back(i);

#pragma omp parallel for schedule(dynamic, 16)
  for (int q = 0; q < static_cast<int>(queries.size()); ++q) {
    const int i = queries[q];
    const Eigen::RowVector3d p = points.row(i);
    const int cx = cell_of(p, 0), cy = cell_of(p, 1), cz = cell_of(p, 2);
    std::vector<std::pair<double, int>> found;
    // Grow the searched cube of cells until it holds k points and the nearest unsearched cell is farther than the
    // k-th distance found.
    for (int ring = 0; ring <= cells; ++ring) {
      for (int x = std::max(0, cx - ring); x <= std::min(cells - 1, cx + ring); ++x)
        for (int y = std::max(0, cy - ring); y <= std::min(cells - 1, cy + ring); ++y)
          for (int z = std::max(0, cz - ring); z <= std::min(cells - 1, cz + ring); ++z) {
            if (std::max({std::abs(x - cx), std::abs(y - cy), std::abs(z - cz)}) != ring) continue;
            for (int j : grid[index(x, y, z)])
              if (j != i) found.emplace_back((points.row(j) - p).squaredNorm(), j);
          }
      if (static_cast<int>(found.size()) >= k) {
        std::nth_element(found.begin(), found.begin() + (k - 1), found.end());
        const double reach = ring * cell;
        if (found[k - 1].first <= reach * reach || ring == cells) break;
      }
    }
    const int m = std::min<int>(k, static_cast<int>(found.size()));
    std::partial_sort(found.begin(), found.begin() + m, found.end());
    for (int t = 0; t < m; ++t) result[q].push_back(found[t].second);
    std::sort(result[q].begin(), result[q].end());
  }
  return result;
}

/// Area-weighted unit vertex normals of the mesh with positions given as 3 rows of `positions` (3 by N) starting at
/// `row`; 0 for vertices in no face or with a degenerate neighbourhood. Only the vertices with slot[i] ≥ 0 are kept:
/// column slot[i] of the 3 by `count` result (so that a coarse Step 1 does not hold every pose's normals).
Eigen::Matrix3Xd vertex_normals(const Eigen::MatrixXd& positions, int row, const Eigen::MatrixXi& faces,
                                const std::vector<int>& slot, int count) {
  Eigen::Matrix3Xd normals = Eigen::Matrix3Xd::Zero(3, count);
  for (int f = 0; f < faces.rows(); ++f) {
    if (slot[faces(f, 0)] < 0 && slot[faces(f, 1)] < 0 && slot[faces(f, 2)] < 0) continue;
    const Eigen::Vector3d a = positions.block<3, 1>(row, faces(f, 0));
    const Eigen::Vector3d b = positions.block<3, 1>(row, faces(f, 1));
    const Eigen::Vector3d c = positions.block<3, 1>(row, faces(f, 2));
    const Eigen::Vector3d n = (b - a).cross(c - a);  // twice the area times the unit normal
    for (int k = 0; k < 3; ++k)
      if (slot[faces(f, k)] >= 0) normals.col(slot[faces(f, k)]) += n;
  }
  for (int i = 0; i < normals.cols(); ++i) {
    const double len = normals.col(i).norm();
    normals.col(i) = len > 0 ? Eigen::Vector3d(normals.col(i) / len) : Eigen::Vector3d::Zero();
  }
  return normals;
}

}  // namespace

Neighborhoods mesh_neighborhoods(const Eigen::MatrixXd& rest, const Eigen::MatrixXi& faces, int k) {
  const int n = static_cast<int>(rest.rows());
  // The faces come from the caller (read_obj checks its own): an index out of range would write outside `adjacent`.
  if (faces.rows() > 0 && faces.cols() != 3)
    throw Error(ErrorCode::InvalidInput, "faces must be F by 3, got " + std::to_string(faces.cols()) + " columns");
  if (faces.size() > 0 && (faces.minCoeff() < 0 || faces.maxCoeff() >= n))
    throw Error(ErrorCode::InvalidInput,
                "face index " + std::to_string(faces.minCoeff() < 0 ? faces.minCoeff() : faces.maxCoeff()) +
                    " out of range (" + std::to_string(n) + " vertices)");
  std::vector<std::vector<int>> adjacent(n);
  for (int f = 0; f < faces.rows(); ++f)
    for (int e = 0; e < 3; ++e) {
      const int a = faces(f, e), b = faces(f, (e + 1) % 3);
      if (a == b) continue;
      adjacent[a].push_back(b);
      adjacent[b].push_back(a);
    }
  std::vector<int> lonely;
  for (int i = 0; i < n; ++i) {
    std::sort(adjacent[i].begin(), adjacent[i].end());
    adjacent[i].erase(std::unique(adjacent[i].begin(), adjacent[i].end()), adjacent[i].end());
    if (adjacent[i].empty()) lonely.push_back(i);
  }
  if (!lonely.empty()) {
    auto knn = nearest_neighbors(rest, lonely, k);
    for (size_t q = 0; q < lonely.size(); ++q) adjacent[lonely[q]] = std::move(knn[q]);
  }
  Neighborhoods result;
  result.offsets.resize(n + 1, 0);
  for (int i = 0; i < n; ++i) result.offsets[i + 1] = result.offsets[i] + static_cast<int>(adjacent[i].size());
  result.neighbors.reserve(result.offsets[n]);
  for (int i = 0; i < n; ++i) result.neighbors.insert(result.neighbors.end(), adjacent[i].begin(), adjacent[i].end());
  return result;
}

VertexTransformsResult estimate_vertex_transforms(const Animation& animation, const VertexTransformsOptions& options,
                                                  const std::vector<int>& only) {
  const int n = animation.num_vertices(), P = animation.num_poses();
  if (n == 0) throw Error(ErrorCode::InvalidInput, "the animation has no vertices");
  if (P == 0) throw Error(ErrorCode::InvalidInput, "the animation has no poses");
  if (options.normal_weight < 0) throw Error(ErrorCode::InvalidArgument, "normal_weight must be >= 0");

  const Eigen::MatrixXd& rest = animation.rest;
  const Eigen::MatrixXd& poses = animation.poses;  // 3P by N
  const Neighborhoods rings = mesh_neighborhoods(rest, animation.faces, options.isolated_neighbors);
  const double diag = bounding_box_diagonal(rest);

  for (int i : only)
    if (i < 0 || i >= n) throw Error(ErrorCode::InvalidArgument, "estimate_vertex_transforms: vertex out of range");
  const int count = only.empty() ? n : static_cast<int>(only.size());
  std::vector<int> column_of(n, -1);  // column of vertex i in the results, or −1
  for (int k = 0; k < count; ++k) column_of[only.empty() ? k : only[k]] = k;

  // Normals of the rest pose and of every deformed pose, for the virtual points along the normal (of the vertices
  // computed only: column column_of[i]).
  const bool use_normals = options.normal_weight > 0 && animation.faces.rows() > 0;
  Eigen::Matrix3Xd rest_normals;
  Eigen::MatrixXd pose_normals;  // 3P by count
  if (use_normals) {
    const Eigen::MatrixXd rest_t = rest.transpose();
    rest_normals = vertex_normals(rest_t, 0, animation.faces, column_of, count);
    pose_normals.resize(3 * P, count);
#pragma omp parallel for schedule(dynamic, 1)
    for (int p = 0; p < P; ++p)
      pose_normals.middleRows(3 * p, 3) = vertex_normals(poses, 3 * p, animation.faces, column_of, count);
  }
  VertexTransformsResult result;
  result.transforms.resize(12 * P, count);
  result.errors.resize(count);
  const int R = 3 * P;

  detail::parallel_blocks(count, 256, [&](int begin, int end) {
    // Reused by every vertex of the block: no allocation in the loop.
    Eigen::MatrixXd rhs(4, R), x(4, R);
    Eigen::VectorXd target(R), residual(R);
    for (int slot = begin; slot < end; ++slot) {
      const int i = only.empty() ? slot : only[slot];
      Eigen::Matrix4d normal_matrix = Eigen::Matrix4d::Zero();
      rhs.setZero();
      auto add_point = [&](const Eigen::Vector4d& vbar, const auto& target, double weight) {
        normal_matrix.noalias() += weight * vbar * vbar.transpose();
        rhs.noalias() += weight * vbar * target.transpose();
      };
      auto homogeneous = [&](int j) { return Eigen::Vector4d(rest(j, 0), rest(j, 1), rest(j, 2), 1.0); };
      add_point(homogeneous(i), poses.col(i), 1.0);
      double edge_sum = 0;
      for (int t = rings.offsets[i]; t < rings.offsets[i + 1]; ++t) {
        const int j = rings.neighbors[t];
        add_point(homogeneous(j), poses.col(j), 1.0);
        edge_sum += (rest.row(j) - rest.row(i)).norm();
      }
      const int ring_size = rings.offsets[i + 1] - rings.offsets[i];
      if (use_normals && ring_size > 0 && rest_normals.col(slot).squaredNorm() > 0) {
        const double h = edge_sum / ring_size;
        for (double side : {-1.0, 1.0}) {
          Eigen::Vector4d vbar = homogeneous(i);
          vbar.head<3>() += side * h * rest_normals.col(slot);
          target = poses.col(i) + side * h * pose_normals.col(slot);
          add_point(vbar, target, options.normal_weight);
        }
      }
      // Solve M X = R for all 3P right-hand sides; fall back to the pseudoinverse when M is singular (a line-like or
      // single-point neighbourhood).
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> eig(normal_matrix);
      const Eigen::Vector4d ev = eig.eigenvalues();
      const double cutoff = 1e-12 * std::max(ev(3), 1e-300);
      Eigen::Vector4d inv = Eigen::Vector4d::Zero();
      for (int k = 0; k < 4; ++k)
        if (ev(k) > cutoff) inv(k) = 1.0 / ev(k);
      x.noalias() = eig.eigenvectors() * inv.asDiagonal() * (eig.eigenvectors().transpose() * rhs);
      result.transforms.col(slot) = Eigen::Map<const Eigen::VectorXd>(x.data(), 12 * P);

      // Residual over the real neighbourhood (not the virtual points), as the authors measure it.
      auto squared_residual = [&](int j) {
        residual.noalias() = x.transpose() * homogeneous(j);
        residual -= poses.col(j);
        return residual.squaredNorm();
      };
      double cost = squared_residual(i);
      for (int t = rings.offsets[i]; t < rings.offsets[i + 1]; ++t) cost += squared_residual(rings.neighbors[t]);
      result.errors(slot) = std::sqrt(cost / (P * diag * diag));
    }
  });
  return result;
}

}  // namespace hyperskin
