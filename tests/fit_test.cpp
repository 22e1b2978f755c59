// Tests of the whole pipeline (fit.h) on synthetic animations and, where present, ../shared/data/cylinder.
#include <gtest/gtest.h>
#include <hyperskin/fit.h>
#include <hyperskin/io/dmat.h>
#include <hyperskin/io/obj.h>
#include <hyperskin/skinning.h>
#include <hyperskin/synthetic.h>
#include <omp.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <filesystem>
#include <numeric>
#include <random>
#include <tuple>

#include "exact_rigs.h"

using namespace hyperskin;
using hyperskin::test::rigid_tube;
using hyperskin::test::four_pieces;
using hyperskin::test::side_by_side;

namespace {

void expect_valid_weights(const Eigen::MatrixXd& w) {
  EXPECT_GE(w.minCoeff(), -1e-9);
  EXPECT_LT((w.rowwise().sum().array() - 1.0).abs().maxCoeff(), 1e-9);
}

/// Smallest max-abs difference between the columns of a and b over all column permutations.
double permuted_max_difference(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  std::vector<int> perm(a.cols());
  std::iota(perm.begin(), perm.end(), 0);
  double best = 1e300;
  do {
    double worst = 0;
    for (int j = 0; j < a.cols(); ++j) worst = std::max(worst, (a.col(j) - b.col(perm[j])).cwiseAbs().maxCoeff());
    best = std::min(best, worst);
  } while (std::next_permutation(perm.begin(), perm.end()));
  return best;
}

/// A tube of 4 rigid bones in 8 poses.
SyntheticAnimation rigid_four_bone_tube() {
  SyntheticOptions so;
  so.handles = 4;
  so.poses = 8;
  so.affine = 0.0;
  so.seed = 7;
  return make_synthetic_animation(so);
}

}  // namespace

TEST(Fit, ExactSyntheticAffineTubeIsReconstructed) {
  SyntheticOptions so;
  so.handles = 5;
  so.poses = 10;
  so.affine = 0.1;
  const SyntheticAnimation s = make_synthetic_animation(so);
  FitOptions fo;
  fo.handles = 5;
  const FitResult r = fit(s.animation, fo);
  EXPECT_LT(r.metrics.e_rms, 1e-3);
  expect_valid_weights(r.rig.weights);
  // The reported metrics are those of the rig's own reconstruction.
  const Eigen::MatrixXd again = skin(s.animation.rest, r.rig);
  EXPECT_NEAR(compare_animations(s.animation.rest, s.animation.poses, again).e_rms, r.metrics.e_rms, 1e-12);
}

TEST(Fit, ExactSyntheticRigidTubeIsReconstructed) {
  const SyntheticAnimation s = rigid_four_bone_tube();
  FitOptions fo;
  fo.handles = 4;
  const FitResult r = fit(s.animation, fo);
  EXPECT_LT(r.metrics.e_rms, 1e-3);
  expect_valid_weights(r.rig.weights);
}

// A rigid fit's Step 2 starts from rigid motions of the trajectories: Step 1 does not run (and says so), unless no
// such start applies (one handle), where it runs as before.
TEST(Fit, RigidFitsRunStepOneOnlyWhereAStartNeedsIt) {
  const SyntheticAnimation s = rigid_four_bone_tube();
  auto run = [&](int handles, std::vector<std::string>& step1) {
    FitOptions fo;
    fo.handles = handles;
    fo.refine.rigid = true;
    return fit(s.animation, fo, [&](const Progress& p) {
      if (p.stage == "vertex_transforms") step1.push_back(p.message);
      return true;
    });
  };
  std::vector<std::string> four, one;
  const FitResult r = run(4, four);
  EXPECT_EQ(r.seconds_vertex_transforms, 0.0);
  ASSERT_EQ(four.size(), 1u);
  EXPECT_NE(four[0].find("not needed"), std::string::npos);
  EXPECT_LT(r.metrics.e_rms, 1e-3);
  const FitResult single = run(1, one);
  EXPECT_GT(single.seconds_vertex_transforms, 0.0);
  ASSERT_EQ(one.size(), 1u);  // (one handle: no rigid start applies, known beforehand)
  EXPECT_EQ(one[0], "per-vertex transforms estimated");
  expect_valid_weights(single.rig.weights);
  EXPECT_EQ(single.start, "pca");
  // Where the trajectories may be an exact rig's (a character's joints: fewer dimensions than 4H), Step 2 asks for
  // the transforms for its PCA starts, and Step 1 runs after all. (A character of 7200 vertices: on one of 576, too
  // small a problem, Step 2's start from a rigid refinement is exact first and no PCA start runs.)
  SyntheticCharacterOptions co;
  co.poses = 20;
  co.rings_per_bone = 100;
  std::vector<std::string> character;
  FitOptions fo;
  fo.handles = 6;
  fo.refine.rigid = true;
  const FitResult c = fit(make_synthetic_character(co).animation, fo, [&](const Progress& p) {
    if (p.stage == "vertex_transforms") character.push_back(p.message);
    return true;
  });
  ASSERT_EQ(character.size(), 2u);
  EXPECT_NE(character[0].find("not needed"), std::string::npos);
  EXPECT_NE(character[1].find("after all"), std::string::npos);
  EXPECT_GT(c.seconds_vertex_transforms, 0.0);
  EXPECT_LT(c.metrics.e_rms, 1e-3);
}

// Step 2's start from a rigid refinement (small problems) can win and still lead to a worse rig: where it won and the
// rig is not exact, fit() fits again without the extra starts and keeps the better rig. Tubes of 6 to 8 bones with
// 4 or 6 poses and at most 2 influences (no exact rig); which of them refit depends on rounding (GCC: all 6 below).
TEST(Fit, ARigThatIsNotExactFromTheRefinedStartIsFittedAgainWithoutTheExtraStarts) {
  int refitted = 0;
  for (const auto& [bones, poses, seed] : {std::tuple{6, 4, 1u}, std::tuple{6, 4, 3u}, std::tuple{6, 6, 1u},
                                           std::tuple{7, 4, 3u}, std::tuple{8, 6, 2u}, std::tuple{8, 6, 3u}}) {
    SyntheticOptions so;
    so.handles = bones;
    so.poses = poses;
    so.rings = 24;
    so.segments = 12;
    so.seed = seed;
    const Animation a = make_synthetic_animation(so).animation;
    FitOptions fo;
    fo.handles = bones;
    fo.refine.rigid = true;
    fo.refine.max_influences = 2;
    double first = -1;
    int refits = 0;
    const FitResult r = fit(a, fo, [&](const Progress& p) {
      if (p.message.find("fitting again without the extra starts") != std::string::npos) ++refits, first = p.error;
      return true;
    });
    expect_valid_weights(r.rig.weights);
    EXPECT_LE(refits, 1);
    if (refits == 0) {
      EXPECT_EQ(r.refit_without_extra_starts, "");
      continue;
    }
    ++refitted;
    EXPECT_GT(first, 1e-3);
    fo.closest_flat.no_extra_starts = true;
    const FitResult plain = fit(a, fo);
    EXPECT_EQ(r.metrics.e_rms, std::min(first, plain.metrics.e_rms)) << bones << " bones, " << poses << " poses";
    // The result says which fit it is.
    EXPECT_EQ(r.refit_without_extra_starts, plain.metrics.e_rms < first ? "kept" : "dropped");
    EXPECT_EQ(r.start, r.refit_without_extra_starts == "kept" ? plain.start : "refined_clusters");
    EXPECT_EQ(plain.refit_without_extra_starts, "");
  }
  EXPECT_GE(refitted, 2);
}

TEST(Fit, ResultDoesNotDependOnUnits) {
  SyntheticOptions so;
  so.handles = 3;
  so.poses = 6;
  so.noise = 1e-3;  // not exact, so that the error is a real number to compare
  SyntheticAnimation s = make_synthetic_animation(so);
  FitOptions fo;
  fo.handles = 3;
  const FitResult a = fit(s.animation, fo);
  Animation scaled = s.animation;
  scaled.rest = scaled.rest * 1000.0;
  scaled.rest.col(0).array() += 5e4;
  scaled.poses *= 1000.0;
  for (int p = 0; p < scaled.num_poses(); ++p) scaled.poses.row(3 * p).array() += 5e4;
  const FitResult b = fit(scaled, fo);
  EXPECT_NEAR(a.metrics.e_rms, b.metrics.e_rms, 1e-6 * a.metrics.e_rms);
}

TEST(Fit, MoreHandlesNeverFitWorseOnNoisyData) {
  SyntheticOptions so;
  so.handles = 4;
  so.poses = 8;
  so.noise = 2e-3;
  const SyntheticAnimation s = make_synthetic_animation(so);
  double previous = 1e300;
  for (int h : {1, 2, 4, 6}) {
    FitOptions fo;
    fo.handles = h;
    const FitResult r = fit(s.animation, fo);
    expect_valid_weights(r.rig.weights);
    EXPECT_LE(r.metrics.e_rms, previous * 1.0001) << "H=" << h;
    previous = r.metrics.e_rms;
  }
}

TEST(Fit, RejectsBadArguments) {
  const SyntheticAnimation s = make_synthetic_animation({});
  FitOptions fo;
  fo.handles = 0;
  EXPECT_THROW(fit(s.animation, fo), Error);
  fo.handles = s.animation.num_vertices() + 1;
  EXPECT_THROW(fit(s.animation, fo), Error);
  Animation bad = s.animation;
  bad.poses(4, 7) = std::nan("");
  fo.handles = 2;
  try {
    fit(bad, fo);
    FAIL() << "NaN accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::InvalidInput);
    EXPECT_NE(std::string(e.what()).find("NaN"), std::string::npos);
  }
}

TEST(Fit, SameResultForOneAndTwoThreads) {
  SyntheticOptions so;
  so.handles = 4;
  so.noise = 1e-3;
  so.rings = 80;  // enough vertices for several parallel blocks
  const SyntheticAnimation s = make_synthetic_animation(so);
  FitOptions fo;
  fo.handles = 4;
  omp_set_num_threads(1);
  const FitResult a = fit(s.animation, fo);
  omp_set_num_threads(2);
  const FitResult b = fit(s.animation, fo);
  EXPECT_EQ(a.metrics.e_rms, b.metrics.e_rms);
  EXPECT_EQ((a.rig.weights - b.rig.weights).cwiseAbs().maxCoeff(), 0.0);
}

TEST(Fit, CylinderDatasetRecoversTheTrueRig) {
  const std::string dir = std::string(HYPERSKIN_DATA_DIR) + "/cylinder";
  if (!std::filesystem::exists(dir + "/rest.obj")) GTEST_SKIP() << "no " << dir;
  const Animation a = io::read_obj_animation(dir + "/rest.obj", {dir + "/poses"});
  FitOptions fo;
  fo.handles = 4;
  fo.simplex.max_sweeps = 200;  // run the simplex to convergence: the weights, not just the error, are compared
  fo.simplex.relative_tolerance = 1e-9;
  const FitResult r = fit(a, fo);
  EXPECT_LT(r.metrics.e_rms, 0.01);
  expect_valid_weights(r.rig.weights);
  const Eigen::MatrixXd truth = io::read_dmat(dir + "/truth/weights.dmat");
  EXPECT_LT(permuted_max_difference(r.rig.weights, truth), 0.01);
}

// Degenerate but legal animations: a result with valid weights, never a crash, a hang or NaN.
class DegenerateFit : public ::testing::Test {
 protected:
  static SyntheticAnimation tube(int poses) {
    SyntheticOptions so;
    so.handles = 3;
    so.poses = poses;
    so.rings = 20;
    so.segments = 12;
    return make_synthetic_animation(so);
  }
  static FitResult run(const Animation& a, int handles) {
    FitOptions fo;
    fo.handles = handles;
    FitResult r = fit(a, fo);
    EXPECT_TRUE(r.rig.weights.allFinite());
    EXPECT_TRUE(r.rig.transforms.allFinite());
    expect_valid_weights(r.rig.weights);
    return r;
  }
  /// True if one of the fit's warnings contains `text`.
  static bool warns(const FitResult& r, const std::string& text) {
    for (const auto& w : r.warnings)
      if (w.find(text) != std::string::npos) return true;
    return false;
  }
};

TEST_F(DegenerateFit, SinglePose) {
  // One pose gives each vertex only 3 equations, so the flat converges slowly (0.002 after the 300 iterations).
  const FitResult r = run(tube(1).animation, 3);
  EXPECT_LT(r.metrics.e_rms, 0.01);
  EXPECT_TRUE(warns(r, "only 1 pose"));
}

TEST_F(DegenerateFit, StaticAnimation) {
  Animation a = tube(4).animation;
  for (int p = 0; p < a.num_poses(); ++p) a.poses.middleRows(3 * p, 3) = a.rest.transpose();
  const FitResult r = run(a, 3);
  EXPECT_LT(r.metrics.e_rms, 1e-6);
  EXPECT_TRUE(warns(r, "static animation"));
}

TEST_F(DegenerateFit, PointCloudWithoutFaces) {
  Animation a = tube(4).animation;
  a.faces.resize(0, 3);
  const FitResult r = run(a, 3);
  EXPECT_LT(r.metrics.e_rms, 1e-3);
  EXPECT_TRUE(warns(r, "point cloud"));
}

TEST_F(DegenerateFit, OneHandle) {
  const FitResult r = run(tube(4).animation, 1);
  EXPECT_EQ(r.rig.weights.cols(), 1);
  EXPECT_GT(r.metrics.e_rms, 0.0);
}

TEST_F(DegenerateFit, MoreHandlesThanThePosesDetermine) {
  const FitResult r = run(tube(2).animation, 10);  // 3P + 1 = 7
  EXPECT_FALSE(r.warnings.empty());
  EXPECT_LT(r.metrics.e_rms, 1e-3);
}

TEST_F(DegenerateFit, RigidBodyAnimationNeedsOneHandle) {
  // Every pose is one rotation + translation of the rest pose: one handle reproduces it exactly.
  Animation a = tube(4).animation;
  for (int p = 0; p < a.num_poses(); ++p) {
    const Eigen::Matrix3d r = Eigen::AngleAxisd(0.3 * (p + 1), Eigen::Vector3d(1, 2, 0.5).normalized()).matrix();
    const Eigen::RowVector3d t(0.1 * p, -0.2, 0.05 * p);
    a.poses.middleRows(3 * p, 3) = ((a.rest * r.transpose()).rowwise() + t).transpose();
  }
  const FitResult r = run(a, 1);
  EXPECT_LT(r.metrics.e_rms, 1e-6);
  EXPECT_TRUE(r.warnings.empty()) << r.warnings.front();  // a legal, well-posed animation: nothing to warn about
  // With more handles the fit is as good, and a warning says that one would do.
  const FitResult three = run(a, 3);
  EXPECT_LT(three.metrics.e_rms, 1e-4);
  ASSERT_EQ(three.warnings.size(), 1u);
  EXPECT_NE(three.warnings[0].find("one handle is enough"), std::string::npos) << three.warnings[0];
}

TEST_F(DegenerateFit, ManyDisconnectedPieces) {
  // Six separate tubes, each moved by its own bones, side by side: one mesh of six connected components.
  Animation all;
  const int pieces = 6;
  std::vector<Animation> parts;
  for (int k = 0; k < pieces; ++k) {
    SyntheticOptions so;
    so.handles = 2;
    so.poses = 6;
    so.rings = 10;
    so.segments = 8;
    so.seed = 10 + k;
    parts.push_back(make_synthetic_animation(so).animation);
    parts.back().rest.col(1).array() += 3.0 * k;  // apart along y, in the rest pose and in every pose
    for (int p = 0; p < so.poses; ++p) parts.back().poses.row(3 * p + 1).array() += 3.0 * k;
  }
  const int n = parts[0].num_vertices(), f = static_cast<int>(parts[0].faces.rows());
  all.rest.resize(n * pieces, 3);
  all.faces.resize(f * pieces, 3);
  all.poses.resize(parts[0].poses.rows(), n * pieces);
  for (int k = 0; k < pieces; ++k) {
    all.rest.middleRows(n * k, n) = parts[k].rest;
    all.faces.middleRows(f * k, f) = parts[k].faces.array() + n * k;
    all.poses.middleCols(n * k, n) = parts[k].poses;
  }
  const FitResult r = run(all, 2 * pieces);
  EXPECT_LT(r.metrics.e_rms, 1.0);
  EXPECT_TRUE(warns(r, "6 separate pieces"));
}

TEST_F(DegenerateFit, DuplicateVertices) {
  // Every vertex of the first half of the tube appears twice (a seam): the copy has the same positions in every
  // pose, and the faces of one side use it.
  const Animation a = tube(4).animation;
  const int n = a.num_vertices(), extra = n / 2;
  Animation d = a;
  d.rest.conservativeResize(n + extra, 3);
  d.poses.conservativeResize(Eigen::NoChange, n + extra);
  for (int i = 0; i < extra; ++i) {
    d.rest.row(n + i) = a.rest.row(i);
    d.poses.col(n + i) = a.poses.col(i);
  }
  for (int face = 0; face < d.faces.rows(); face += 2)
    for (int c = 0; c < 3; ++c)
      if (d.faces(face, c) < extra) d.faces(face, c) += n;
  const FitResult plain = run(a, 3), duplicated = run(d, 3);
  EXPECT_TRUE(warns(duplicated, std::to_string(extra) + " vertices duplicate another"));
  EXPECT_FALSE(warns(plain, "duplicate"));
  EXPECT_LT(duplicated.metrics.e_rms, 2 * plain.metrics.e_rms + 1e-3);
  // A vertex and its copy move identically, so they get the same weights (to the solver's precision).
  EXPECT_LT((duplicated.rig.weights.topRows(extra) - duplicated.rig.weights.bottomRows(extra)).cwiseAbs().maxCoeff(),
            1e-3);
}

TEST_F(DegenerateFit, PlanarAndLineLikeMeshes) {
  Animation flat = tube(4).animation;  // squash the tube into a plane (z = 0) in every pose
  flat.rest.col(2).setZero();
  for (int p = 0; p < flat.num_poses(); ++p) flat.poses.row(3 * p + 2).setZero();
  const FitResult planar = run(flat, 3);
  EXPECT_LT(planar.metrics.e_rms, 50.0);
  EXPECT_TRUE(warns(planar, "planar"));
  Animation line = flat;  // and then into a line (y = 0 too)
  line.rest.col(1).setZero();
  for (int p = 0; p < line.num_poses(); ++p) line.poses.row(3 * p + 1).setZero();
  const FitResult linear = run(line, 3);
  EXPECT_LT(linear.metrics.e_rms, 50.0);
  EXPECT_TRUE(warns(linear, "line-like"));
}

TEST_F(DegenerateFit, VeryManyHandlesForASmallMesh) {
  SyntheticOptions so;
  so.handles = 2;
  so.poses = 30;
  so.rings = 4;
  so.segments = 5;  // 20 vertices
  const FitResult r = run(make_synthetic_animation(so).animation, 20);
  EXPECT_EQ(r.rig.weights.cols(), 20);
  EXPECT_LT(r.metrics.e_rms, 1e-3);
}

// Exact rigs of many kinds (issue 17): an animation that is exactly linear blend skinning with rigid bones, fitted
// with the true bone count and the default options, must come back to E_RMS < 1e-3.
namespace {

double exact_fit_error(const Animation& a, int handles, bool rigid = false, int max_influences = 0) {
  FitOptions fo;
  fo.handles = handles;
  fo.refine.rigid = rigid;
  fo.refine.max_influences = max_influences;
  const FitResult r = fit(a, fo);
  expect_valid_weights(r.rig.weights);
  return r.metrics.e_rms;
}

/// 8 bones, every vertex on its 4 largest true weights (renormalised), and the poses skinned with that rig.
Animation four_influences(int poses = 40, unsigned seed = 27, int rings = 40) {
  SyntheticAnimation s = rigid_tube(8, poses, seed, rings);
  Rig rig = s.truth;
  for (int i = 0; i < rig.weights.rows(); ++i) {
    Eigen::VectorXd w = rig.weights.row(i).transpose();
    std::vector<int> order(w.size());
    std::iota(order.begin(), order.end(), 0);
    std::sort(order.begin(), order.end(), [&](int a, int b) { return w(a) > w(b); });
    for (size_t k = 4; k < order.size(); ++k) w(order[k]) = 0;
    rig.weights.row(i) = w.transpose() / w.sum();
  }
  Animation a = s.animation;
  a.poses = skin(a.rest, rig);
  return a;
}

}  // namespace

TEST(ExactRig, SeveralPiecesWithTheirOwnBones) {
  // A 4-bone character of 3 separate pieces (2 + 1 + 1 bones), 480 vertices, 60 poses: the case.
  const Animation a = side_by_side({rigid_tube(2, 60, 21, 10), rigid_tube(1, 60, 22, 10), rigid_tube(1, 60, 23, 10)});
  EXPECT_LT(exact_fit_error(a, 4), 1e-3);
}

TEST(ExactRig, FewBones) {
  const SyntheticAnimation s = rigid_tube(2, 20, 24, 24);
  EXPECT_LT(exact_fit_error(s.animation, 2), 1e-3);
  EXPECT_LT(exact_fit_error(s.animation, 2, true), 1e-3);
}

TEST(ExactRig, BonesThatMoveLittle) {
  const SyntheticAnimation s = rigid_tube(4, 30, 25, 24, 0.05);  // at most 0.05 rad (3°)
  EXPECT_LT(exact_fit_error(s.animation, 4), 1e-3);
}

// Bone 3 follows bone 2 in the first 27 of 30 poses and has its own motion only in the last 3. PCA's starts for
// Step 2 miss it (11 of 40 seeds ended at E_RMS 1.3–3.2, and rounding decided which: seed 26 passed with GCC and
// failed in the CI's clang build); the start from rigid clusters of the trajectories finds it (all 40 < 1e-5, with
// --rigid too). The seeds below include those that failed.
TEST(ExactRig, BoneThatMovesInFewPoses) {
  for (unsigned seed : {24u, 26u, 33u, 35u, 36u}) {
    SyntheticAnimation s = rigid_tube(4, 30, seed, 24, 0.6, 0.1);
    Rig rig = s.truth;
    for (int p = 0; p < 27; ++p) rig.transforms.block(12 * p, 3, 12, 1) = rig.transforms.block(12 * p, 2, 12, 1);
    Animation a = s.animation;
    a.poses = skin(a.rest, rig);
    EXPECT_LT(exact_fit_error(a, 4), 1e-3) << "seed " << seed;
    EXPECT_LT(exact_fit_error(a, 4, true), 1e-3) << "seed " << seed << ", rigid";
  }
}

// On meshes large enough for coarse levels (over 4000 vertices) a rigid fit's Steps 2 and 3 stop at the coarse level
// (effective_options: coarse_only); the rigid refinement must still reach the exact rig: three pieces, 4 influences
// of 8 bones with K = 4, a bone that moves in 3 of 30 poses.
TEST(ExactRig, RigidFitsStillExactWhereStepsTwoAndThreeStopAtTheCoarseLevel) {
  auto rigid_fit = [](const Animation& a, int handles, int max_influences) {
    FitOptions fo;
    fo.handles = handles;
    fo.refine.rigid = true;
    fo.refine.max_influences = max_influences;
    EXPECT_FALSE(coarse_vertices(a.num_vertices(), a.num_poses(), fo.closest_flat.subsample_vertices, handles).empty());
    const FitResult r = fit(a, fo);
    expect_valid_weights(r.rig.weights);
    EXPECT_EQ(r.flat_iterations, 0);  // none on all vertices
    return r.metrics.e_rms;
  };
  const Animation pieces =
      side_by_side({rigid_tube(2, 60, 21, 100), rigid_tube(1, 60, 22, 100), rigid_tube(1, 60, 23, 100)});
  ASSERT_EQ(pieces.num_vertices(), 4800);
  EXPECT_LT(rigid_fit(pieces, 4, 0), 1e-3);
  EXPECT_LT(rigid_fit(four_influences(40, 27, 300), 8, 4), 1e-3);
  SyntheticAnimation s = rigid_tube(4, 30, 26, 300, 0.6, 0.1);
  Rig rig = s.truth;
  for (int p = 0; p < 27; ++p) rig.transforms.block(12 * p, 3, 12, 1) = rig.transforms.block(12 * p, 2, 12, 1);
  Animation late = s.animation;
  late.poses = skin(late.rest, rig);
  EXPECT_LT(rigid_fit(late, 4, 0), 1e-3);
}

TEST(ExactRig, FourInfluences) { EXPECT_LT(exact_fit_error(four_influences(), 8), 1e-3); }

TEST(ExactRig, DenseWeights) {
  const SyntheticAnimation s = rigid_tube(6, 30, 28, 48);  // every bone influences every vertex
  EXPECT_LT(exact_fit_error(s.animation, 6), 1e-3);
}

// The rigid refinement too reaches exact rigid rigs, also where Step 3's corners are not the true bones (no vertex
// moves with one bone alone): its start from the rigid points of the flat (Refiner::rotations_in_span) finds them.
// Measured: the three pieces 3.3e-5, the four-influence rig with -K 4 1.7e-4, dense weights 1.4e-4 (with the corners'
// nearest rotations as that start: 1.09e-3, 1.47e-2).
TEST(ExactRig, RigidRefinementRecoversExactRigs) {
  const Animation pieces =
      side_by_side({rigid_tube(2, 60, 21, 10), rigid_tube(1, 60, 22, 10), rigid_tube(1, 60, 23, 10)});
  EXPECT_LT(exact_fit_error(pieces, 4, true), 1e-3);
  EXPECT_LT(exact_fit_error(four_influences(), 8, true, 4), 1e-3);
  EXPECT_LT(exact_fit_error(rigid_tube(6, 30, 28, 48).animation, 6, true), 1e-3);
}

// Rigid fits of exact rigs that Step 2's starts from the trajectories alone missed, where its PCA starts now run too
// (ClosestFlatOptions::rigid_starts). A character whose bone j moves in 2 of 20 poses only (in the others it is the
// identity): 2 of these 36 fits ended at E_RMS 1.0 and 4.4e-3 without them.
TEST(ExactRig, RigidFitsOfACharacterWithABoneThatMovesInFewPoses) {
  for (unsigned seed = 1; seed <= 6; ++seed)
    for (int j = 0; j < 6; ++j) {
      SyntheticCharacterOptions co;
      co.poses = 20;
      co.max_angle = 0.3;
      co.seed = seed;
      SyntheticAnimation s = make_synthetic_character(co);
      for (int p = 0; p < co.poses; ++p)
        if (p % 10 != 1) set_transform_at(s.truth.transforms, p, j, Eigen::Matrix3d::Identity());
      s.animation.poses = skin(s.animation.rest, s.truth);
      EXPECT_LT(exact_fit_error(s.animation, 6, true), 1e-3) << "seed " << seed << ", bone " << j;
    }
}

// Four pieces of 3, 2, 2 and 2 bones with 10 poses: 30 rows, fewer than 9 bones' 36 transform columns, so that the
// trajectories cannot tell the bones apart (no blend start). 7 of these 10 rigid fits ended at E_RMS 3.2e-3 to 2.5e-2
// without the PCA starts.
TEST(ExactRig, RigidFitsOfFourPiecesWithTenPoses) {
  for (unsigned seed = 1; seed <= 10; ++seed) {
    EXPECT_LT(exact_fit_error(four_pieces(10, 100 * seed, 1.5), 9, true), 1e-3) << "seed " << seed;
  }
}

// Pieces whose bones turn far from them (tests/exact_rigs.h, skinned_together), rotations up to 1.5 rad, weights cut
// off below 0.1: the pieces of hyperskin_bench's random exact rigs seed 7 #9 (4 pieces of 2, 2, 3 and 3 bones, 10
// poses) and seed 10 #122 (3, 2, 3 and 3 bones, 4 poses). A rigid fit's Step 2 starts from the pieces fitted apart
// where that flat is exact (closest_flat.cpp): without that start these rigid fits ended at E_RMS 4.13 and 0.71, with
// -K 4 at 6.3e-7 and 6.04 (the retry from the dense fit off, as here).
TEST(ExactRig, RigidFitsOfPiecesWhoseBonesTurnFarFromThem) {
  struct Piece {
    int bones, rings;
    unsigned seed;
  };
  const std::vector<std::pair<std::vector<Piece>, int>> meshes = {
      {{{2, 12, 818581815u}, {2, 19, 2033473868u}, {3, 12, 3438882766u}, {3, 11, 4075590258u}}, 10},
      {{{3, 21, 1003387866u}, {2, 12, 706819660u}, {3, 9, 3244126942u}, {3, 27, 642340549u}}, 4}};
  for (const auto& [pieces, poses] : meshes) {
    std::vector<SyntheticAnimation> parts;
    int bones = 0;
    for (const Piece& piece : pieces) {
      SyntheticOptions so;
      so.handles = piece.bones;
      so.poses = poses;
      so.rings = piece.rings;
      so.segments = 12;
      so.affine = 0;
      so.max_angle = 1.5;
      so.weight_cutoff = 0.1;
      so.seed = piece.seed;
      parts.push_back(make_synthetic_animation(so));
      bones += piece.bones;
    }
    Rig truth;
    const Animation a = test::skinned_together(parts, truth);
    for (const int influences : {0, 4}) {
      FitOptions fo;
      fo.handles = bones;
      fo.refine.rigid = true;
      fo.refine.max_influences = influences;
      fo.refine.no_affine_retry = true;
      const FitResult r = fit(a, fo);
      expect_valid_weights(r.rig.weights);
      EXPECT_LT(r.metrics.e_rms, 1e-3) << poses << " poses, K " << influences;
      EXPECT_EQ(r.start, "pieces") << poses << " poses, K " << influences;
    }
  }
}

// Four pieces of 3, 2, 2 and 2 bones with only 4 poses: 12 equations per vertex for 8 free coordinates, so that W and
// the coordinates are strongly coupled and Step 2's iterations crawl (at 300 iterations seeds 1–10 were all above
// E_RMS 1e-3: dense fits 1.3e-3 to 0.11, rigid ones 0.018 to 1.5). Its Gauss–Newton steps (detail/flat_newton.h)
// finish most of them: 8 of those 10 below 1e-3 both ways, 4 of these 6 (seeds 1 and 2 stay in local minima at
// 0.099 and 2.3e-3).
TEST(ExactRig, FourPiecesWithFourPoses) {
  int dense = 0, rigid = 0;
  for (unsigned seed = 1; seed <= 6; ++seed) {
    const Animation a = four_pieces(4, 100 * seed, 0.6);
    dense += exact_fit_error(a, 9) < 1e-3;
    rigid += exact_fit_error(a, 9, true) < 1e-3;
  }
  // (GCC: 5 and 5, 4 and 4 before Step 2's extra starts; clang's sanitized build: at least 4 and 3. Rounding decides
  // which start wins on some seeds.)
  EXPECT_GE(dense, 4);
  EXPECT_GE(rigid, 3);
}

// Four pieces of 3, 2, 2 and 2 affine bones with 4 poses: Step 2 starts from the pieces' flats fitted apart
// (closest_flat.cpp, pieces_flat). Without that start 4 of these 8 dense fits ended at E_RMS 0.024–0.072 (seeds 1, 4,
// 7 and 8), and 11 of 64 such fits (4 and 6 poses, 0.6 and 1.5 rad, seeds 1–8) above 1e-3, none with it.
TEST(ExactRig, AffinePiecesWithFourPoses) {
  for (unsigned seed = 1; seed <= 8; ++seed)
    EXPECT_LT(exact_fit_error(four_pieces(4, 100 * seed, 0.6, 0.1), 9), 1e-3) << "seed " << seed;
}

// Affine exact rigs with few poses whose Step 2 sits on plateaus where its tolerance stops it, and falls to exact
// later: on small problems the iterations go on from there under a longer window (closest_flat.cpp, kLongWindow),
// past ClosestFlatOptions::max_iterations. Four pieces of 3, 2, 2 and 2 affine bones, 6 poses. At the default
// tolerance (5 % over 10 iterations) which of them stop on a plateau moves with rounding (three that did in GCC's
// build, at E_RMS 0.098, 0.0010 and 0.0019, were exact within 300 iterations in clang's sanitized build), so here
// the tolerance is 50 %: every one's iterations stop early, short of exact (after 89, 227 and 122 in GCC's build).
// The pieces are joined by a face each into one mesh: Step 2's start from the pieces fitted apart finds them exact.
TEST(ExactRig, AffinePiecesWithFewPosesPastStepTwosPlateaus) {
  int past = 0;
  for (unsigned seed : {1u, 2u, 4u}) {
    const Animation a = test::joined(four_pieces(6, 100 * seed, 0.6, 0.1), 4);
    ASSERT_LE(a.num_vertices() * 3.0 * 6 * 9, 2e6);  // a small problem
    FitOptions fo;
    fo.handles = 9;
    fo.closest_flat.relative_tolerance = 0.5;
    const FitResult r = fit(a, fo);
    expect_valid_weights(r.rig.weights);
    std::printf("seeds %u+: E_RMS %.3g (flat %.3g) after %d iterations\n", 100 * seed, r.metrics.e_rms, r.flat_e_rms,
                r.flat_iterations);
    // Exact, after more of Step 2's iterations than max_iterations: only the longer window runs those.
    past += r.metrics.e_rms < 1e-3 && r.flat_iterations > fo.closest_flat.max_iterations;
  }
  // (GCC: 3 of 3, at 1.2e-5, 1.1e-5 and 1.0e-5 after 722, 416 and 531 iterations; clang's sanitized build: 2, the
  // third at 0.083 after 1141. Without the longer window none can pass: 0.011, 5.5e-4 and 0.0069 in GCC's build,
  // after 89, 227 and 122 iterations.)
  EXPECT_GE(past, 2);
}

// Small exact rigs that Step 2's extra starts (ClosestFlatOptions::no_extra_starts) recover: 8-bone tubes of 288
// vertices, bent up to 1.5 rad, with 10 and with 4 poses. Without them Step 2 went from its best start to a flat far
// from exact (dense E_RMS 0.79–3.98 on 5 of these 16).
TEST(ExactRig, EightBoneTubesWithFewPosesAndStepTwosExtraStarts) {
  int dense = 0, dense_without = 0, rigid = 0;
  for (int poses : {10, 4})
    for (unsigned seed = 1; seed <= 8; ++seed) {
      const Animation a = rigid_tube(8, poses, seed + 40, 18, 1.5, 0.05).animation;
      ASSERT_LE(a.num_vertices() * 3.0 * poses * 8, 2e6);  // a small problem
      dense += exact_fit_error(a, 8) < 1e-3;
      rigid += exact_fit_error(a, 8, true) < 1e-3;
      FitOptions fo;
      fo.handles = 8;
      fo.closest_flat.no_extra_starts = true;
      fo.refine.no_rigid_retry = true;  // (which mends some of these too: the extra starts alone)
      fo.refine.no_extra_handle_retry = true;  // (the same)
      dense_without += fit(a, fo).metrics.e_rms < 1e-3;
    }
  // (GCC: 16 of 16 dense, 11 without the extra starts and the rigid retry, 15 rigid; clang's sanitized build: 13
  // and 13 before the rigid retry.)
  EXPECT_GE(dense, 12);
  EXPECT_GE(rigid, 12);
  EXPECT_GE(dense, dense_without + 2);
}

// Affine fits of exact rigid rigs that end in a poor basin come back exact from the rigid refinement of Step 3's rig
// (fit.cpp: refine_from_rigid). First, fits whose Step 2 is cut short (no iterations, one PCA start): the affine
// refinement stops at Step 3's rig, a fixed point of its alternation, far from exact; the rigid refinement also
// starts from the trajectories' clusters.
TEST(ExactRig, AffineFitsOfRigidTubesRetriedFromARigidRig) {
  int poor = 0;
  for (unsigned seed : {5u, 6u, 7u}) {
    const Animation a = rigid_tube(5, 10, seed, 8).animation;
    FitOptions fo;
    fo.handles = 5;
    fo.closest_flat.max_iterations = 0;
    fo.closest_flat.start_fraction = 0.25;
    fo.closest_flat.no_extra_starts = true;
    const FitResult with = fit(a, fo);
    expect_valid_weights(with.rig.weights);
    fo.refine.no_rigid_retry = true;
    const FitResult without = fit(a, fo);
    EXPECT_EQ(without.rigid_retry, "");
    if (without.metrics.e_rms < 1e-3) continue;  // (GCC: all three at 0.46–1.24)
    ++poor;
    EXPECT_LT(with.metrics.e_rms, 1e-3) << "seed " << seed;
    EXPECT_EQ(with.rigid_retry, "kept");
  }
  ASSERT_GE(poor, 2);  // (else these fits no longer test the retry)
  // Then default fits that end in such a basin: 6 tubes of 160 vertices, those of 72 (6, 7 and 8 bones, 4 and 6
  // poses, seeds 101–112) where the retry made the difference with GCC (0.13–0.71 without it; none got worse). Which
  // fits end in a poor basin moves with rounding: in clang's sanitized build 5 of the 6 were exact without it.
  int exact = 0;
  for (const auto& [bones, poses, seed] : {std::tuple{6, 4, 107u}, std::tuple{6, 4, 111u}, std::tuple{6, 6, 107u},
                                           std::tuple{6, 6, 111u}, std::tuple{7, 6, 112u}, std::tuple{8, 6, 103u}}) {
    const Animation a = rigid_tube(bones, poses, seed, 10, 1.5, 0.0).animation;
    FitOptions fo;
    fo.handles = bones;
    fo.refine.no_extra_handle_retry = true;  // (which mends some of these too: ThroughOneHandleMore below)
    const FitResult with = fit(a, fo);
    expect_valid_weights(with.rig.weights);
    fo.refine.no_rigid_retry = true;
    const FitResult without = fit(a, fo);
    exact += with.metrics.e_rms < 1e-3;
    EXPECT_LE(with.metrics.e_rms, without.metrics.e_rms);
    if (without.metrics.e_rms >= 1e-3)  // (then the retry ran, and kept its rig where it did better)
      EXPECT_EQ(with.rigid_retry, with.metrics.e_rms < without.metrics.e_rms ? "kept" : "dropped");
    else
      EXPECT_EQ(with.rigid_retry, "");
  }
  EXPECT_GE(exact, 5);
  // Noisy: the rigid rig is far worse after its first passes, so the retry stops there and the rig is the same.
  SyntheticOptions so;
  so.handles = 6;
  so.poses = 12;
  so.noise = 2e-3;
  const Animation noisy = make_synthetic_animation(so).animation;
  FitOptions fo;
  fo.handles = 6;
  const FitResult tried = fit(noisy, fo);
  EXPECT_EQ(tried.rigid_retry, "dropped");
  fo.refine.no_rigid_retry = true;
  EXPECT_EQ(tried.metrics.e_rms, fit(noisy, fo).metrics.e_rms);
}

// Where the poses are too few to show the bone count (4H ≥ 3P), an affine fit of H handles can stall far from an exact
// rig that the fit of H + 1 handles reaches: leaving one of those out and refining comes back to it (fit.cpp:
// through_one_more_handle). Five of the 96 affine tubes (6 and 8 bones, 4 and 6 poses, 0.05 and 0.6 rad, 24 and 40
// rings, seeds 1–6) of which 16 stalled without the retry and 10 came back exact with it (GCC with -march=native:
// these five at 0.11–1.24 without it, 2.8e-9 to 8.2e-7 with it).
TEST(ExactRig, AffineTubesWithFewPosesThroughOneHandleMore) {
  // Noisy: one handle more gains little, so the retry stops at its test and the rig is the same.
  SyntheticOptions so;
  so.handles = 6;
  so.poses = 6;
  so.rings = 24;
  so.segments = 16;
  so.affine = 0.1;
  so.noise = 1e-3;
  const Animation noisy = make_synthetic_animation(so).animation;
  FitOptions fo;
  fo.handles = 6;
  const FitResult tried = fit(noisy, fo);
  EXPECT_EQ(tried.extra_handle_retry, "no gain");
  fo.refine.no_extra_handle_retry = true;
  EXPECT_EQ(tried.metrics.e_rms, fit(noisy, fo).metrics.e_rms);
  // With enough poses (4H < 3P) it does not apply.
  so.poses = 10;
  fo.refine.no_extra_handle_retry = false;
  EXPECT_EQ(fit(make_synthetic_animation(so).animation, fo).extra_handle_retry, "");
  // The exact rigs.
  int poor = 0, exact = 0;
  for (const auto& [bones, poses, angle, rings, seed] :
       {std::tuple{6, 4, 0.05, 24, 5u}, std::tuple{6, 4, 0.6, 24, 4u}, std::tuple{6, 6, 0.05, 24, 4u},
        std::tuple{6, 6, 0.6, 24, 5u}, std::tuple{8, 6, 0.05, 40, 5u}}) {
    const Animation a = test::tube(bones, poses, seed, rings, angle, 0.0, 0.1).animation;
    FitOptions exact_rig;
    exact_rig.handles = bones;
    exact_rig.refine.no_extra_handle_retry = true;
    const FitResult without = fit(a, exact_rig);
    EXPECT_EQ(without.extra_handle_retry, "");
    if (without.metrics.e_rms < 1e-3) continue;  // (which fits stall moves with rounding)
    ++poor;
    exact_rig.refine.no_extra_handle_retry = false;
    const FitResult with = fit(a, exact_rig);
    expect_valid_weights(with.rig.weights);
    EXPECT_LE(with.metrics.e_rms, without.metrics.e_rms);
    EXPECT_NE(with.extra_handle_retry, "");
    EXPECT_EQ(with.extra_handle_retry == "kept", with.metrics.e_rms < without.metrics.e_rms);
    exact += with.metrics.e_rms < 1e-3;
  }
  // Which fits stall is a matter of rounding: in clang's sanitized build (no -march=native) all five were exact
  // without the retry, so there it has nothing to mend. (GCC with -march=native: all five stall, all five mended.)
  if (poor == 0) GTEST_SKIP() << "none of the five exact rigs stalled without the retry in this build";
  EXPECT_GE(exact, std::max(1, poor - 1));
}

// Where the poses are too few to show the bone count (4H ≥ 3P), a rigid fit can stall where the dense affine fit is
// exact: the rigid refinement from that rig comes back to an exact rigid one (fit.cpp: refine_from_affine). Of 54
// rigid tubes of 6 to 8 bones with 4 poses and a bone that turns in 2 of them (0.05 rad, 16, 24 and 32 rings, seeds
// 1–6), the one below stalled without the retry (GCC with -march=native: 0.0046; with it 5.9e-5), with -K 4 as well
// (0.0083 → 8.8e-7).
TEST(ExactRig, RigidFitsWithFewPosesRetriedFromTheDenseFit) {
  // Noisy: the rig's error is like noise's (spread over the vertices, near its flat's), so the retry stops at its test
  // and the rig is the same.
  SyntheticOptions so;
  so.handles = 6;
  so.poses = 4;
  so.rings = 24;
  so.segments = 16;
  so.affine = 0;
  so.noise = 1e-3;
  const Animation noisy = make_synthetic_animation(so).animation;
  FitOptions fo;
  fo.handles = 6;
  fo.refine.rigid = true;
  const FitResult tried = fit(noisy, fo);
  EXPECT_GT(tried.metrics.e_rms, 1e-3);
  EXPECT_EQ(tried.affine_retry, "like noise");
  fo.refine.no_affine_retry = true;
  EXPECT_EQ(tried.metrics.e_rms, fit(noisy, fo).metrics.e_rms);
  // Noise on half of the vertices only: the rig fits the other half, so its error is not spread (the best half of the
  // vertices carry little of it) and the retry runs. Its dense fit is not exact either, so the rig stays. (Under the
  // session-33 test, the worst tenth's share of the error, this looked like noise.)
  so.noise = 0;
  Animation half = make_synthetic_animation(so).animation;
  std::mt19937 random(5);
  std::normal_distribution<> gaussian(0, 1e-3);
  for (int i = 0; i < half.num_vertices() / 2; ++i)
    for (int r = 0; r < half.poses.rows(); ++r) half.poses(r, i) += gaussian(random);
  fo.refine.no_affine_retry = false;
  const FitResult retried = fit(half, fo);
  EXPECT_GT(retried.metrics.e_rms, 1e-3);
  EXPECT_EQ(retried.affine_retry, "not exact");
  fo.refine.no_affine_retry = true;
  EXPECT_EQ(retried.metrics.e_rms, fit(half, fo).metrics.e_rms);
  // With enough poses (4H < 3P) it does not apply.
  so.poses = 10;
  fo.refine.no_affine_retry = false;
  EXPECT_EQ(fit(make_synthetic_animation(so).animation, fo).affine_retry, "");
  // The exact rigs.
  int poor = 0, exact = 0;
  const Animation a = test::tube_with_a_bone_moving_twice(7, 4, 1, 24, 0.05, 0.05).animation;
  for (const int influences : {0, 4}) {
    FitOptions rigid;
    rigid.handles = 7;
    rigid.refine.rigid = true;
    rigid.refine.max_influences = influences;
    rigid.refine.no_affine_retry = true;
    const FitResult without = fit(a, rigid);
    EXPECT_EQ(without.affine_retry, "");
    if (without.metrics.e_rms < 1e-3) continue;  // (which fits stall moves with rounding)
    ++poor;
    rigid.refine.no_affine_retry = false;
    const FitResult with = fit(a, rigid);
    expect_valid_weights(with.rig.weights);
    EXPECT_LE(with.metrics.e_rms, without.metrics.e_rms);
    EXPECT_NE(with.affine_retry, "");
    EXPECT_EQ(with.affine_retry == "kept", with.metrics.e_rms < without.metrics.e_rms);
    for (int i = 0; i < with.rig.weights.rows() && influences > 0; ++i)
      EXPECT_LE((with.rig.weights.row(i).array() > 0).count(), influences) << "vertex " << i;
    for (int p = 0; p < 4; ++p)  // (still rigid)
      for (int j = 0; j < 7; ++j) {
        const Eigen::Matrix3d r = transform_at(with.rig.transforms, p, j).leftCols<3>();
        EXPECT_LT((r.transpose() * r - Eigen::Matrix3d::Identity()).norm(), 1e-9) << "pose " << p << ", handle " << j;
      }
    exact += with.metrics.e_rms < 1e-3;
  }
  if (poor == 0) GTEST_SKIP() << "neither exact rig stalled without the retry in this build";
  EXPECT_GE(exact, std::max(1, poor - 1));
}

// The issue asks for an exact rig of at most H bones to come back exact, so also with more handles than bones (a user
// rarely knows the count). Any flat that holds the bones' flat then fits, and Step 2 converged to one that does not
// hold the bones: the dense fits passed, but the rigid refinement missed them. The start from the blend structure
// with the bone count the trajectories show (4 dimensions per bone) holds the bones' flat. The fits below are the
// rigid ones that failed without that start (E_RMS 0.0125–0.166), one dense fit, and a rig with its positions rounded
// to an OBJ file's 6 decimals.
TEST(ExactRig, MoreHandlesThanBones) {
  const Animation pieces =
      side_by_side({rigid_tube(2, 60, 21, 10), rigid_tube(1, 60, 22, 10), rigid_tube(1, 60, 23, 10)});
  EXPECT_LT(exact_fit_error(pieces, 5), 1e-3) << "three pieces, 5 handles";
  EXPECT_LT(exact_fit_error(pieces, 7, true), 1e-3) << "three pieces, 7 handles, rigid";
  EXPECT_LT(exact_fit_error(four_influences(), 10, true, 4), 1e-3) << "four influences, 10 handles, rigid, K = 4";
  const Animation dense = rigid_tube(6, 30, 28, 48).animation;
  EXPECT_LT(exact_fit_error(dense, 7, true), 1e-3) << "dense weights, 7 handles, rigid";
  EXPECT_LT(exact_fit_error(dense, 9, true), 1e-3) << "dense weights, 9 handles, rigid";
  // Rounding lifts the missing dimensions above rounding level: the bone count is taken to 1e-6 of the largest
  // singular value (with 1e-10 this fit ended at 0.0187).
  Animation rounded = pieces;
  rounded.rest = (rounded.rest.array() * 1e6).round() / 1e6;
  rounded.poses = (rounded.poses.array() * 1e6).round() / 1e6;
  EXPECT_LT(exact_fit_error(rounded, 7, true), 1e-3) << "three pieces rounded to 6 decimals, 7 handles, rigid";
}

// Exact rigs with more handles than bones, most with poses too few to show the bone count (4 poses: 12 rows of
// trajectories, fewer than 4 dimensions per bone). Step 2's flat then fits without holding the bones, or crawls with
// the extra handles. Before the retry with fewer handles (fit.cpp: retry_with_fewer_handles) every rigid fit of 24
// such 4-pose rigs (3 and 4 bones, 1, 2 and 4 handles more) missed (E_RMS 0.03–0.19; the cylinder's with 5, 6 and 8
// handles 0.006–0.009); all 24 pass with it. Over 96 rigid fits of tubes with 3, 5, 8 and 12 poses (2, 3, 5, 6 bones,
// 0, 1, 3 handles more) 33 missed before and 3 after (one 3-pose rig of 6 bones, whose flat of 6 handles stalls at
// 0.55).
TEST(ExactRig, MoreHandlesThanBonesWithFewPoses) {
  // (Without the refinement's Gauss–Newton steps: with them these rigid fits are exact without the retry, as checked
  // at the end. Here the retry is what is tested.)
  auto run = [](const Animation& a, int handles, bool rigid, int newton_steps = 0) {
    FitOptions fo;
    fo.handles = handles;
    fo.refine.rigid = rigid;
    fo.refine.newton_steps = newton_steps;
    FitResult r = fit(a, fo);
    expect_valid_weights(r.rig.weights);
    EXPECT_EQ(r.rig.weights.cols(), handles);
    EXPECT_EQ(r.rig.transforms.cols(), handles);
    return r;
  };
  auto says = [](const FitResult& r, int bones) {
    return std::any_of(r.warnings.begin(), r.warnings.end(), [&](const std::string& w) {
      return w.find(std::to_string(bones) + " affine handles fit this animation nearly exactly") != std::string::npos;
    });
  };
  // (poses, bones, seed, handles); the last two have poses enough to show the bone count, and their rigid fits
  // missed all the same (0.025 and 0.008).
  int retried = 0;
  for (const auto& [poses, bones, seed, handles] :
       {std::tuple{4, 3, 601u, 4}, std::tuple{4, 3, 603u, 7}, std::tuple{4, 4, 601u, 6}, std::tuple{4, 4, 602u, 8},
        std::tuple{8, 2, 783u, 5}, std::tuple{12, 2, 823u, 5}}) {
    const Animation a = rigid_tube(bones, poses, seed, 24).animation;
    const std::string name = std::to_string(poses) + " poses, " + std::to_string(bones) + " bones, seed " +
                             std::to_string(seed) + ", " + std::to_string(handles) + " handles";
    const FitResult rigid = run(a, handles, true);
    EXPECT_LT(rigid.metrics.e_rms, 1e-3) << name << ", rigid";
    EXPECT_LT(run(a, handles, true, 30).metrics.e_rms, 1e-3) << name << ", rigid, with the Gauss-Newton steps";
    // Whether the fit of H handles missed depends on rounding (the clang build's fit of 12 poses was exact without
    // the retry); where it retried, with the bones (or one more), and the handles past them unused copies.
    const int kept = rigid.exact_handles;
    if (kept == 0) continue;
    ++retried;
    EXPECT_TRUE(kept == bones || kept == bones + 1) << name << ": " << kept;
    EXPECT_TRUE(says(rigid, kept)) << name;
    EXPECT_EQ(rigid.rig.weights.rightCols(handles - kept).cwiseAbs().maxCoeff(), 0.0) << name;
  }
  // (GCC: all 6 before Step 2's refined start took the Gauss–Newton steps, 2 since: the others are exact without it.)
  EXPECT_GE(retried, 1);
  // Dense fits are not retried (their rig is as close as their flat: within 3e-3 on these rigs).
  const FitResult dense = run(rigid_tube(4, 4, 602, 24).animation, 6, false);
  EXPECT_LT(dense.metrics.e_rms, 1e-2);
  EXPECT_EQ(dense.exact_handles, 0);
  // With an influence limit too, where the rig has that many (8 bones, 4 influences, 4 poses, 2 handles more: 0.406
  // before; 7 of 24 such fits of 5 and 8 bones with 4, 8 and 20 poses missed before, 2 after).
  FitOptions limited;
  limited.handles = 10;
  limited.refine.rigid = true;
  limited.refine.max_influences = 4;
  const FitResult sparse = fit(four_influences(4, 905), limited);
  EXPECT_LT(sparse.metrics.e_rms, 1e-3);
  if (sparse.exact_handles > 0) {
    EXPECT_TRUE(sparse.exact_handles == 8 || sparse.exact_handles == 9) << sparse.exact_handles;
  }
  // With the true count nothing is retried.
  EXPECT_EQ(run(rigid_tube(4, 4, 601, 24).animation, 4, true).exact_handles, 0);
}

TEST(Fit, CylinderDatasetWithMoreHandlesThanBones) {
  const std::string dir = std::string(HYPERSKIN_DATA_DIR) + "/cylinder";
  if (!std::filesystem::exists(dir + "/rest.obj")) GTEST_SKIP() << "no " << dir;
  const Animation a = io::read_obj_animation(dir + "/rest.obj", {dir + "/poses"});
  FitOptions fo;
  fo.handles = 6;
  fo.refine.rigid = true;
  const FitResult r = fit(a, fo);
  EXPECT_LT(r.metrics.e_rms, 1e-3);  // 0.0094 before the retry with fewer handles, 5.2e-5 with it (4 handles kept)
}

// With more handles than an exact rig's bones the fit says that fewer would do (the count the trajectories show,
// checked by fitting that many affine handles to every vertex); with the true count, or where noise fills the
// trajectories' dimensions, it says nothing.
TEST(ExactRig, TheFitSaysWhenFewerHandlesWouldDo) {
  const Animation pieces =
      side_by_side({rigid_tube(2, 60, 21, 10), rigid_tube(1, 60, 22, 10), rigid_tube(1, 60, 23, 10)});
  auto fit_with = [](const Animation& a, int handles, int coarse = 2000) {
    FitOptions fo;
    fo.handles = handles;
    fo.refine.max_iterations = 0;  // (the hint comes from Step 2)
    fo.closest_flat.subsample_vertices = coarse;
    return fit(a, fo);
  };
  auto says = [](const FitResult& r) {
    return std::any_of(r.warnings.begin(), r.warnings.end(), [](const std::string& w) {
      return w.find("fewer handles may do: 4 affine handles fit this animation") != std::string::npos;
    });
  };
  const FitResult more = fit_with(pieces, 7);
  EXPECT_EQ(more.fewer_handles, 4);
  EXPECT_LT(more.fewer_handles_e_rms, 1e-3);
  EXPECT_TRUE(says(more));
  // The same from a coarse level of 150 of the 480 vertices, checked on all of them.
  const FitResult coarse = fit_with(pieces, 7, 150);
  ASSERT_FALSE(coarse_vertices(pieces.num_vertices(), pieces.num_poses(), 150, 7).empty());
  EXPECT_EQ(coarse.fewer_handles, 4);
  const FitResult exact = fit_with(pieces, 4);
  EXPECT_EQ(exact.fewer_handles, 0);
  EXPECT_FALSE(says(exact));
  SyntheticOptions so;
  so.handles = 4;
  so.poses = 30;
  so.affine = 0.0;
  so.noise = 1e-3;
  so.seed = 31;
  const FitResult noisy = fit_with(make_synthetic_animation(so).animation, 7);
  EXPECT_EQ(noisy.fewer_handles, 0);
  EXPECT_FALSE(says(noisy));
}

// A bone that never moves (a root that stays put) has a zero translation in every pose, so its 4 transform columns
// span only 3 dimensions of the trajectories, too few for the bones' blend structure; the trajectories with the
// homogeneous row appended hold all 4. Before: with 2 handles more than the 3, 4 or 6 bones, 36 of 36 rigid fits of
// such tubes above E_RMS 1e-3 (0.0015–0.18; these: 0.025 and 0.071), none after; with the true count they passed.
TEST(ExactRig, BoneThatNeverMoves) {
  for (const auto& [bones, seed] : {std::pair{3, 531u}, std::pair{4, 541u}}) {
    SyntheticAnimation s = rigid_tube(bones, 30, seed, 24);
    Rig rig = s.truth;
    Eigen::Matrix<double, 3, 4> still = Eigen::Matrix<double, 3, 4>::Zero();
    still.leftCols<3>().setIdentity();
    for (int p = 0; p < 30; ++p) set_transform_at(rig.transforms, p, 0, still);
    Animation a = s.animation;
    a.poses = skin(a.rest, rig);
    EXPECT_LT(exact_fit_error(a, bones, true), 1e-3) << bones << " bones, " << bones << " handles, rigid";
    EXPECT_LT(exact_fit_error(a, bones + 2), 1e-3) << bones << " bones, " << bones + 2 << " handles";
    EXPECT_LT(exact_fit_error(a, bones + 2, true), 1e-3) << bones << " bones, " << bones + 2 << " handles, rigid";
  }
}

// 6 bones with dense smooth weights on a short tube (10 rings of 16 vertices, 30 poses): Step 2 crawls from the PCA
// and cluster starts (seed 8: E_RMS 0.14–0.39 after 3000 iterations from each); the start from the trajectories'
// blend structure is exact. Before it, 3 of these 11 seeds failed the dense fit (worst 0.50) and 6 the rigid one
// (worst 0.047). The flat is weakly determined here (each ring has one x), so the rigid start depends on the blend
// start's conditioning: with unwhitened coordinates the clang ASan build's seed 102 ended at 1.01e-3 with --rigid;
// whitened, its worst of these seeds is 2.9e-5 (GCC, -march=native: 9.4e-6).
TEST(ExactRig, DenseWeightsOnAShortTube) {
  for (unsigned seed : {8u, 100u, 101u, 102u, 103u, 104u, 105u, 106u, 107u, 108u, 109u}) {
    const Animation a = rigid_tube(6, 30, seed, 10).animation;
    EXPECT_LT(exact_fit_error(a, 6), 1e-3) << "seed " << seed;
    EXPECT_LT(exact_fit_error(a, 6, true), 1e-3) << "seed " << seed << ", rigid";
  }
}

// The refinement's Gauss–Newton steps (RefineOptions::newton_steps) on exact rigs of 4 pieces (9 bones) with 4 poses,
// bent up to 1.5 rad: without them the passes crawl (seeds 1–12 of separate pieces, GCC, twenty-fifth session: 10 of
// 24 rigid fits, with and without K = 4, ended at E_RMS 0.044–0.50), with them all 24 end below 2e-6. Here the pieces
// are joined by a face each (test::joined), since Step 2's start from the pieces fitted apart now makes separate ones
// exact before any step. Seed 3 of the separate pieces also made Clp's warm-started dual simplex abort the process in
// Step 3 (ClpRowLp now starts from the slack basis): it is fitted as well.
TEST(ExactRig, FourPiecesWithFourPosesAndTheRefinementsGaussNewtonSteps) {
  int crawled = 0;
  for (unsigned seed : {1u, 3u, 7u, 9u}) {
    const Animation separate = four_pieces(4, 100 * seed + 7, 1.5), a = test::joined(separate, 4);
    FitOptions fo;
    fo.handles = 9;
    fo.refine.rigid = true;
    const FitResult with = fit(a, fo);
    EXPECT_LT(with.metrics.e_rms, 1e-4) << "seed " << seed;
    expect_valid_weights(with.rig.weights);
    if (seed == 3) {
      EXPECT_LT(fit(separate, fo).metrics.e_rms, 1e-4) << "seed 3, separate pieces";
      continue;
    }
    fo.refine.newton_steps = 0;
    fo.refine.no_affine_retry = true;  // (the dense fit is exact on these, and the rigid passes from its rig too)
    const FitResult without = fit(a, fo);
    EXPECT_TRUE(without.refine_newton_history.empty());
    crawled += without.metrics.e_rms > 1e-3;
  }
  EXPECT_GE(crawled, 2);
}
