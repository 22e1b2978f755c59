// Tests of Step 1 (vertex_transforms.h).
#include <gtest/gtest.h>
#include <hyperskin/synthetic.h>
#include <hyperskin/vertex_transforms.h>

#include <Eigen/Geometry>
#include <algorithm>

using namespace hyperskin;

namespace {
/// The tube moved by one affine map in every pose.
Animation rigidly_moved_tube(bool with_faces) {
  SyntheticOptions so;
  so.handles = 1;
  so.poses = 3;
  so.affine = 0;  // rigid: the deformed normals are the rotated rest normals, so the normal term is exact too
  Animation a = make_synthetic_animation(so).animation;
  if (!with_faces) a.faces.resize(0, 3);
  return a;
}
}  // namespace

TEST(VertexTransforms, OneRigidMotionIsRecoveredAtEveryVertex) {
  for (bool faces : {true, false}) {
    const Animation a = rigidly_moved_tube(faces);
    const VertexTransformsResult r = estimate_vertex_transforms(a);
    ASSERT_EQ(r.transforms.rows(), 12 * a.num_poses());
    ASSERT_EQ(r.transforms.cols(), a.num_vertices());
    // Every vertex's transform maps its rest position to its deformed one, and they all agree.
    for (int i = 0; i < a.num_vertices(); ++i) {
      const Eigen::Map<const Eigen::MatrixXd> x(r.transforms.col(i).data(), 4, 3 * a.num_poses());
      const Eigen::Vector4d v(a.rest(i, 0), a.rest(i, 1), a.rest(i, 2), 1.0);
      EXPECT_LT((x.transpose() * v - a.poses.col(i)).norm(), 1e-9);
    }
    EXPECT_LT(r.errors.maxCoeff(), 1e-9) << "faces " << faces;
    // With normals (faces present) the transform is fully determined, so all vertices give the same one.
    if (faces) {
      EXPECT_LT((r.transforms.colwise() - r.transforms.col(0)).cwiseAbs().maxCoeff(), 1e-6);
    }
  }
}

TEST(VertexTransforms, OneAffineMotionIsRecoveredWithoutTheNormalTerm) {
  SyntheticOptions so;
  so.handles = 1;
  so.poses = 3;
  so.affine = 0.2;
  const Animation a = make_synthetic_animation(so).animation;
  VertexTransformsOptions o;
  o.normal_weight = 0;
  const VertexTransformsResult r = estimate_vertex_transforms(a, o);
  EXPECT_LT(r.errors.maxCoeff(), 1e-9);
  EXPECT_LT((r.transforms.colwise() - r.transforms.col(0)).cwiseAbs().maxCoeff(), 1e-6);
}

TEST(VertexTransforms, PlanarOneRingIsDeterminedByTheNormalTerm) {
  // A flat grid: every one-ring is planar. Without the normal term the normal column is arbitrary (zero-norm
  // pseudoinverse); with it, a rotation of the grid is recovered exactly, normal column included.
  Animation a;
  const int m = 6;
  a.rest.resize(m * m, 3);
  for (int y = 0; y < m; ++y)
    for (int x = 0; x < m; ++x) a.rest.row(y * m + x) << x, y, 0;
  std::vector<Eigen::Vector3i> tris;
  for (int y = 0; y + 1 < m; ++y)
    for (int x = 0; x + 1 < m; ++x) {
      const int v = y * m + x;
      tris.emplace_back(v, v + 1, v + m);
      tris.emplace_back(v + 1, v + m + 1, v + m);
    }
  a.faces.resize(tris.size(), 3);
  for (size_t f = 0; f < tris.size(); ++f) a.faces.row(f) = tris[f].transpose();
  const Eigen::Matrix3d rot = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  a.poses = rot * a.rest.transpose();
  const VertexTransformsResult r = estimate_vertex_transforms(a);
  const Eigen::Map<const Eigen::MatrixXd> x(r.transforms.col(14).data(), 4, 3);
  EXPECT_LT((x.topRows(3).transpose() - rot).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(VertexTransforms, NeighborhoodsAreOneRingsOrNearestNeighbours) {
  Eigen::MatrixXd rest(5, 3);
  rest << 0, 0, 0, 1, 0, 0, 0, 1, 0, 5, 5, 5, 5, 5, 6;
  Eigen::MatrixXi faces(1, 3);
  faces << 0, 1, 2;
  const Neighborhoods n = mesh_neighborhoods(rest, faces, 2);
  EXPECT_EQ(std::vector<int>(n.neighbors.begin() + n.offsets[0], n.neighbors.begin() + n.offsets[1]),
            (std::vector<int>{1, 2}));
  // Vertex 3 is in no face: its 2 nearest neighbours are 4 and then one of the triangle's vertices.
  const std::vector<int> lonely(n.neighbors.begin() + n.offsets[3], n.neighbors.begin() + n.offsets[4]);
  ASSERT_EQ(lonely.size(), 2u);
  EXPECT_NE(std::find(lonely.begin(), lonely.end(), 4), lonely.end());
}

// Found by fuzz/fuzz_fit: a face index outside [0, N) wrote outside the adjacency lists (heap-buffer-overflow).
TEST(VertexTransforms, RejectsFaceIndicesOutOfRange) {
  Eigen::MatrixXd rest(3, 3);
  rest << 0, 0, 0, 1, 0, 0, 0, 1, 0;
  for (int bad : {-1, 3, 1000}) {
    Eigen::MatrixXi faces(2, 3);
    faces << 0, 1, 2, 0, 1, bad;
    EXPECT_THROW(mesh_neighborhoods(rest, faces, 2), Error) << bad;
    Animation a;
    a.rest = rest;
    a.faces = faces;
    a.poses = rest.transpose();  // one pose, equal to the rest pose
    try {
      estimate_vertex_transforms(a);
      ADD_FAILURE() << "no error for face index " << bad;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::InvalidInput);
      EXPECT_NE(std::string(e.what()).find("out of range"), std::string::npos) << e.what();
    }
  }
  Eigen::MatrixXi two_columns(1, 2);
  two_columns << 0, 1;
  EXPECT_THROW(mesh_neighborhoods(rest, two_columns, 2), Error);
}

TEST(VertexTransforms, RejectsEmptyAnimation) {
  Animation a;
  EXPECT_THROW(estimate_vertex_transforms(a), Error);
}
