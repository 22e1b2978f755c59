#include <gtest/gtest.h>
#include <hyperskin/io/obj.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "test_util.h"

namespace {

namespace fs = std::filesystem;
using hyperskin::Error;
using hyperskin::ErrorCode;
using namespace hyperskin::io;
using namespace hyperskin::test;

const std::string kTriangle = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";

ObjMesh read_text(const TempDir& dir, const std::string& content) {
  const std::string path = dir.file("mesh.obj");
  write_file(path, content);
  return read_obj(path);
}

TEST(ReadObj, EveryFaceForm) {
  TempDir dir;
  for (const std::string face : {"f 1 2 3", "f 1/1 2/2 3/3", "f 1//4 2//5 3//6", "f 1/1/1 2/2/2 3/3/3"}) {
    const ObjMesh mesh = read_text(dir, kTriangle + "vt 0 0\nvn 0 0 1\n" + face + "\n");
    ASSERT_EQ(mesh.vertices.rows(), 3) << face;
    ASSERT_EQ(mesh.faces.rows(), 1) << face;
    EXPECT_EQ(mesh.faces.row(0), Eigen::RowVector3i(0, 1, 2)) << face;
  }
}

TEST(ReadObj, Coordinates) {
  TempDir dir;
  const ObjMesh mesh = read_text(dir, "v 1.5 -2 3e2\nv +0.25 1e-3 -0\n");
  ASSERT_EQ(mesh.vertices.rows(), 2);
  EXPECT_EQ(mesh.vertices.row(0), Eigen::RowVector3d(1.5, -2, 300));
  EXPECT_EQ(mesh.vertices.row(1), Eigen::RowVector3d(0.25, 1e-3, 0));
  EXPECT_EQ(mesh.faces.rows(), 0);
}

TEST(ReadObj, NegativeIndicesAreRelativeToVerticesSoFar) {
  TempDir dir;
  const ObjMesh mesh = read_text(dir, kTriangle + "f -3 -2 -1\n" + kTriangle + "f -3/-3 -2/-2 -1/-1\nf -6 2 -1\n");
  ASSERT_EQ(mesh.faces.rows(), 3);
  EXPECT_EQ(mesh.faces.row(0), Eigen::RowVector3i(0, 1, 2));
  EXPECT_EQ(mesh.faces.row(1), Eigen::RowVector3i(3, 4, 5));
  EXPECT_EQ(mesh.faces.row(2), Eigen::RowVector3i(0, 1, 5));
}

TEST(ReadObj, PolygonsAreFanTriangulated) {
  TempDir dir;
  const std::string square = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 1.5 0\n";
  const ObjMesh quad = read_text(dir, square + "f 1 2 3 4\n");
  ASSERT_EQ(quad.faces.rows(), 2);
  EXPECT_EQ(quad.faces.row(0), Eigen::RowVector3i(0, 1, 2));
  EXPECT_EQ(quad.faces.row(1), Eigen::RowVector3i(0, 2, 3));
  const ObjMesh pentagon = read_text(dir, square + "f 1 2 3 5 4\n");
  ASSERT_EQ(pentagon.faces.rows(), 3);
  EXPECT_EQ(pentagon.faces.row(2), Eigen::RowVector3i(0, 4, 3));
}

TEST(ReadObj, CrlfCommentsTabsAndOtherStatements) {
  TempDir dir;
  const std::string text =
      "# exported by something\r\n"
      "mtllib scene.mtl\r\n"
      "o body\r\n"
      "\r\n"
      "   \t\r\n"
      "v\t1 2 3 1.0\r\n"         // w is ignored
      "v 4 5 6 0.1 0.2 0.3\r\n"  // so are vertex colours
      "v  7  8  9   # trailing comment\r\n"
      "g group\r\ns 1\r\nusemtl skin\r\nl 1 2\r\np 1\r\nvp 0.5\r\n"
      "f 1 2 3\r\n"
      "f 3 2 1";  // no final line break
  const ObjMesh mesh = read_text(dir, text);
  ASSERT_EQ(mesh.vertices.rows(), 3);
  EXPECT_EQ(mesh.vertices.row(0), Eigen::RowVector3d(1, 2, 3));
  EXPECT_EQ(mesh.vertices.row(1), Eigen::RowVector3d(4, 5, 6));
  EXPECT_EQ(mesh.vertices.row(2), Eigen::RowVector3d(7, 8, 9));
  ASSERT_EQ(mesh.faces.rows(), 2);
  EXPECT_EQ(mesh.faces.row(1), Eigen::RowVector3i(2, 1, 0));
}

TEST(ReadObj, AUtf8ByteOrderMarkIsSkipped) {
  TempDir dir;
  const ObjMesh mesh = read_text(dir, "\xEF\xBB\xBFv 1 2 3\nv 4 5 6\nv 7 8 9\nf 1 2 3\n");
  ASSERT_EQ(mesh.vertices.rows(), 3);  // the first vertex is not lost behind the mark
  EXPECT_EQ(mesh.vertices.row(0), Eigen::RowVector3d(1, 2, 3));
  EXPECT_EQ(mesh.faces.rows(), 1);
}

TEST(ReadObj, FacesMayReferToLaterVertices) {
  TempDir dir;
  const ObjMesh mesh = read_text(dir, "f 1 2 3\n" + kTriangle);
  ASSERT_EQ(mesh.faces.rows(), 1);
  EXPECT_EQ(mesh.faces.row(0), Eigen::RowVector3i(0, 1, 2));
}

TEST(ReadObj, Errors) {
  TempDir dir;
  const std::string path = dir.file("bad.obj");
  const auto check = [&](const std::string& content, ErrorCode code, std::vector<std::string> needles) {
    SCOPED_TRACE(content);
    write_file(path, content);
    needles.push_back(path);
    expect_error([&] { read_obj(path); }, code, needles);
  };
  check("v 0 0 0\nv 1 abc 0\n", ErrorCode::InvalidInput, {":2:", "malformed number 'abc' in 'v' line"});
  check("v 0 0 0\nv 1 2.5x 0\n", ErrorCode::InvalidInput, {":2:", "'2.5x'"});
  check("v 0 0\n", ErrorCode::InvalidInput, {":1:", "fewer than 3"});
  check("v 0 nan 0\n", ErrorCode::InvalidInput, {":1:", "non-finite"});
  check("\n\nv 0 0 -inf\n", ErrorCode::InvalidInput, {":3:", "non-finite"});
  check("v 1e999 0 0\n", ErrorCode::InvalidInput, {":1:", "out of range"});
  check(kTriangle + "f 0 1 2\n", ErrorCode::InvalidInput, {":4:", "index 0"});
  check(kTriangle + "f 1 2 4\n", ErrorCode::InvalidInput, {":4:", "out of range"});
  check(kTriangle + "f 1 2 -4\n", ErrorCode::InvalidInput, {":4:", "before the first vertex"});
  check(kTriangle + "f 1 2 99999999999999999999999\n", ErrorCode::InvalidInput, {":4:", "out of range"});
  check(kTriangle + "f 1 2 3000000000\n", ErrorCode::InvalidInput, {":4:", "out of range"});
  check(kTriangle + "f 1 2\n", ErrorCode::InvalidInput, {":4:", "face with 2 vertices"});
  check(kTriangle + "f\n", ErrorCode::InvalidInput, {":4:", "face with 0 vertices"});
  check(kTriangle + "f 1 x 3\n", ErrorCode::InvalidInput, {":4:", "malformed face index 'x'"});
  check(kTriangle + "f 1 /2 3\n", ErrorCode::InvalidInput, {":4:", "malformed face index"});
  check("", ErrorCode::InvalidInput, {"no vertices"});
  check("# only a comment\nf 1 2 3\n", ErrorCode::InvalidInput, {"no vertices"});
  check("\n  <!DOCTYPE html>\n<html><body>404 Not Found</body></html>\n", ErrorCode::InvalidInput,
        {"not an OBJ file (it starts like HTML or XML: '<!DOCTYPE html>')"});
  check("<?xml version=\"1.0\"?>\r\n<COLLADA/>\r\n", ErrorCode::InvalidInput, {"HTML or XML: '<?xml"});
  check(std::string("v 0 0 0\n\0\x01\x02garbage", 18), ErrorCode::InvalidInput, {"not an OBJ file (binary data)"});
  expect_error([&] { read_obj(dir.file("missing.obj")); }, ErrorCode::Io, {dir.file("missing.obj")});
  expect_error([&] { read_obj(dir.path().string()); }, ErrorCode::Io, {dir.path().string()});
}

TEST(ReadObj, RandomGarbageNeverCrashes) {
  TempDir dir;
  const std::string path = dir.file("garbage.obj");
  std::mt19937 rng(7);
  const std::string alphabet = "vf 0123456789-+./eE#\n\r\tnaix";
  for (int trial = 0; trial < 300; ++trial) {
    std::string text(rng() % 200, ' ');
    for (char& ch : text) ch = alphabet[rng() % alphabet.size()];
    write_file(path, text);
    try {
      const ObjMesh mesh = read_obj(path);
      EXPECT_GT(mesh.vertices.rows(), 0);
      if (mesh.faces.size() > 0) {
        EXPECT_GE(mesh.faces.minCoeff(), 0);
        EXPECT_LT(mesh.faces.maxCoeff(), mesh.vertices.rows());
      }
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::InvalidInput) << e.what();
    }
  }
}

TEST(WriteObj, RoundTrip) {
  TempDir dir;
  const std::string path = dir.file("out.obj");
  const Eigen::MatrixXd vertices = Eigen::MatrixXd::Random(50, 3) * 123.456;
  Eigen::MatrixXi faces(40, 3);
  for (int f = 0; f < faces.rows(); ++f) faces.row(f) << f, f + 1, f + 9;
  write_obj(path, vertices, faces);
  const ObjMesh mesh = read_obj(path);
  ASSERT_EQ(mesh.vertices.rows(), vertices.rows());
  EXPECT_LE((mesh.vertices - vertices).cwiseAbs().maxCoeff(), 1e-6);  // 9 significant digits of values up to 123
  EXPECT_EQ(mesh.faces, faces);

  std::ifstream in(path);
  std::string first;
  std::getline(in, first);
  char expected[100];
  std::snprintf(expected, sizeof expected, "v %.9g %.9g %.9g", vertices(0, 0), vertices(0, 1), vertices(0, 2));
  EXPECT_EQ(first, expected);
}

TEST(WriteObj, PointCloudAndErrors) {
  TempDir dir;
  const std::string path = dir.file("cloud.obj");
  write_obj(path, Eigen::MatrixXd::Ones(4, 3), Eigen::MatrixXi());
  EXPECT_EQ(read_obj(path).vertices.rows(), 4);
  EXPECT_EQ(read_obj(path).faces.rows(), 0);

  const std::string unwritable = dir.file("no/such/dir/x.obj");
  expect_error([&] { write_obj(unwritable, Eigen::MatrixXd::Ones(4, 3), Eigen::MatrixXi()); }, ErrorCode::Io,
               {unwritable});
  expect_error([&] { write_obj(path, Eigen::MatrixXd::Ones(4, 2), Eigen::MatrixXi()); }, ErrorCode::InvalidArgument,
               {path});
  expect_error([&] { write_obj(path, Eigen::MatrixXd::Ones(4, 3), Eigen::MatrixXi::Constant(1, 3, 4)); },
               ErrorCode::InvalidArgument, {path});
}

TEST(NaturalLess, NumericAware) {
  EXPECT_TRUE(natural_less("2.obj", "10.obj"));
  EXPECT_FALSE(natural_less("10.obj", "2.obj"));
  EXPECT_TRUE(natural_less("0001.obj", "0002.obj"));
  EXPECT_TRUE(natural_less("cylinder-2.obj", "cylinder-10.obj"));
  EXPECT_TRUE(natural_less("a2", "a10"));
  EXPECT_TRUE(natural_less("a", "a0"));
  EXPECT_TRUE(natural_less("a9b", "a10a"));
  EXPECT_TRUE(natural_less("pose", "rest"));
  // Equal numbers: shorter first, so that the order stays total.
  EXPECT_TRUE(natural_less("1.obj", "01.obj"));
  EXPECT_FALSE(natural_less("01.obj", "1.obj"));
  EXPECT_FALSE(natural_less("1.obj", "1.obj"));
  EXPECT_TRUE(natural_less("123456789012345678901234567890", "123456789012345678901234567891"));

  std::vector<std::string> names = {"10.obj", "1.obj", "204.obj", "2.obj", "100.obj", "20.obj", "3.obj"};
  std::sort(names.begin(), names.end(), natural_less);
  EXPECT_EQ(names, (std::vector<std::string>{"1.obj", "2.obj", "3.obj", "10.obj", "20.obj", "100.obj", "204.obj"}));
}

TEST(ListObjFiles, NaturalOrderCaseInsensitive) {
  TempDir dir;
  for (const char* name : {"10.obj", "2.obj", "1.OBJ", "notes.txt", "3.obj.bak"})
    write_file(dir.file(name), "v 0 0 0\n");
  const std::vector<std::string> files = list_obj_files(dir.path().string());
  EXPECT_EQ(files, (std::vector<std::string>{dir.file("1.OBJ"), dir.file("2.obj"), dir.file("10.obj")}));
}

TEST(ListObjFiles, AnEntryNamedLikeAPoseThatIsNoFileIsAnError) {
  // Never silently skipped: a directory or a broken link named *.obj would drop a pose from the animation.
  TempDir dir;
  write_file(dir.file("1.obj"), "v 0 0 0\n");
  fs::create_directory(dir.file("2.obj"));
  expect_error([&] { list_obj_files(dir.path().string()); }, ErrorCode::InvalidInput, {"2.obj", "a directory"});
  fs::remove(dir.file("2.obj"));
  fs::create_symlink(dir.file("missing.obj"), dir.file("3.obj"));
  expect_error([&] { list_obj_files(dir.path().string()); }, ErrorCode::InvalidInput, {"3.obj", "broken link"});
}

TEST(ReadObj, TextureCoordinatesPerFaceCorner) {
  TempDir dir;
  const std::string path = dir.file("uv.obj");
  // A quad with a UV seam: vertex 1 has two texture coordinates.
  write_file(path, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\n"
                   "f 1/1 2/2 3/3\nf 1/1 3/5/1 4/4\n");
  const ObjMesh m = read_obj(path);
  ASSERT_EQ(m.texcoords.rows(), 5);
  EXPECT_EQ(m.face_texcoords, (Eigen::MatrixXi(2, 3) << 0, 1, 2, 0, 4, 3).finished());
  // Written back with `vt` and `f a/b`, and read again alike.
  write_obj(dir.file("back.obj"), m.vertices, m.faces, m.texcoords, m.face_texcoords);
  const ObjMesh back = read_obj(dir.file("back.obj"));
  EXPECT_EQ(back.face_texcoords, m.face_texcoords);
  EXPECT_EQ(back.texcoords, m.texcoords);
  // Faces without texture indices, or indices to `vt` lines that do not exist, leave the mesh without them.
  write_file(path, "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1/1 2/2 3/3\n");
  EXPECT_EQ(read_obj(path).texcoords.rows(), 0);
  write_file(path, "v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nf 1/1 2 3\n");
  EXPECT_EQ(read_obj(path).texcoords.rows(), 0);
}

TEST(ListObjFiles, Errors) {
  TempDir dir;
  expect_error([&] { list_obj_files(dir.file("missing")); }, ErrorCode::Io, {dir.file("missing")});
  write_file(dir.file("a.txt"), "");
  expect_error([&] { list_obj_files(dir.file("a.txt")); }, ErrorCode::Io, {dir.file("a.txt")});
  expect_error([&] { list_obj_files(dir.path().string()); }, ErrorCode::InvalidInput, {dir.path().string()});
}

/// Writes a 3-vertex, 1-triangle mesh whose vertex i is (i + offset, 2i, -i).
void write_pose(const std::string& path, double offset, int num_vertices = 3) {
  Eigen::MatrixXd v(num_vertices, 3);
  for (int i = 0; i < num_vertices; ++i) v.row(i) << i + offset, 2 * i, -i;
  write_obj(path, v, Eigen::RowVector3i(0, 1, 2));
}

TEST(ReadAnimation, RestAndPoseDirectory) {
  TempDir dir;
  write_pose(dir.file("rest.obj"), 0.5);
  fs::create_directory(dir.file("poses"));
  for (int p : {1, 2, 10}) write_pose(dir.file("poses/" + std::to_string(p) + ".obj"), p);
  const hyperskin::Animation animation = read_obj_animation(dir.file("rest.obj"), {dir.file("poses")});
  ASSERT_EQ(animation.num_vertices(), 3);
  ASSERT_EQ(animation.num_poses(), 3);
  EXPECT_EQ(animation.pose_names, (std::vector<std::string>{"1", "2", "10"}));
  EXPECT_EQ(animation.faces, Eigen::RowVector3i(0, 1, 2));
  EXPECT_EQ(animation.rest(2, 0), 2.5);
  // Column i is vertex i; rows 3p..3p+2 are pose p's x, y, z.
  EXPECT_EQ(animation.poses.rows(), 9);
  EXPECT_EQ(animation.poses.cols(), 3);
  EXPECT_EQ(animation.poses(3 * 2 + 0, 1), 11.0);  // pose "10", vertex 1, x
  EXPECT_EQ(animation.poses(3 * 1 + 1, 2), 4.0);   // pose "2", vertex 2, y
  EXPECT_EQ(animation.poses(3 * 0 + 2, 2), -2.0);  // pose "1", vertex 2, z
  EXPECT_EQ(animation.pose(2).row(1), Eigen::RowVector3d(11, 2, -1));
}

TEST(ReadAnimation, FirstPoseIsRestWhenNoRestGiven) {
  TempDir dir;
  write_pose(dir.file("f0.obj"), 0);
  // Mixed arguments: a file, then a directory holding the other two.
  fs::create_directory(dir.file("more"));
  write_pose(dir.file("more/f1.obj"), 1);
  write_pose(dir.file("more/f2.obj"), 2);
  const hyperskin::Animation animation = read_obj_animation("", {dir.file("f0.obj"), dir.file("more")});
  EXPECT_EQ(animation.num_poses(), 2);
  EXPECT_EQ(animation.pose_names, (std::vector<std::string>{"f1", "f2"}));
  EXPECT_EQ(animation.rest(0, 0), 0.0);
  EXPECT_EQ(animation.poses(3, 0), 2.0);
  EXPECT_EQ(animation.faces.rows(), 1);
}

TEST(ReadAnimation, Errors) {
  TempDir dir;
  write_pose(dir.file("rest.obj"), 0);
  write_pose(dir.file("1.obj"), 1);
  write_pose(dir.file("2.obj"), 2, 4);
  write_file(dir.file("3.obj"), "v 0 0 0\nv 1 1 x\n");
  expect_error(
      [&] {
        read_obj_animation(dir.file("rest.obj"), {dir.file("1.obj"), dir.file("2.obj")});
      },
      ErrorCode::InvalidInput, {dir.file("2.obj"), "4 vertices", "has 3"});
  // The first failing pose by index is reported, whatever the thread timing.
  for (int trial = 0; trial < 5; ++trial)
    expect_error(
        [&] {
          read_obj_animation(dir.file("rest.obj"), {dir.file("1.obj"), dir.file("3.obj"), dir.file("2.obj")});
        },
        ErrorCode::InvalidInput, {dir.file("3.obj") + ":2:"});
  expect_error([&] { read_obj_animation(dir.file("rest.obj"), {dir.file("missing.obj")}); }, ErrorCode::Io,
               {dir.file("missing.obj")});
  expect_error([&] { read_obj_animation(dir.file("rest.obj"), {}); }, ErrorCode::InvalidInput, {"no pose"});
  expect_error([&] { read_obj_animation("", {dir.file("1.obj")}); }, ErrorCode::InvalidInput, {dir.file("1.obj")});
  expect_error([&] { read_obj_animation("", {}); }, ErrorCode::InvalidInput, {"no pose"});
  fs::create_directory(dir.file("empty"));
  expect_error([&] { read_obj_animation(dir.file("rest.obj"), {dir.file("empty")}); }, ErrorCode::InvalidInput,
               {dir.file("empty")});
}

TEST(ReadAnimation, CylinderDataset) {
  const fs::path root = fs::path(HYPERSKIN_DATA_DIR) / "cylinder";
  if (!fs::exists(root / "rest.obj")) GTEST_SKIP() << "no dataset at " << root;
  const hyperskin::Animation animation = read_obj_animation((root / "rest.obj").string(), {(root / "poses").string()});
  EXPECT_EQ(animation.num_vertices(), 420);
  EXPECT_EQ(animation.num_poses(), 4);
  EXPECT_GT(animation.faces.rows(), 0);
  EXPECT_EQ(animation.pose_names, (std::vector<std::string>{"cylinder-1", "cylinder-2", "cylinder-3", "cylinder-4"}));
  EXPECT_TRUE(animation.poses.allFinite());
}

}  // namespace

TEST(ReadAnimation, APoseWithAnotherFaceCountGivesTheFacesDifferWarning) {
  // Found by the sanitized CLI test: comparing face lists of different lengths was an Eigen size mismatch.
  TempDir dir;
  write_pose(dir.file("rest.obj"), 0.5);
  Eigen::MatrixXd v(3, 3);
  v << 1, 0, 0, 2, 2, -1, 3, 4, -2;
  Eigen::MatrixXi two(2, 3);
  two << 0, 1, 2, 2, 1, 0;
  write_obj(dir.file("1.obj"), v, two);
  std::vector<std::string> warnings;
  const hyperskin::Animation animation = read_obj_animation(dir.file("rest.obj"), {dir.file("1.obj")}, &warnings);
  EXPECT_EQ(animation.faces, Eigen::RowVector3i(0, 1, 2));  // the rest pose's
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("faces differ from the rest pose"), std::string::npos) << warnings[0];
}
