// Tests of the scene and point-cache readers (io/scene.h, io/point_cache.h, io/animation.h) on files that real
// exporters wrote: Debian's Blender builds a skinned tube, a prop parented to a bone and a grid with animated shape
// keys (tests/blender/make_fixtures.py) and exports them with its own FBX, glTF, Collada, PC2, MDD and OBJ exporters.
// hyperskin must read each and recover the rig that made it (E_RMS below 1e-3 with the true number of bones).
#include <gtest/gtest.h>
#include <hyperskin/fit.h>
#include <hyperskin/io/animation.h>
#include <hyperskin/io/npy.h>
#include <hyperskin/io/obj.h>
#include <hyperskin/io/point_cache.h>
#include <hyperskin/io/scene.h>
#include <hyperskin/synthetic.h>
#include <tiny_gltf.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "test_util.h"

#ifndef HYPERSKIN_BLENDER
#define HYPERSKIN_BLENDER ""
#endif

namespace {

namespace fs = std::filesystem;
using namespace hyperskin;
using namespace hyperskin::test;

/// The fixtures, made once for all tests by Blender (or empty when Blender is not installed).
class Blender : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (std::string(HYPERSKIN_BLENDER).empty()) return;
    dir_ = new TempDir("hyperskin_blender");
    const std::string command = std::string(HYPERSKIN_BLENDER) +
                                " -b --factory-startup --python-exit-code 1 --python " HYPERSKIN_SOURCE_DIR
                                "/tests/blender/make_fixtures.py -- " + dir_->path().string() + " > " +
                                dir_->file("blender.log") + " 2>&1";
    made_ = std::system(command.c_str()) == 0;
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  void SetUp() override {
    if (std::string(HYPERSKIN_BLENDER).empty()) GTEST_SKIP() << "Blender is not installed (scripts/install-deps.sh)";
    ASSERT_TRUE(made_) << "Blender could not make the fixtures: " << read_file(dir_->file("blender.log"));
  }
  static std::string file(const std::string& name) { return dir_->file(name); }

  /// The dense fit's E_RMS with H handles.
  static double fitted_error(const Animation& a, int handles) {
    FitOptions o;
    o.handles = handles;
    return fit(a, o).metrics.e_rms;
  }

  static TempDir* dir_;
  static bool made_;
};

TempDir* Blender::dir_ = nullptr;
bool Blender::made_ = false;

constexpr int kTubeVertices = 1872, kPropVertices = 8, kFrames = 20;

TEST_F(Blender, SkinnedSceneFromEachExporterIsRecovered) {
  for (const char* name : {"skinned.glb", "skinned.fbx", "skinned.dae"}) {
    SCOPED_TRACE(name);
    std::vector<std::string> warnings;
    const Animation a = io::read_animation({file(name)}, {}, &warnings);
    // The tube and the prop, welded back to Blender's own vertices (the exporters split them at UV seams and
    // sharp edges), 20 frames at 24 fps.
    EXPECT_EQ(a.num_vertices(), kTubeVertices + kPropVertices);
    EXPECT_EQ(a.num_poses(), kFrames);
    EXPECT_NEAR(a.frames_per_second, 24, 1e-3);
    ASSERT_EQ(a.times.size(), static_cast<size_t>(kFrames));
    EXPECT_NEAR(a.times[1] - a.times[0], 1 / 24.0, 1e-5);
    ASSERT_EQ(a.mesh_names.size(), 2u);
    EXPECT_TRUE(std::find(a.mesh_names.begin(), a.mesh_names.end(), "Tube") != a.mesh_names.end());
    EXPECT_TRUE(std::find(a.mesh_names.begin(), a.mesh_names.end(), "Prop") != a.mesh_names.end());
    EXPECT_GT(a.texcoords.rows(), 0);
    EXPECT_EQ(a.face_texcoords.rows(), a.faces.rows());
    // 3 bones move the tube, and the prop with the last one: exactly linear blend skinning with 3 handles.
    EXPECT_LT(fitted_error(a, 3), 1e-3);
  }
}

TEST_F(Blender, OneMeshOfTheSceneAndSomeFrames) {
  io::AnimationSource source;
  source.scene.meshes = {"Tube"};
  source.scene.frames = "5:15:2";
  const Animation a = io::read_animation({file("skinned.glb")}, source);
  EXPECT_EQ(a.num_vertices(), kTubeVertices);
  ASSERT_EQ(a.num_poses(), 6);  // frames 5, 7, ..., 15
  EXPECT_EQ(a.pose_names.front(), "0005");
  EXPECT_EQ(a.pose_names.back(), "0015");
  EXPECT_NEAR(a.times[1] - a.times[0], 2 / 24.0, 1e-9);
  EXPECT_EQ(a.frames_per_second, 24);  // snapped from the float keyframe times
  // Resampled at 12 fps: about half the keyframes, the same motion (still 3 bones).
  source = {};
  source.scene.frames_per_second = 12;
  const Animation b = io::read_animation({file("skinned.fbx")}, source);
  EXPECT_EQ(b.num_poses(), 10);
  EXPECT_LT(fitted_error(b, 3), 1e-3);
  source = {};
  source.scene.meshes = {"NoSuchMesh"};
  expect_error([&] { io::read_animation({file("skinned.glb")}, source); }, ErrorCode::InvalidArgument,
               {"skinned.glb", "none of the meshes"});
  source = {};
  source.scene.frames = "100:200";
  expect_error([&] { io::read_animation({file("skinned.glb")}, source); }, ErrorCode::InvalidArgument,
               {"frames", "outside the animation"});
  source.scene.frames = "5-8";
  expect_error([&] { io::read_animation({file("skinned.glb")}, source); }, ErrorCode::InvalidArgument,
               {"frames", "A:B"});
}

TEST_F(Blender, ShapeKeyAnimationFromGltf) {
  // Two animated shape keys: each vertex moves along a combination of two offsets, which 3·2 + 1 = 7 affine
  // handles reproduce exactly.
  const Animation a = io::read_animation({file("shapes.glb")});
  EXPECT_EQ(a.num_vertices(), 99);
  EXPECT_EQ(a.num_poses(), 12);
  EXPECT_LT(fitted_error(a, 7), 1e-3);
  // Assimp 5.2 reads FBX blend shapes but not their animation: a clear error that says what to export instead.
  expect_error([&] { io::read_animation({file("shapes.fbx")}); }, ErrorCode::InvalidInput,
               {"shapes.fbx", "blend shapes", "export glTF"});
}

TEST_F(Blender, PointCachesWithTheirRestMesh) {
  io::AnimationSource source;
  source.rest = file("skinned_rest.obj");
  for (const char* name : {"skinned.pc2", "skinned.mdd"}) {
    SCOPED_TRACE(name);
    const Animation a = io::read_animation({file(name)}, source);
    EXPECT_EQ(a.num_vertices(), kTubeVertices);
    EXPECT_EQ(a.num_poses(), kFrames);
    EXPECT_GT(a.texcoords.rows(), 0);  // from the rest OBJ
    // float32 positions: the error floor is their rounding.
    EXPECT_LT(fitted_error(a, 3), 1e-3);
  }
  const Animation mdd = io::read_animation({file("skinned.mdd")}, source);
  EXPECT_NEAR(mdd.frames_per_second, 24, 1e-3);
  const Animation pc2 = io::read_animation({file("skinned.pc2")}, source);
  EXPECT_EQ(pc2.pose_names.front(), "0001");  // PC2's start frame
  EXPECT_EQ(pc2.frames_per_second, 0);        // PC2 has no frame rate
  // A point cache holds no faces: without the rest mesh it is a usage error that says so.
  expect_error([&] { io::read_animation({file("skinned.pc2")}); }, ErrorCode::InvalidArgument,
               {"skinned.pc2", "holds no faces", "rest"});
  // A scene file as the rest of the cache (its mesh Tube): the same vertices, once welded, in the same order.
  source.rest = file("skinned.glb");
  source.scene.meshes = {"Tube"};
  const Animation from_scene = io::read_animation({file("skinned.mdd")}, source);
  EXPECT_EQ(from_scene.num_vertices(), kTubeVertices);
  EXPECT_LT(fitted_error(from_scene, 3), 1e-3);
}

TEST_F(Blender, StaticSceneAndSeveralTakes) {
  expect_error([&] { io::read_animation({file("static.glb")}); }, ErrorCode::InvalidInput,
               {"static.glb", "no animation"});
  // Two animations: an error listing them unless one is chosen, by name or index.
  tinygltf::TinyGLTF loader;
  tinygltf::Model model;
  std::string err, warn;
  ASSERT_TRUE(loader.LoadBinaryFromFile(&model, &err, &warn, file("skinned.glb"))) << err;
  ASSERT_EQ(model.animations.size(), 1u);
  model.animations.push_back(model.animations[0]);
  model.animations[0].name = "Walk";
  model.animations[1].name = "Run";
  ASSERT_TRUE(loader.WriteGltfSceneToFile(&model, file("takes.glb"), true, true, false, true));
  expect_error([&] { io::read_animation({file("takes.glb")}); }, ErrorCode::InvalidArgument,
               {"takes.glb", "2 animations", "take", "0 'Walk'", "1 'Run'"});
  io::AnimationSource source;
  source.scene.take = "Run";
  EXPECT_EQ(io::read_animation({file("takes.glb")}, source).num_poses(), kFrames);
  source.scene.take = "1";
  EXPECT_EQ(io::read_animation({file("takes.glb")}, source).num_poses(), kFrames);
  source.scene.take = "Jump";
  expect_error([&] { io::read_animation({file("takes.glb")}, source); }, ErrorCode::InvalidArgument,
               {"take", "'Jump'", "0 'Walk'"});
}

// ---- Inputs that need no Blender.

TEST(PointCache, WriteThenReadAndEveryHeaderFieldChecked) {
  TempDir dir;
  SyntheticOptions o;
  o.poses = 4;
  o.rings = 4;
  o.segments = 5;
  const Animation a = make_synthetic_animation(o).animation;
  io::write_pc2(dir.file("a.pc2"), a.poses, 10, 2);
  io::write_mdd(dir.file("a.mdd"), a.poses, {0, 0.5, 1, 1.5});
  const io::PointCache pc2 = io::read_pc2(dir.file("a.pc2")), mdd = io::read_mdd(dir.file("a.mdd"));
  EXPECT_LT((pc2.poses - a.poses).cwiseAbs().maxCoeff(), 1e-6);  // float32
  EXPECT_EQ(pc2.poses, mdd.poses);
  EXPECT_EQ(pc2.frames, (std::vector<double>{10, 12, 14, 16}));
  EXPECT_EQ(mdd.times, (std::vector<double>{0, 0.5, 1, 1.5}));

  const std::string good = read_file(dir.file("a.pc2"));
  auto pc2_error = [&](std::string bytes, const std::string& needle) {
    SCOPED_TRACE(needle);
    write_file(dir.file("bad.pc2"), bytes);
    expect_error([&] { io::read_pc2(dir.file("bad.pc2")); }, ErrorCode::InvalidInput, {dir.file("bad.pc2"), needle});
  };
  pc2_error("", "no POINTCACHE2 signature");
  pc2_error("POINTCACHE3" + good.substr(11), "no POINTCACHE2 signature");
  std::string v = good;
  v[12] = 2;
  pc2_error(v, "version 2");
  std::string huge = good;
  huge[16] = '\xff', huge[17] = '\xff', huge[18] = '\xff', huge[19] = '\x7f';  // 2^31 − 1 points
  pc2_error(huge, "shorter than its header promises");
  std::string negative = good;
  negative[31] = '\xff';  // samples < 0
  pc2_error(negative, "negative");
  pc2_error(good.substr(0, good.size() - 4), "shorter than its header promises");
  pc2_error(good + "xxxx", "bytes after the frames");
  std::string rate = good;
  rate[24] = rate[25] = rate[26] = rate[27] = 0;  // sample rate 0
  pc2_error(rate, "sample rate");

  const std::string mgood = read_file(dir.file("a.mdd"));
  auto mdd_error = [&](std::string bytes, const std::string& needle) {
    SCOPED_TRACE(needle);
    write_file(dir.file("bad.mdd"), bytes);
    expect_error([&] { io::read_mdd(dir.file("bad.mdd")); }, ErrorCode::InvalidInput, {dir.file("bad.mdd"), needle});
  };
  mdd_error("abc", "shorter than its header");
  mdd_error(mgood.substr(0, 20), "shorter than its header promises");
  mdd_error(mgood.substr(0, mgood.size() - 1), "shorter than its header promises");
  std::string backwards = mgood;
  std::swap(backwards[12], backwards[16]);  // times 0.5 and 1 swapped... as bytes: the first bytes of two floats
  std::swap(backwards[13], backwards[17]);
  mdd_error(backwards, "not increasing");
  std::string nan = mgood;
  const std::size_t first_x = 8 + 4 * 4;
  nan[first_x] = '\x7f', nan[first_x + 1] = '\xc0';  // big-endian NaN
  mdd_error(nan, "non-finite position");
}

TEST(NumpyInput, PosesRestAndFacesAsArrays) {
  TempDir dir;
  SyntheticOptions o;
  o.poses = 3;
  o.rings = 4;
  o.segments = 5;
  const Animation a = make_synthetic_animation(o).animation;
  const int n = a.num_vertices(), P = a.num_poses();
  std::vector<double> poses(static_cast<size_t>(P) * n * 3), rest(static_cast<size_t>(n) * 3);
  for (int p = 0; p < P; ++p)
    for (int i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c) poses[(static_cast<size_t>(p) * n + i) * 3 + c] = a.poses(3 * p + c, i);
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) rest[static_cast<size_t>(i) * 3 + c] = a.rest(i, c);
  std::vector<double> faces;
  for (Eigen::Index f = 0; f < a.faces.rows(); ++f)
    for (int c = 0; c < 3; ++c) faces.push_back(a.faces(f, c));
  io::write_npy(dir.file("poses.npy"), {P, n, 3}, poses.data());
  io::write_npy(dir.file("rest.npy"), {n, 3}, rest.data());
  io::write_npy(dir.file("faces.npy"), {a.faces.rows(), 3}, faces.data());
  io::AnimationSource source;
  source.rest = dir.file("rest.npy");
  source.faces = dir.file("faces.npy");
  source.scene.frames_per_second = 30;
  const Animation b = io::read_animation({dir.file("poses.npy")}, source);
  EXPECT_EQ(b.rest, a.rest);
  EXPECT_EQ(b.poses, a.poses);
  EXPECT_EQ(b.faces, a.faces);
  EXPECT_EQ(b.times, (std::vector<double>{0, 1 / 30.0, 2 / 30.0}));
  // Without a rest, the first pose is the rest pose (as for OBJ folders).
  const Animation c = io::read_animation({dir.file("poses.npy")});
  EXPECT_EQ(c.num_poses(), P - 1);
  // Bad arrays: named, with the shape they must have.
  io::write_npy(dir.file("flat.npy"), {n, 3}, rest.data());
  expect_error([&] { io::read_animation({dir.file("flat.npy")}); }, ErrorCode::InvalidInput,
               {"flat.npy", "P by N by 3"});
  faces[4] = n + 7;
  io::write_npy(dir.file("bad_faces.npy"), {a.faces.rows(), 3}, faces.data());
  source.faces = dir.file("bad_faces.npy");
  expect_error([&] { io::read_animation({dir.file("poses.npy")}, source); }, ErrorCode::InvalidInput,
               {"bad_faces.npy", "face 1"});
  // Scene options with other inputs, several inputs of a single-input kind.
  source = {};
  source.scene.take = "Walk";
  expect_error([&] { io::read_animation({dir.file("poses.npy")}, source); }, ErrorCode::InvalidArgument,
               {"take", "scene files"});
  expect_error([&] { io::read_animation({dir.file("poses.npy"), dir.file("poses.npy")}); }, ErrorCode::InvalidInput,
               {"the only input"});
  write_file(dir.file("notes.txt"), "hello");
  expect_error([&] { io::read_animation({dir.file("notes.txt")}); }, ErrorCode::InvalidInput,
               {"notes.txt", "not a format hyperskin reads"});
}

TEST(GltfScene, GarbageAndTruncatedFilesAreErrors) {
  for (const std::string& bytes : {std::string(""), std::string("glTF\x02\0\0\0garbage", 15), std::string("{ not json"),
                                   std::string("{\"asset\": {\"version\": \"2.0\"}}")})
    expect_error([&] { io::parse_gltf_scene(bytes, "bad.gltf"); }, ErrorCode::InvalidInput, {"bad.gltf"});
}

}  // namespace
