// Tests of the rig files (io/rig.h) and report.json (io/report.h).
#include <gtest/gtest.h>
#include <hyperskin/fit.h>
#include <hyperskin/io/npy.h>
#include <hyperskin/io/report.h>
#include <hyperskin/io/rig.h>
#include <hyperskin/synthetic.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <sstream>

#include "test_util.h"

namespace {

namespace fs = std::filesystem;
using namespace hyperskin;
using namespace hyperskin::test;

/// A small rig with its own rest positions.
Rig example_rig() {
  SyntheticOptions o;
  o.handles = 3;
  o.poses = 4;
  o.rings = 5;
  o.segments = 6;
  Rig rig = make_synthetic_animation(o).truth;
  rig.rest = Eigen::MatrixXd::Random(rig.num_vertices(), 3);
  return rig;
}

/// A matrix as a DMAT file: "cols rows", then the values column by column.
std::string dmat_text(const Eigen::MatrixXd& m) {
  std::ostringstream out;
  out.precision(17);
  out << m.cols() << " " << m.rows() << "\n";
  for (Eigen::Index k = 0; k < m.size(); ++k) out << m.data()[k] << "\n";
  return out.str();
}

/// Handle transforms of pose p as a .Tmat file: per handle the 4 by 3 transpose, one row per line.
std::string tmat_text(const Rig& rig, int p) {
  std::ostringstream out;
  out.precision(17);
  for (int j = 0; j < rig.num_handles(); ++j) {
    const Eigen::Matrix<double, 4, 3> b = rig.transform(p, j).transpose();
    for (int r = 0; r < 4; ++r) out << b(r, 0) << " " << b(r, 1) << " " << b(r, 2) << "\n";
  }
  return out.str();
}

}  // namespace

TEST(RigFiles, WriteThenReadGivesTheSameRig) {
  TempDir dir;
  const Rig rig = example_rig();
  io::write_rig(dir.file("rig"), rig, {"a comment"});
  for (const char* f : {"weights.npy", "transforms.npy", "rest.npy", "skin.txt"})
    EXPECT_TRUE(fs::exists(dir.path() / "rig" / f)) << f;
  EXPECT_FALSE(fs::exists(dir.path() / "rig/report.json"));
  const Rig back = io::read_rig(dir.file("rig"));
  EXPECT_EQ(back.weights, rig.weights);
  EXPECT_EQ(back.transforms, rig.transforms);
  EXPECT_EQ(back.rest, rig.rest);
  // transforms.npy is P x H x 3 x 4, T[p, j] row-major.
  const io::NpyArray t = io::read_npy(dir.file("rig/transforms.npy"));
  EXPECT_EQ(t.shape, (std::vector<std::int64_t>{4, 3, 3, 4}));
  EXPECT_EQ(t.data[(2 * 3 + 1) * 12 + 4 * 1 + 3], rig.transform(2, 1)(1, 3));
  // skin.txt alone is a rig too (its numbers have 9 significant digits).
  const Rig from_text = io::read_rig(dir.file("rig/skin.txt"));
  EXPECT_LT((from_text.transforms - rig.transforms).cwiseAbs().maxCoeff(), 1e-7);
  EXPECT_LT((from_text.weights - rig.weights).cwiseAbs().maxCoeff(), 1e-7);
  io::write_rig_report(dir.file("rig"), "{}\n");
  EXPECT_EQ(io::read_rig_report(dir.file("rig")), "{}\n");
}

TEST(RigFiles, DmatRigsInBothLayouts) {
  TempDir dir;
  Rig rig = example_rig();
  rig.rest.resize(0, 3);
  // W.dmat (N by H) and T.dmat (4H by 3P).
  fs::create_directories(dir.path() / "wt");
  Eigen::MatrixXd t(4 * rig.num_handles(), 3 * rig.num_poses());
  for (int p = 0; p < rig.num_poses(); ++p)
    for (int j = 0; j < rig.num_handles(); ++j) t.block(4 * j, 3 * p, 4, 3) = rig.transform(p, j).transpose();
  write_file(dir.file("wt/W.dmat"), dmat_text(rig.weights));
  write_file(dir.file("wt/T.dmat"), dmat_text(t));
  Rig back = io::read_rig(dir.file("wt"));
  EXPECT_LT((back.weights - rig.weights).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT((back.transforms - rig.transforms).cwiseAbs().maxCoeff(), 1e-15);
  // weights.dmat and one .Tmat per pose, named after the poses: in the poses' order when they are given, else in
  // natural order of the file names.
  fs::create_directories(dir.path() / "truth");
  write_file(dir.file("truth/weights.dmat"), dmat_text(rig.weights));
  const std::vector<std::string> names = {"walk-10", "walk-2", "walk-3", "walk-1"};
  for (int p = 0; p < rig.num_poses(); ++p) write_file(dir.file("truth/" + names[p] + ".Tmat"), tmat_text(rig, p));
  back = io::read_rig(dir.file("truth"), names);
  EXPECT_LT((back.transforms - rig.transforms).cwiseAbs().maxCoeff(), 1e-15);
  back = io::read_rig(dir.file("truth"));  // walk-1, walk-2, walk-3, walk-10 = poses 3, 1, 2, 0
  ASSERT_EQ(back.num_poses(), 4);
  EXPECT_EQ(back.transform(0, 1), rig.transform(3, 1));
  EXPECT_EQ(back.transform(3, 2), rig.transform(0, 2));
  expect_error([&] { io::read_rig(dir.file("truth"), {"walk-1", "run-1"}); }, ErrorCode::Io, {"run-1.Tmat", "missing"});
}

TEST(RigFiles, BadRigsAreErrorsNamingTheFile) {
  TempDir dir;
  const Rig rig = example_rig();
  io::write_rig(dir.file("rig"), rig);
  expect_error([&] { io::read_rig(dir.file("none")); }, ErrorCode::Io, {"none", "no such rig"});
  fs::create_directories(dir.path() / "empty");
  expect_error([&] { io::read_rig(dir.file("empty")); }, ErrorCode::Io, {"not a rig directory"});
  // Transforms for another number of handles.
  const std::vector<double> zeros(4 * 2 * 12, 0.0);
  io::write_npy(dir.file("rig/transforms.npy"), {4, 2, 3, 4}, zeros.data());
  expect_error([&] { io::read_rig(dir.file("rig")); }, ErrorCode::InvalidInput,
               {"transforms.npy", "expected shape (P, 3, 3, 4)", "(4, 2, 3, 4)"});
  // Non-finite weights.
  io::write_rig(dir.file("rig"), rig);
  Eigen::MatrixXd w = rig.weights.transpose();
  w(0, 0) = std::nan("");
  io::write_npy(dir.file("rig/weights.npy"), {rig.num_vertices(), 3}, w.data());
  expect_error([&] { io::read_rig(dir.file("rig")); }, ErrorCode::InvalidInput, {"weights.npy", "NaN"});
  // A rest.npy of the wrong size.
  io::write_rig(dir.file("rig"), rig);
  io::write_npy(dir.file("rig/rest.npy"), {2, 3}, zeros.data());
  expect_error([&] { io::read_rig(dir.file("rig")); }, ErrorCode::InvalidInput, {"rest.npy", "(2, 3)"});
  // A T.dmat that is not 4H rows.
  fs::create_directories(dir.path() / "wt");
  write_file(dir.file("wt/W.dmat"), dmat_text(rig.weights));
  write_file(dir.file("wt/T.dmat"), dmat_text(Eigen::MatrixXd::Zero(5, 3)));
  expect_error([&] { io::read_rig(dir.file("wt")); }, ErrorCode::InvalidInput, {"T.dmat", "12 rows"});
}

TEST(RigFiles, ASkeletonTravelsInSkeletonNpy) {
  TempDir dir;
  const Rig rig = make_synthetic_character().truth;
  io::write_rig(dir.file("rig"), rig);
  const io::NpyArray s = io::read_npy(dir.file("rig/skeleton.npy"));
  EXPECT_EQ(s.shape, (std::vector<std::int64_t>{6, 4}));
  EXPECT_EQ(s.data[4 * 3], 2);  // bone 3's parent, then its joint
  EXPECT_EQ(s.data[4 * 3 + 2], rig.joints(3, 1));
  const Rig back = io::read_rig(dir.file("rig"));
  EXPECT_EQ(back.parents, rig.parents);
  EXPECT_EQ(back.joints, rig.joints);
  // Bad skeletons: the wrong shape, a parent that is no bone or not a whole number, a cycle.
  auto write_skeleton = [&](std::vector<double> values, std::int64_t rows) {
    io::write_npy(dir.file("rig/skeleton.npy"), {rows, 4}, values.data());
  };
  std::vector<double> good(s.data.begin(), s.data.end());
  write_skeleton(std::vector<double>(good.begin(), good.begin() + 20), 5);
  expect_error([&] { io::read_rig(dir.file("rig")); }, ErrorCode::InvalidInput, {"skeleton.npy", "(6, 4)", "(5, 4)"});
  for (double parent : {6.0, -2.0, 0.5}) {
    std::vector<double> bad = good;
    bad[4 * 2] = parent;
    write_skeleton(bad, 6);
    expect_error([&] { io::read_rig(dir.file("rig")); }, ErrorCode::InvalidInput,
                 {"skeleton.npy", "parent of bone 2", "not a bone"});
  }
  std::vector<double> cycle = good;
  cycle[0] = 3;  // 0 -> 3 -> 2 -> 0
  write_skeleton(cycle, 6);
  expect_error([&] { io::read_rig(dir.file("rig")); }, ErrorCode::InvalidInput, {"skeleton.npy", "own ancestor"});
}

TEST(Report, RecordsEveryOptionTheFitAndItsMetrics) {
  SyntheticOptions s;
  s.handles = 3;
  s.poses = 5;
  s.rings = 12;
  s.segments = 8;
  const Animation a = make_synthetic_animation(s).animation;
  FitOptions o;
  o.handles = 3;
  o.refine.smoothness = 2.5;
  const FitResult r = fit(a, o);
  io::RunInfo run;
  run.command_line = "hyperskin fit ...";
  const nlohmann::json report = nlohmann::json::parse(io::fit_report_json(a, o, r, run));
  // Every declared option, under its section, with the value it ran with.
  int checked = 0;
  for_each_option(o, [&](std::string_view section, const OptionInfo& info, auto value) {
    const nlohmann::json& place = section.empty() ? report["parameters"] : report["parameters"][std::string(section)];
    ASSERT_TRUE(place.contains(std::string(info.name))) << section << "." << info.name;
    EXPECT_EQ(place[std::string(info.name)].get<std::remove_cvref_t<decltype(*value)>>(), *value) << info.name;
    ++checked;
  });
  EXPECT_EQ(checked, 37);
  EXPECT_EQ(report["parameters"]["refine"]["smooth"], 2.5);
  EXPECT_EQ(report["metrics"]["e_rms"], r.metrics.e_rms);
  EXPECT_EQ(report["inputs"]["vertices"], a.num_vertices());
  EXPECT_EQ(report["closest_flat"]["iterations"], r.flat_iterations);
  EXPECT_EQ(report["closest_flat"]["start_used"], r.start);
  EXPECT_EQ(report["closest_flat"]["rows"], r.flat_rows);
  EXPECT_EQ(report["closest_flat"]["rows"], 3 * a.num_poses());  // too few poses for reduced rows
  EXPECT_EQ(report["closest_flat"]["left_out_e_rms"], 0.0);
  EXPECT_TRUE(r.start == "pca" || r.start == "rigid_clusters" || r.start == "refined_clusters" || r.start == "blend")
      << r.start;
  EXPECT_EQ(report["command_line"], "hyperskin fit ...");
  EXPECT_EQ(report["parameters"]["closest_flat"]["rigid_starts"], false);
  // The refit without Step 2's extra starts (fit.cpp), only where it ran.
  EXPECT_EQ(r.refit_without_extra_starts, "");
  EXPECT_FALSE(report["closest_flat"].contains("refit_without_extra_starts"));
  FitResult refitted = r;
  refitted.refit_without_extra_starts = "kept";
  const nlohmann::json again = nlohmann::json::parse(io::fit_report_json(a, o, refitted, run));
  EXPECT_EQ(again["closest_flat"]["refit_without_extra_starts"], "kept");
  EXPECT_EQ(nlohmann::json::parse(io::metrics_json(r.metrics, r.rig, a.num_vertices(), 5))["kg_error"],
            r.metrics.kg_error);
}

TEST(Report, RecordsTheOptionsTheFitRanWith) {
  // --rigid turns on Step 2's rigid starts and Steps 2 and 3's coarse_only (effective_options): the report says so, so that its parameters, given
  // again, describe the same fit.
  SyntheticOptions s;
  s.handles = 2;
  s.poses = 4;
  s.rings = 8;
  s.segments = 6;
  const Animation a = make_synthetic_animation(s).animation;
  FitOptions o;
  o.handles = 2;
  o.refine.rigid = true;
  o.refine.max_iterations = 2;
  ASSERT_FALSE(o.closest_flat.rigid_starts);
  const FitResult r = fit(a, o);
  const nlohmann::json report = nlohmann::json::parse(io::fit_report_json(a, o, r, io::RunInfo{}));
  EXPECT_EQ(report["parameters"]["closest_flat"]["rigid_starts"], true);
  EXPECT_EQ(report["parameters"]["closest_flat"]["flat_coarse_only"], true);
  EXPECT_EQ(report["parameters"]["simplex"]["simplex_coarse_only"], true);
  EXPECT_EQ(report["parameters"]["refine"]["rigid"], true);
  EXPECT_TRUE(effective_options(o).closest_flat.rigid_starts);
  EXPECT_TRUE(effective_options(o).closest_flat.coarse_only);
  EXPECT_TRUE(effective_options(o).simplex.coarse_only);
  o.refine.rigid = false;
  EXPECT_FALSE(effective_options(o).closest_flat.rigid_starts);
  EXPECT_FALSE(effective_options(o).closest_flat.coarse_only);
  EXPECT_FALSE(effective_options(o).simplex.coarse_only);
}
