#include "animation_checks.h"

#include <hyperskin/metrics.h>
#include <hyperskin/refine.h>

#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <numeric>

#include "mesh_graph.h"

namespace hyperskin::detail {

void check_animation(const Animation& a) {
  const int n = a.num_vertices(), P = a.num_poses();
  if (n == 0) throw Error(ErrorCode::InvalidInput, "the animation has no vertices");
  if (P == 0) throw Error(ErrorCode::InvalidInput, "the animation has no poses");
  if (a.rest.cols() != 3 || a.poses.cols() != n || a.poses.rows() != 3 * P)
    throw Error(ErrorCode::InvalidInput, "the rest pose and the poses have different vertex counts");
  if (!a.rest.allFinite() || !a.poses.allFinite())
    throw Error(ErrorCode::InvalidInput, "the animation has NaN or infinite coordinates");
}

std::vector<std::string> describe_degenerate(const Animation& a, int handles) {
  std::vector<std::string> out;
  const int n = a.num_vertices(), P = a.num_poses();
  const double diag = bounding_box_diagonal(a.rest);
  const double tiny = 1e-9 * (diag > 0 ? diag : 1.0);
  if (P == 1) out.push_back("only 1 pose: the rig is fitted to that pose alone and may not generalise");
  bool moves = false;
  for (int p = 0; p < P && !moves; ++p)
    moves = ((a.poses.middleRows(3 * p, 3) - a.rest.transpose()).cwiseAbs().maxCoeff() > tiny);
  if (!moves) out.push_back("no pose differs from the rest pose (a static animation): one handle is enough");
  // A rigid-body animation: in every pose, one rotation + translation of the whole rest pose (Procrustes) reproduces
  // every vertex to 1e-5 of the diagonal (what 6 significant digits in an OBJ file allow).
  if (moves && handles > 1 && n >= 3 && diag > 0) {
    bool rigid = true;
    const Eigen::Vector3d rest_mean = a.rest.colwise().mean().transpose();
    const Eigen::Matrix3Xd x = (a.rest.transpose().colwise() - rest_mean) / diag;
    for (int p = 0; p < P && rigid; ++p) {
      const Eigen::Vector3d mean = a.poses.middleRows(3 * p, 3).rowwise().mean();
      const Eigen::Matrix3Xd y = (a.poses.middleRows(3 * p, 3).colwise() - mean) / diag;
      const Eigen::Matrix3d rot = nearest_rotation(y * x.transpose());
      rigid = (rot * x - y).colwise().norm().maxCoeff() <= 1e-5;
    }
    if (rigid)
      out.push_back(
          "every pose is one rigid motion of the rest pose (a rigid-body animation): one handle is enough");
  }
  // Shape of the rest pose: the singular values of the centred positions.
  if (n >= 3 && diag > 0) {
    const Eigen::MatrixXd centred = a.rest.rowwise() - a.rest.colwise().mean();
    const Eigen::Vector3d sv = Eigen::JacobiSVD<Eigen::MatrixXd>(centred).singularValues();
    if (sv(1) <= 1e-9 * sv(0))
      out.push_back(
          "the rest pose is line-like (all vertices on one line): rotations about that line are undetermined");
    else if (sv(2) <= 1e-9 * sv(0))
      out.push_back("the rest pose is planar: transforms along its normal come from the virtual normal points only");
  }
  // Faces: none at all, vertices in no face, and connected pieces (mesh_graph.h).
  if (a.faces.rows() == 0) {
    out.push_back("no faces (a point cloud): every vertex's neighbourhood is its nearest neighbours");
  } else {
    const Graph graph = mesh_graph(n, a.faces);
    int components = 0, isolated = 0;
    connected_components(graph, n, components);
    for (int i = 0; i < n; ++i) isolated += graph.degree(i) == 0;
    const int pieces = components - isolated;  // (a vertex in no face is a component of its own)
    if (isolated > 0)
      out.push_back(std::to_string(isolated) + " vertices belong to no face: their neighbourhoods are their nearest " +
                    "neighbours");
    if (pieces > 1) out.push_back("the mesh has " + std::to_string(pieces) + " separate pieces");
  }
  // Vertices that coincide with another in the rest pose and in every pose.
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  auto key = [&](int i) { return std::array<double, 3>{a.rest(i, 0), a.rest(i, 1), a.rest(i, 2)}; };
  std::sort(order.begin(), order.end(), [&](int x, int y) { return key(x) < key(y); });
  int duplicates = 0;
  for (int k = 1; k < n; ++k)
    if (key(order[k]) == key(order[k - 1]) && a.poses.col(order[k]) == a.poses.col(order[k - 1])) ++duplicates;
  if (duplicates > 0)
    out.push_back(std::to_string(duplicates) + " vertices duplicate another vertex in every pose (they get the same " +
                  "weights)");
  return out;
}

std::pair<int, int> first_non_rotation(const Eigen::MatrixXd& transforms) {
  for (int j = 0; j < transforms.cols(); ++j)
    for (int p = 0; p < transforms.rows() / 12; ++p) {
      const Eigen::Matrix3d r = transform_at(transforms, p, j).leftCols<3>();
      if ((r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-6 || r.determinant() < 0)
        return {p, j};
    }
  return {-1, -1};
}

}  // namespace hyperskin::detail
