// End-to-end tests of the command-line tool: outputs, and bad input giving a clear error, its exit code and no output.
#include <gtest/gtest.h>
#include <hyperskin/fit.h>
#include <hyperskin/io/npy.h>
#include <hyperskin/io/obj.h>
#include <hyperskin/io/animation.h>
#include <hyperskin/io/hsk.h>
#include <hyperskin/io/html_report.h>
#include <hyperskin/io/rig.h>
#include <hyperskin/skinning.h>
#include <hyperskin/version.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "cli_util.h"
#include "malloc_tunables.h"

namespace fs = std::filesystem;

namespace {

using hyperskin::test::q;
using hyperskin::test::RunResult;

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    if (std::string(HYPERSKIN_CLI).empty()) GTEST_SKIP() << "CLI not built";
    dir_ = fs::temp_directory_path() / ("hyperskin_cli_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    // A small built-in example: rest.obj and poses/.
    ASSERT_EQ(run("example -q " + q(dir_ / "anim") + " --bones 3 --poses 5").code, 0);
  }
  void TearDown() override { fs::remove_all(dir_); }

 public:
  RunResult run(const std::string& args) { return hyperskin::test::run_cli(args, dir_ / "stderr.txt"); }

 protected:

  std::string fit_args(const fs::path& out) {
    return "fit -q --rest " + q(dir_ / "anim/rest.obj") + " -H 3 -o " + q(out) + " " + q(dir_ / "anim/poses");
  }

  fs::path dir_;
};

}  // namespace

// The CLI starts itself again with glibc's malloc tunables (malloc_tunables.h; every test here runs that restart):
// they are added to the user's other tunables, and where the user sets any of them, nothing is added.
TEST(MallocTunables, AreAddedUnlessTheUserSetsAnyOfThem) {
  using hyperskin::app::malloc_tunables;
  const std::string ours =
      "glibc.malloc.hugetlb=1:glibc.malloc.mmap_threshold=4294967296:glibc.malloc.trim_threshold=4294967296";
  EXPECT_EQ(malloc_tunables(nullptr), ours);
  EXPECT_EQ(malloc_tunables(""), ours);
  EXPECT_EQ(malloc_tunables("glibc.malloc.arena_max=2"), "glibc.malloc.arena_max=2:" + ours);
  EXPECT_EQ(malloc_tunables("glibc.malloc.hugetlb=0"), std::nullopt);
  EXPECT_EQ(malloc_tunables("glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"), std::nullopt);
  EXPECT_EQ(malloc_tunables("glibc.malloc.trim_threshold=0"), std::nullopt);
  EXPECT_EQ(malloc_tunables("glibc.malloc.mmap_max=0:glibc.malloc.arena_max=2"), std::nullopt);
  EXPECT_EQ(malloc_tunables(ours.c_str()), std::nullopt);  // the restarted process
  // Names that only contain one of them, or start with one, are other tunables.
  EXPECT_EQ(malloc_tunables("x.glibc.malloc.hugetlb=0"), "x.glibc.malloc.hugetlb=0:" + ours);
  EXPECT_EQ(malloc_tunables("glibc.malloc.hugetlbx=0"), "glibc.malloc.hugetlbx=0:" + ours);
}

TEST_F(Cli, FitWritesTheRigAndEvalMeasuresIt) {
  const fs::path out = dir_ / "rig";
  const RunResult r = run(fit_args(out) + " --write-poses");
  ASSERT_EQ(r.code, 0) << r.err;
  const auto w = hyperskin::io::read_npy((out / "weights.npy").string());
  const auto t = hyperskin::io::read_npy((out / "transforms.npy").string());
  EXPECT_EQ(w.shape, (std::vector<std::int64_t>{48 * 24, 3}));
  EXPECT_EQ(t.shape, (std::vector<std::int64_t>{5, 3, 3, 4}));
  EXPECT_TRUE(fs::exists(out / "skin.txt"));
  EXPECT_TRUE(fs::exists(out / "report.json"));
  EXPECT_TRUE(fs::exists(out / "poses/0005.obj"));
  // Nothing else next to the output (no staging directory left behind).
  int entries = 0;
  for (auto& e : fs::directory_iterator(dir_)) entries += e.path().filename().string()[0] == '.';
  EXPECT_EQ(entries, 0);

  const fs::path metrics = dir_ / "metrics.json";
  const int status = std::system((std::string(HYPERSKIN_CLI) + " eval --json --rest " + q(dir_ / "anim/rest.obj") +
                                  " --rig " + q(out) + " " + q(dir_ / "anim/poses") + " > " + q(metrics))
                                     .c_str());
  ASSERT_EQ(WEXITSTATUS(status), 0);
  std::ifstream f(metrics);
  std::stringstream s;
  s << f.rdbuf();
  EXPECT_NE(s.str().find("\"e_rms\""), std::string::npos);
}

TEST_F(Cli, MissingFileIsAnIoErrorNamingIt) {
  const fs::path out = dir_ / "rig";
  const RunResult r =
      run("fit -q --rest " + q(dir_ / "nope.obj") + " -H 3 -o " + q(out) + " " + q(dir_ / "anim/poses"));
  EXPECT_EQ(r.code, 4);
  EXPECT_NE(r.err.find("nope.obj"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(Cli, VertexCountMismatchNamesThePose) {
  std::ofstream(dir_ / "anim/poses/0003.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
  const fs::path out = dir_ / "rig";
  const RunResult r = run(fit_args(out));
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("0003.obj"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(Cli, NanCoordinatesAreRejected) {
  std::ofstream(dir_ / "anim/poses/0002.obj", std::ios::app) << "v nan 0 0\n";
  const fs::path out = dir_ / "rig";
  const RunResult r = run(fit_args(out));
  EXPECT_EQ(r.code, 3);
  EXPECT_NE(r.err.find("0002.obj"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(Cli, FewerThanOneHandleIsAUsageError) {
  const fs::path out = dir_ / "rig";
  const RunResult r =
      run("fit -q --rest " + q(dir_ / "anim/rest.obj") + " -H 0 -o " + q(out) + " " + q(dir_ / "anim/poses"));
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("handles"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(Cli, UnwritableOutputIsAnIoError) {
  std::ofstream(dir_ / "file") << "x";
  const RunResult r = run(fit_args(dir_ / "file" / "rig"));  // a directory below a regular file cannot exist
  EXPECT_EQ(r.code, 4);
  EXPECT_NE(r.err.find("--out"), std::string::npos) << r.err;
}

TEST_F(Cli, ExistingNonEmptyOutputNeedsForce) {
  const fs::path out = dir_ / "rig";
  fs::create_directories(out);
  std::ofstream(out / "keep.txt") << "mine";
  RunResult r = run(fit_args(out));
  EXPECT_EQ(r.code, 4);
  EXPECT_TRUE(fs::exists(out / "keep.txt"));
  r = run(fit_args(out) + " --force");
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(out / "weights.npy"));
}

TEST_F(Cli, FitReportAndTheReportCommandWriteTheHtmlReport) {
  if (!hyperskin::io::html_report_available()) GTEST_SKIP() << "built without the report's viewer";
  const fs::path out = dir_ / "rig";
  const std::string inputs = " --rest " + q(dir_ / "anim/rest.obj") + " " + q(dir_ / "anim/poses");
  RunResult r = run(fit_args(out) + " --report");
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string page = hyperskin::test::read_text(out / "report.html");
  EXPECT_EQ(page.rfind("<!doctype html>", 0), 0u);
  EXPECT_NE(page.find("<title>anim · hyperskin report</title>"), std::string::npos) << "named after the input";

  // `report` refuses to replace the page without --force, and writes RIG/report.html by default.
  const auto before = fs::last_write_time(out / "report.html");
  r = run("report" + inputs + " --rig " + q(out));
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_NE(r.err.find("report.html"), std::string::npos) << r.err;
  EXPECT_EQ(fs::last_write_time(out / "report.html"), before);
  r = run("report" + inputs + " --rig " + q(out) + " --force --title 'my tube'");
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("report.html"), std::string::npos) << "the last line names the file: " << r.err;
  EXPECT_NE(hyperskin::test::read_text(out / "report.html").find("<h1>my tube</h1>"), std::string::npos);

  // A rig given as a file needs --out; a broken report.json is a warning (the page leaves out the fit's details).
  r = run("report" + inputs + " --rig " + q(out / "skin.txt"));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("--out"), std::string::npos) << r.err;
  std::ofstream(out / "report.json") << "{ broken";
  r = run("report" + inputs + " --rig " + q(out) + " -o " + q(dir_ / "page.html"));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("warning"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("report.json"), std::string::npos) << r.err;
  EXPECT_TRUE(fs::exists(dir_ / "page.html"));

  // A rig of another animation: an input error, and no page.
  ASSERT_EQ(run("example -q " + q(dir_ / "other") + " --bones 3 --poses 4").code, 0);
  r = run("report --rest " + q(dir_ / "other/rest.obj") + " " + q(dir_ / "other/poses") + " --rig " + q(out) +
          " -o " + q(dir_ / "other.html"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("poses"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "other.html"));
  // An output directory that does not exist: an I/O error naming it.
  r = run("report" + inputs + " --rig " + q(out) + " -o " + q(dir_ / "missing/page.html"));
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_NE(r.err.find("missing"), std::string::npos) << r.err;
}

TEST_F(Cli, CompressAndDecompressRoundTripWithinTheBudget) {
  const std::string inputs = " --rest " + q(dir_ / "anim/rest.obj") + " " + q(dir_ / "anim/poses");
  const fs::path file = dir_ / "anim.hsk";
  RunResult r = run("compress -q" + inputs + " --bpvf 8 -o " + q(file));
  ASSERT_EQ(r.code, 0) << r.err;
  const int n = 48 * 24, P = 5;
  EXPECT_LE(8.0 * fs::file_size(file) / (n * P), 8.0);
  r = run("decompress " + q(file) + " --rest " + q(dir_ / "anim/rest.obj") + " -o " + q(dir_ / "decoded") + " " +
          q(dir_ / "anim/poses"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("bpvf"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("against the original now"), std::string::npos) << r.err;
  // The decoded poses, under the input's names, are the file's rig skinned.
  const hyperskin::io::HskFile decoded = hyperskin::io::read_hsk(file.string());
  const auto rest = hyperskin::io::read_obj((dir_ / "anim/rest.obj").string());
  const Eigen::MatrixXd poses = hyperskin::skin(rest.vertices, decoded.rig());
  for (int p = 0; p < P; ++p) {
    const std::string name = decoded.pose_names[p];
    EXPECT_TRUE(fs::exists(dir_ / "anim/poses" / (name + ".obj"))) << name;
    const auto obj = hyperskin::io::read_obj((dir_ / "decoded" / (name + ".obj")).string());
    EXPECT_LT((obj.vertices - poses.middleRows(3 * p, 3).transpose()).cwiseAbs().maxCoeff(), 1e-6) << name;
    EXPECT_EQ(obj.faces, rest.faces);
  }

  // Errors: one mode only, an output, a budget that can be met; no file, no half-written output.
  EXPECT_EQ(run("compress -q" + inputs + " --bpvf 8 --target-error 1 -o " + q(dir_ / "x.hsk")).code, 2);
  EXPECT_EQ(run("compress -q" + inputs + " --bpvf 8").code, 2);
  r = run("compress -q" + inputs + " --bpvf 0.01 -o " + q(dir_ / "x.hsk"));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("too small"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "x.hsk"));
  std::ofstream(dir_ / "bad.hsk") << "not a rig";
  r = run("decompress " + q(dir_ / "bad.hsk") + " --rest " + q(dir_ / "anim/rest.obj") + " -o " + q(dir_ / "d2"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("bad.hsk"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "d2"));
  ASSERT_EQ(run("example -q " + q(dir_ / "other") + " --bones 3 --poses 5 --rings 10").code, 0);
  r = run("decompress " + q(file) + " --rest " + q(dir_ / "other/rest.obj") + " -o " + q(dir_ / "d3"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("vertices"), std::string::npos) << r.err;
}

TEST_F(Cli, FitTargetErrorChoosesTheHandleCountAndRecordsTheSearch) {
  const std::string inputs = " --rest " + q(dir_ / "anim/rest.obj") + " " + q(dir_ / "anim/poses");
  const fs::path out = dir_ / "rig";
  RunResult r = run("fit" + inputs + " --target-error 0.01 -o " + q(out));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("handles reach E_RMS"), std::string::npos) << r.err;
  const std::string report = hyperskin::test::read_text(out / "report.json");
  EXPECT_NE(report.find("\"handle_search\""), std::string::npos);
  EXPECT_NE(report.find("\"chosen_handles\": 3"), std::string::npos) << "the example has 3 bones";
  EXPECT_EQ(run("fit -q" + inputs + " --target-error 0.01 -H 4 -o " + q(dir_ / "r2")).code, 2);
  // A target that --max-handles cannot reach: the rig with the most handles, said so.
  r = run("fit" + inputs + " --target-error 0.01 --max-handles 2 -o " + q(dir_ / "r4"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("2 handles (the most tried) give E_RMS"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("warning:"), std::string::npos) << r.err;
  r = run("fit -q" + inputs + " -o " + q(dir_ / "r3"));
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--handles is required"), std::string::npos) << r.err;
}

TEST_F(Cli, WeightsOrTransformsOfAnExistingRigKeepThatHalf) {
  const std::string inputs = " --rest " + q(dir_ / "anim/rest.obj") + " " + q(dir_ / "anim/poses");
  const fs::path rig = dir_ / "rig";
  ASSERT_EQ(run("fit -q" + inputs + " -H 3 --rigid -K 2 -o " + q(rig)).code, 0);
  // The weights kept: only the transforms solved; the rig directory or its weights.npy; H from the file.
  RunResult r = run("fit" + inputs + " --weights " + q(rig) + " --rigid -o " + q(dir_ / "w"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("transforms solved for the weights of"), std::string::npos) << r.err;
  EXPECT_EQ(hyperskin::test::read_text(dir_ / "w/weights.npy"), hyperskin::test::read_text(rig / "weights.npy"));
  const std::string report = hyperskin::test::read_text(dir_ / "w/report.json");
  EXPECT_NE(report.find("\"kept\": \"weights\""), std::string::npos) << report;
  ASSERT_EQ(run("fit -q" + inputs + " --weights " + q(rig / "weights.npy") + " -H 3 -o " + q(dir_ / "w2")).code, 0);
  // The transforms kept: only the weights solved, with the influence limit; --rigid accepts rigid transforms.
  r = run("fit -q" + inputs + " --transforms " + q(rig / "transforms.npy") + " --rigid -K 2 -o " + q(dir_ / "t"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(hyperskin::test::read_text(dir_ / "t/transforms.npy"), hyperskin::test::read_text(rig / "transforms.npy"));
  // What the kept half makes meaningless, or contradicts, is a usage error before anything is written.
  for (const std::string& bad : {" --weights " + q(rig) + " -K 2", " --weights " + q(rig) + " --smooth 10",
                                 " --weights " + q(rig) + " --transforms " + q(rig),
                                 " --weights " + q(rig) + " -H 4", " --weights " + q(rig) + " --target-error 0.1",
                                 " --transforms " + q(rig) + " --solve-rest"}) {
    r = run("fit -q" + inputs + bad + " -o " + q(dir_ / "bad"));
    EXPECT_EQ(r.code, 2) << bad << ": " << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "bad")) << bad;
  }
  // A rig of another mesh: an input error naming the flag and the file.
  ASSERT_EQ(run("example -q " + q(dir_ / "other") + " --bones 3 --poses 5 --rings 10").code, 0);
  ASSERT_EQ(run("fit -q --rest " + q(dir_ / "other/rest.obj") + " " + q(dir_ / "other/poses") + " -H 3 -o " +
                q(dir_ / "other_rig"))
                .code,
            0);
  r = run("fit -q" + inputs + " --weights " + q(dir_ / "other_rig") + " -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("--weights"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("other_rig"), std::string::npos) << r.err;
  r = run("fit -q" + inputs + " --transforms " + q(dir_ / "missing.npy") + " -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 4) << r.err;
  EXPECT_NE(r.err.find("missing.npy"), std::string::npos) << r.err;
  // Affine transforms under --rigid: refused, naming the file.
  ASSERT_EQ(run("fit -q" + inputs + " -H 3 -o " + q(dir_ / "affine")).code, 0);
  r = run("fit -q" + inputs + " --transforms " + q(dir_ / "affine") + " --rigid -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("not a rotation"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "bad"));
}

TEST_F(Cli, LockedHandlesKeepTheirTransformsTheOthersAreSolved) {
  const std::string inputs = " --rest " + q(dir_ / "anim/rest.obj") + " " + q(dir_ / "anim/poses");
  const fs::path rig = dir_ / "rig";
  ASSERT_EQ(run("fit -q" + inputs + " -H 3 --rigid -K 2 -o " + q(rig)).code, 0);
  RunResult r = run("fit" + inputs + " --transforms " + q(rig) + " --lock-handles 0,2 --rigid -K 2 -o " +
                    q(dir_ / "locked"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("unlocked handles' transforms solved"), std::string::npos) << r.err;
  const hyperskin::Rig given = hyperskin::io::read_rig(rig.string()), got = hyperskin::io::read_rig((dir_ / "locked").string());
  EXPECT_EQ(got.transforms.col(0), given.transforms.col(0));
  EXPECT_EQ(got.transforms.col(2), given.transforms.col(2));
  const std::string report = hyperskin::test::read_text(dir_ / "locked/report.json");
  EXPECT_NE(report.find("\"locked_handles\": [\n      0,\n      2\n    ]"), std::string::npos) << report;
  // A handle the rig does not have, or --lock-handles without --transforms: usage errors, nothing written.
  r = run("fit -q" + inputs + " --transforms " + q(rig) + " --lock-handles 3 -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("--lock-handles: locked handle 3 is not one of the 3 handles"), std::string::npos) << r.err;
  r = run("fit -q" + inputs + " -H 3 --lock-handles 0 -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("--transforms"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "bad"));
}

TEST_F(Cli, ANewClipOnAnExistingSkeletonKeepsIt) {
  const std::string inputs = " --rest " + q(dir_ / "anim/rest.obj") + " " + q(dir_ / "anim/poses");
  const fs::path rig = dir_ / "rig";
  ASSERT_EQ(run("fit -q" + inputs + " -H 3 --rigid -K 2 --skeleton -o " + q(rig)).code, 0);
  RunResult r = run("fit" + inputs + " --weights " + q(rig) + " --rigid --skeleton -o " + q(dir_ / "clip"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("fixed bone lengths: E_RMS"), std::string::npos) << r.err;
  EXPECT_EQ(hyperskin::test::read_text(dir_ / "clip/skeleton.npy"), hyperskin::test::read_text(rig / "skeleton.npy"));
  const hyperskin::Rig got = hyperskin::io::read_rig((dir_ / "clip").string());
  for (int p = 0; p < got.num_poses(); ++p)
    for (int j = 0; j < 3; ++j)
      if (got.parents[j] >= 0) {
        const Eigen::Vector4d c(got.joints(j, 0), got.joints(j, 1), got.joints(j, 2), 1);
        EXPECT_LT((got.transform(p, j) * c - got.transform(p, got.parents[j]) * c).norm(), 1e-9);
      }
  // Weights without a skeleton (a plain rig, or weights.npy): an input error saying so; --skeleton with
  // --transforms: a usage error.
  ASSERT_EQ(run("fit -q" + inputs + " -H 3 --rigid -K 2 -o " + q(dir_ / "plain")).code, 0);
  r = run("fit -q" + inputs + " --weights " + q(dir_ / "plain") + " --rigid --skeleton -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("has no skeleton"), std::string::npos) << r.err;
  r = run("fit -q" + inputs + " --weights " + q(rig / "weights.npy") + " --rigid --skeleton -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("not a rig directory"), std::string::npos) << r.err;
  r = run("fit -q" + inputs + " --transforms " + q(rig) + " --rigid --skeleton -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "bad"));
}

TEST_F(Cli, SeveralClipsShareOneSkin) {
  // One character, two clips: the example's 10 poses split into walk/ (the first 5) and run/ (the last 5).
  ASSERT_EQ(run("example -q " + q(dir_ / "ten") + " --bones 3 --poses 10").code, 0);
  std::vector<fs::path> poses;
  for (const auto& e : fs::directory_iterator(dir_ / "ten/poses")) poses.push_back(e.path());
  std::sort(poses.begin(), poses.end());
  ASSERT_EQ(poses.size(), 10u);
  for (int p = 0; p < 10; ++p) {
    const fs::path clip = dir_ / (p < 5 ? "walk" : "run");
    fs::create_directories(clip);
    fs::copy_file(poses[p], clip / poses[p].filename());
  }
  const std::string rest = " --rest " + q(dir_ / "ten/rest.obj");
  const std::string clips = " --clip " + q(dir_ / "walk") + " --clip " + q(dir_ / "run");
  const fs::path out = dir_ / "rig";
  RunResult r = run("fit" + rest + clips + " -H 3 --rigid -K 2 --gltf " + q(dir_ / "clips.glb") + " --write-poses -o " +
                    q(out));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("10 poses in 2 clips"), std::string::npos) << r.err;
  const std::string report = hyperskin::test::read_text(out / "report.json");
  for (const char* needle : {"\"clips\"", "\"name\": \"walk\"", "\"name\": \"run\"", "\"first_pose\": 5"})
    EXPECT_NE(report.find(needle), std::string::npos) << needle << " in " << report;
  EXPECT_EQ(hyperskin::io::read_npy((out / "transforms.npy").string()).shape,
            (std::vector<std::int64_t>{10, 3, 3, 4}));
  EXPECT_TRUE(fs::exists(out / "poses/run" / poses[7].filename()));
  const std::string glb = hyperskin::test::read_text(dir_ / "clips.glb");
  EXPECT_NE(glb.find("\"name\":\"walk\""), std::string::npos);
  EXPECT_NE(glb.find("\"name\":\"run\""), std::string::npos);
  // One skin for both: --weights on a clip gives back the rig's own transforms' error.
  ASSERT_EQ(run("fit -q" + rest + " " + q(dir_ / "run") + " --weights " + q(out) + " --rigid -o " + q(dir_ / "w")).code, 0);
  // Bad uses: a single --clip, clips with other inputs, clips of other meshes, OBJ clips without a shared --rest.
  EXPECT_EQ(run("fit -q" + rest + " --clip " + q(dir_ / "walk") + " -H 3 -o " + q(dir_ / "bad")).code, 2);
  EXPECT_EQ(run("fit -q" + rest + clips + " " + q(dir_ / "walk") + " -H 3 -o " + q(dir_ / "bad")).code, 2);
  EXPECT_EQ(run("fit -q" + rest + " -H 3 -o " + q(dir_ / "bad")).code, 2);
  ASSERT_EQ(run("example -q " + q(dir_ / "small") + " --bones 3 --poses 5 --rings 10").code, 0);
  r = run("fit -q" + rest + clips + " --clip " + q(dir_ / "small/poses") + " -H 3 -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("small/poses/0001.obj: 240 vertices"), std::string::npos) << r.err;
  r = run("fit -q" + clips + " -H 3 -o " + q(dir_ / "bad"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("--rest"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "bad"));
}

TEST_F(Cli, TimeLimitWritesTheBestRigSoFarWithAWarning) {
  const fs::path out = dir_ / "rig";
  const RunResult r = run("fit --rest " + q(dir_ / "anim/rest.obj") + " -H 3 -o " + q(out) + " --time-limit 0.000001 " +
                          q(dir_ / "anim/poses"));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: --time-limit"), std::string::npos) << r.err;
  const auto w = hyperskin::io::read_npy((out / "weights.npy").string());
  EXPECT_EQ(w.shape, (std::vector<std::int64_t>{48 * 24, 3}));
}

TEST_F(Cli, TooManyHandlesForThePosesAreReducedWithAWarning) {
  // 5 poses determine at most 3·5 + 1 = 16 handles: 300 would take minutes and could not help.
  const fs::path out = dir_ / "rig";
  const auto started = std::chrono::steady_clock::now();
  const RunResult r = run("fit --rest " + q(dir_ / "anim/rest.obj") + " -H 300 -o " + q(out) + " " +
                          q(dir_ / "anim/poses"));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("300 handles are more than the 16 that 5 poses can tell apart"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("fitted 16 handles"), std::string::npos) << r.err;
  const auto w = hyperskin::io::read_npy((out / "weights.npy").string());
  EXPECT_EQ(w.shape, (std::vector<std::int64_t>{48 * 24, 16}));
  // Not a timing assertion: a bound far above the seconds this takes, against the minutes it took before.
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count(), 120.0);
}

TEST_F(Cli, VersionAndGroupedHelp) {
  const fs::path text = dir_ / "out.txt";
  ASSERT_EQ(std::system((std::string(HYPERSKIN_CLI) + " --version > " + q(text)).c_str()), 0);
  EXPECT_EQ(hyperskin::test::read_text(text), "hyperskin " HYPERSKIN_VERSION "\n");
  ASSERT_EQ(std::system((std::string(HYPERSKIN_CLI) + " fit --help > " + q(text)).c_str()), 0);
  const std::string help = hyperskin::test::read_text(text);
  // The groups, in this order, and no CLI11 artefacts of bool defaults.
  size_t at = 0;
  for (const char* group : {"Basics:", "Outputs:", "Game-engine rigs:", "Solver (advanced):"}) {
    const size_t found = help.find(group, at);
    EXPECT_NE(found, std::string::npos) << group << " in\n" << help;
    at = found == std::string::npos ? at : found;
  }
  EXPECT_EQ(help.find("{false}"), std::string::npos) << help;
  EXPECT_EQ(help.find("{true}"), std::string::npos) << help;
  for (const char* flag : {"--rest", "--out", "--write-poses", "--force", "--gltf", "--time-limit", "--quiet",
                           "--verbose", "--preset"})
    EXPECT_NE(help.find(flag), std::string::npos) << flag;
}

TEST_F(Cli, RigidSparseFitWritesAGltfThatTheValidatorAccepts) {
  const fs::path out = dir_ / "rig", glb = dir_ / "rig.glb";
  const RunResult r = run(fit_args(out) + " --rigid --max-influences 2 --solve-rest --gltf " + q(glb));
  ASSERT_EQ(r.code, 0) << r.err;
  ASSERT_TRUE(fs::exists(glb));
  EXPECT_TRUE(fs::exists(out / "rest.npy"));
  const auto w = hyperskin::io::read_npy((out / "weights.npy").string());
  for (size_t i = 0; i < w.data.size(); i += 3)
    EXPECT_LE((w.data[i] > 0) + (w.data[i + 1] > 0) + (w.data[i + 2] > 0), 2);
  std::ifstream f(out / "report.json");
  std::stringstream s;
  s << f.rdbuf();
  EXPECT_NE(s.str().find("\"e_rms_before\""), std::string::npos);
  EXPECT_NE(s.str().find("\"rigid\": true"), std::string::npos);
  // eval picks up the rig's own rest positions (rest.npy).
  EXPECT_EQ(run("eval --rest " + q(dir_ / "anim/rest.obj") + " --rig " + q(out) + " " + q(dir_ / "anim/poses")).code,
            0);
  const std::string node = HYPERSKIN_NODE, validator = HYPERSKIN_GLTF_VALIDATOR;
  if (node.empty() || !fs::exists(fs::path(validator).parent_path() / "node_modules"))
    GTEST_SKIP() << "node or the glTF validator is not installed (scripts/install-deps.sh installs them)";
  EXPECT_EQ(std::system((node + " " + q(validator) + " " + q(glb) + " > " + q(dir_ / "v.txt")).c_str()), 0);
}

TEST_F(Cli, GltfWithoutRigidIsAUsageErrorAndWritesNothing) {
  const fs::path out = dir_ / "rig", glb = dir_ / "rig.glb";
  RunResult r = run(fit_args(out) + " --gltf " + q(glb));
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--gltf needs --rigid"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(glb));
}

TEST_F(Cli, RefinementOptionsOutOfRangeAreUsageErrors) {
  const fs::path out = dir_ / "rig";
  RunResult r = run(fit_args(out) + " --max-influences -1");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--max-influences must be at least 0 (got -1)"), std::string::npos) << r.err;
  r = run(fit_args(out) + " --rigid --refine-iters 0");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--rigid works inside the refinement, which --refine-iters 0 turns off"), std::string::npos)
      << r.err;
  r = run(fit_args(out) + " --smooth -1");
  EXPECT_EQ(r.code, 2);
  r = run(fit_args(out) + " --threads 100000");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--threads must be in [0, 1024] (got 100000)"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(Cli, MoreInfluencesThanHandlesMeansNoLimit) {
  // As in Dem Bones and every engine: -K 8 with 3 handles is the dense rig, not an error.
  const fs::path limited = dir_ / "k8", dense = dir_ / "dense";
  ASSERT_EQ(run(fit_args(limited) + " -K 8").code, 0);
  ASSERT_EQ(run(fit_args(dense)).code, 0);
  EXPECT_EQ(hyperskin::test::read_text(limited / "weights.npy"), hyperskin::test::read_text(dense / "weights.npy"));
}

/// True if `dir` holds an entry whose name starts with '.' (a staging directory or file left behind).
bool has_hidden_entries(const fs::path& dir) {
  for (auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string()[0] == '.') return true;
  return false;
}

TEST_F(Cli, PoseFacesThatDifferFromTheRestPoseGiveAWarning) {
  const auto pose = hyperskin::io::read_obj((dir_ / "anim/poses/0002.obj").string());
  Eigen::MatrixXi faces = pose.faces;
  std::swap(faces(0, 1), faces(0, 2));
  hyperskin::io::write_obj((dir_ / "anim/poses/0002.obj").string(), pose.vertices, faces);
  const RunResult r = run(fit_args(dir_ / "rig"));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("0002.obj: faces differ from the rest pose"), std::string::npos) << r.err;
}

TEST_F(Cli, TheRestPosePassedAgainAmongThePosesGivesAWarning) {
  const RunResult r = run(fit_args(dir_ / "rig") + " " + q(dir_ / "anim/rest.obj"));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("was the rest pose passed again among the poses?"), std::string::npos) << r.err;
}

TEST_F(Cli, AFullDiskIsAnIoErrorAndLeavesNoOutput) {
  // A file-size limit makes every large write fail as on a full disk (EFBIG instead of ENOSPC).
  const fs::path out = dir_ / "rig";
  const fs::path err = dir_ / "stderr.txt";
  const int status = std::system(
      ("bash -c \"ulimit -f 16; " + std::string(HYPERSKIN_CLI) + " " + fit_args(out) + "\" 2> " + q(err)).c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 4);
  std::ifstream f(err);
  std::stringstream s;
  s << f.rdbuf();
  EXPECT_NE(s.str().find("rig/weights.npy: write error"), std::string::npos) << s.str();
  EXPECT_EQ(s.str().find(".partial"), std::string::npos) << s.str();
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(has_hidden_entries(dir_));
}

TEST_F(Cli, CtrlCStopsTheFitAndLeavesNoOutput) {
  ASSERT_EQ(run("example -q " + q(dir_ / "big") + " --bones 8 --poses 40 --rings 1000 --noise 1e-3").code, 0);
  const fs::path out = dir_ / "rig";
  // The interrupt comes once Step 2 reports its fifth iteration on all vertices (of about 70; its progress lines on
  // stderr, read through a pipe), not after a fixed delay: this fit takes under a second on an idle machine of 2
  // cores, so a delay of 1.5 s had let it finish first.
  int pipe_ends[2];
  ASSERT_EQ(pipe(pipe_ends), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    dup2(pipe_ends[1], STDERR_FILENO);
    close(pipe_ends[0]);
    close(pipe_ends[1]);
    const std::string rest = (dir_ / "big/rest.obj").string(), poses = (dir_ / "big/poses").string();
    execl(HYPERSKIN_CLI, HYPERSKIN_CLI, "fit", "-v", "--rest", rest.c_str(), "-H", "8", "--flat-tol", "0",
          "--flat-max-iters", "100000", "-o", out.c_str(), poses.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  close(pipe_ends[1]);
  FILE* progress = fdopen(pipe_ends[0], "r");
  ASSERT_NE(progress, nullptr);
  char line[4096];
  bool seen = false;
  while (!seen && std::fgets(line, sizeof line, progress))
    seen = std::string(line).find("[step 2  ] iteration 5 ") != std::string::npos;
  kill(child, SIGINT);
  while (std::fgets(line, sizeof line, progress)) {
  }  // (read to the end, so that the child never waits on a full pipe)
  std::fclose(progress);
  EXPECT_TRUE(seen) << "no fifth iteration of Step 2 in the fit's progress";
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 130);
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(has_hidden_entries(dir_));
}

TEST_F(Cli, OutputFilesAreBitIdenticalAcrossRunsAndThreadCounts) {
  ASSERT_EQ(run("example -q " + q(dir_ / "big") + " --bones 4 --poses 6 --rings 80").code, 0);  // > 2 blocks of 256
  auto fit_to = [&](const fs::path& out, int threads) {
    return run("fit -q --threads " + std::to_string(threads) + " --rest " + q(dir_ / "big/rest.obj") +
               " -H 4 -K 3 -o " + q(out) + " " + q(dir_ / "big/poses"))
        .code;
  };
  ASSERT_EQ(fit_to(dir_ / "a", 1), 0);
  ASSERT_EQ(fit_to(dir_ / "b", 2), 0);
  ASSERT_EQ(fit_to(dir_ / "c", 2), 0);
  auto bytes = [](const fs::path& p) {
    std::ifstream f(p, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(f), {});
  };
  for (const char* file : {"weights.npy", "transforms.npy"})
    for (const char* other : {"b", "c"}) EXPECT_EQ(bytes(dir_ / "a" / file), bytes(dir_ / other / file)) << file;
}

TEST_F(Cli, EveryDeclaredOptionIsInTheHelpWithItsDefaultAndInTheReport) {
  // Walks the library's declarations (options.h): nothing a user can set is missing from --help or report.json.
  const fs::path text = dir_ / "help.txt", out = dir_ / "rig";
  ASSERT_EQ(std::system((std::string(HYPERSKIN_CLI) + " fit --help > " + q(text)).c_str()), 0);
  const std::string help = hyperskin::test::read_text(text);
  ASSERT_EQ(run(fit_args(out)).code, 0);
  const std::string report = hyperskin::test::read_text(out / "report.json");
  const hyperskin::FitOptions defaults;
  int count = 0;
  hyperskin::for_each_option(defaults, [&](std::string_view, const hyperskin::OptionInfo& info, auto value) {
    ++count;
    std::string flag = "--" + std::string(info.name);
    std::replace(flag.begin(), flag.end(), '_', '-');
    using T = std::remove_cvref_t<decltype(*value)>;
    if constexpr (std::is_same_v<T, bool>) {
      if (*value) flag = "--no-" + flag.substr(2);  // a bool option's flag turns it away from its default
    }
    const size_t at = help.find(flag + " ");
    ASSERT_NE(at, std::string::npos) << flag << " not in --help";
    const std::string line = help.substr(at, help.find('\n', help.find(std::string(info.help).substr(0, 20), at)) - at);
    EXPECT_NE(line.find(std::string(info.help)), std::string::npos) << flag << ": " << line;
    if constexpr (!std::is_same_v<T, bool>) {
      if (info.name != "handles") {  // required: no default shown
        EXPECT_NE(line.find("(default " + hyperskin::format_option_value(*value)), std::string::npos)
            << flag << ": " << line;
      }
    }
    EXPECT_NE(report.find("\"" + std::string(info.name) + "\": "), std::string::npos) << info.name << " not in report";
  });
  EXPECT_EQ(count, 37);
}

TEST_F(Cli, ByDefaultOneLinePerStageAndTheLastNamesTheFiles) {
  const fs::path out = dir_ / "rig", glb = dir_ / "rig.glb";
  const std::string args = "fit --rest " + q(dir_ / "anim/rest.obj") + " -H 3 -o " + q(out) + " --rigid -K 2 --gltf " +
                           q(glb) + " " + q(dir_ / "anim/poses");
  RunResult r = run(args);
  ASSERT_EQ(r.code, 0) << r.err;
  std::vector<std::string> lines;
  std::istringstream in(r.err);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  // read, steps 1-3, the refinement, and the last line; no carriage returns when stderr is not a terminal.
  EXPECT_EQ(lines.size(), 6u) << r.err;
  EXPECT_EQ(r.err.find('\r'), std::string::npos);
  ASSERT_FALSE(lines.empty());
  const std::string& last = lines.back();
  for (const char* needle : {"E_RMS ", "distance RMS ", "max ", "in the input's units", "weights.npy", "transforms.npy",
                             "skin.txt", "report.json", "rig.glb"})
    EXPECT_NE(last.find(needle), std::string::npos) << needle << " in " << last;
  // -v: a line per start and per iteration or pass as well. (This example is an exact rig, whose blend-structure
  // start leaves Step 2 no iteration to run: the refinement's passes show the per-iteration lines.)
  r = run(args + " --force -v");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_GT(std::count(r.err.begin(), r.err.end(), '\n'), 30) << r.err;
  EXPECT_NE(r.err.find("[step 2  ] start from "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("[refine  ] placing the handles: pass 1 "), std::string::npos) << r.err;
}

TEST_F(Cli, OnATerminalALiveLineRewritesItself) {
  // script(1) gives the command a terminal; the live line is rewritten with a carriage return and cleared before the
  // next stage line.
  if (std::system("command -v script > /dev/null") != 0) GTEST_SKIP() << "script(1) is not installed";
  const fs::path log = dir_ / "tty.txt", out = dir_ / "rig";
  const std::string command = std::string(HYPERSKIN_CLI) + " fit --rest " + q(dir_ / "anim/rest.obj") +
                              " -H 3 -o " + q(out) + " " + q(dir_ / "anim/poses");
  ASSERT_EQ(std::system(("script -qec " + q(command) + " " + q(log) + " > /dev/null").c_str()), 0);
  const std::string tty = hyperskin::test::read_text(log);
  EXPECT_NE(tty.find("\r\033[K[step 2] "), std::string::npos) << tty;
  EXPECT_NE(tty.find("[step 3  ]"), std::string::npos) << tty;
}

TEST_F(Cli, EvalScoresAKnownRigStoredAsDmat) {
  // The layout of ../shared/data/*/truth: weights.dmat and one .Tmat per pose, named after the poses.
  const std::string data = std::string(HYPERSKIN_DATA_DIR) + "/cylinder";
  if (!fs::exists(data + "/truth/weights.dmat")) GTEST_SKIP() << data << " not found";
  const fs::path metrics = dir_ / "metrics.json";
  const int status = std::system((std::string(HYPERSKIN_CLI) + " eval --json --rest " + q(data + "/rest.obj") +
                                  " --rig " + q(data + "/truth") + " " + q(data + "/poses") + " > " + q(metrics))
                                     .c_str());
  ASSERT_EQ(WEXITSTATUS(status), 0);
  const std::string json = hyperskin::test::read_text(metrics);
  const size_t at = json.find("\"e_rms\": ");
  ASSERT_NE(at, std::string::npos) << json;
  // The shared data's README: the truth reproduces the poses to E_RMS 0.0002 (the rounding of the OBJ files).
  EXPECT_LT(std::stod(json.substr(at + 9)), 1e-3) << json;
}

#ifndef HYPERSKIN_BLENDER
#define HYPERSKIN_BLENDER ""
#endif

/// Fits a rigid rig with a glTF export (weights pruned below 0.001, the default), plays the glTF back in Blender (its
/// own glTF importer, tests/blender/play_gltf.py) and returns the largest distance, over the diagonal, between what
/// Blender shows and hyperskin's reconstruction of the rig as exported. Checks the joints (the handles and the root)
/// and the frames.
/// With --skeleton in `extra`, also that the armature's bones form the skeleton's hierarchy (the joints of roots
/// under the root joint).
double blender_playback_error(Cli& t, const fs::path& rest, const fs::path& poses, const fs::path& dir, int handles,
                              int K, const std::string& extra = "") {
  const fs::path out = dir / "rig", glb = dir / "rig.glb", played = dir / "played";
  const RunResult r = t.run("fit -q --rest " + q(rest) + " " + q(poses) + " -H " + std::to_string(handles) +
                            " --rigid -K " + std::to_string(K) + " --gltf " + q(glb) + " -o " + q(out) + " " + extra);
  EXPECT_EQ(r.code, 0) << r.err;
  const std::string command = std::string(HYPERSKIN_BLENDER) +
                              " -b --factory-startup --python-exit-code 1 --python " HYPERSKIN_SOURCE_DIR
                              "/tests/blender/play_gltf.py -- " + q(glb) + " " + q(played) + " > " +
                              q(dir / "blender.log") + " 2>&1";
  if (std::system(command.c_str()) != 0) {
    ADD_FAILURE() << hyperskin::test::read_text(dir / "blender.log");
    return INFINITY;
  }
  hyperskin::io::AnimationSource source;
  source.rest = rest.string();
  const hyperskin::Animation a = hyperskin::io::read_animation({poses.string()}, source);
  hyperskin::Rig rig = hyperskin::io::read_rig(out.string());
  rig.weights = hyperskin::prune_weights(rig.weights, 1e-3);
  EXPECT_EQ(rig.has_skeleton(), extra.find("--skeleton") != std::string::npos);
  if (rig.has_skeleton()) {
    std::string expected_bones = "hyperskin_root -\n";
    for (int j = 0; j < handles; ++j)
      expected_bones += "handle_" + std::to_string(j) + " " +
                        (rig.parents[j] < 0 ? std::string("hyperskin_root")
                                            : "handle_" + std::to_string(rig.parents[j])) +
                        "\n";
    // Blender lists the bones parents first; compare as sets of lines.
    auto lines = [](const std::string& text) {
      std::vector<std::string> out;
      std::istringstream in(text);
      for (std::string line; std::getline(in, line);) out.push_back(line);
      std::sort(out.begin(), out.end());
      return out;
    };
    EXPECT_EQ(lines(hyperskin::test::read_text(fs::path(played.string() + ".bones.txt"))), lines(expected_bones));
  }
  const Eigen::MatrixXd expected = hyperskin::skin(a.rest, rig);  // 3P by N
  EXPECT_EQ(hyperskin::test::read_text(fs::path(played.string() + ".txt")),
            "bones " + std::to_string(handles + 1) + " frames " + std::to_string(a.num_poses()) + " vertices " +
                std::to_string(a.num_vertices()) + "\n");
  const hyperskin::io::NpyArray shown = hyperskin::io::read_npy(played.string() + ".npy");
  if (shown.shape != std::vector<std::int64_t>{a.num_poses(), a.num_vertices(), 3}) {
    ADD_FAILURE() << "Blender showed another number of frames or vertices";
    return INFINITY;
  }
  double worst = 0;
  for (int p = 0; p < a.num_poses(); ++p)
    for (int i = 0; i < a.num_vertices(); ++i) {
      const Eigen::Vector3d b(&shown.data[(static_cast<size_t>(p) * a.num_vertices() + i) * 3]);
      worst = std::max(worst, (b - expected.block<3, 1>(3 * p, i)).norm());
    }
  return worst / hyperskin::bounding_box_diagonal(a.rest);
}

TEST_F(Cli, BlenderPlaysTheExportedGltfAsHyperskinReconstructsIt) {
  if (std::string(HYPERSKIN_BLENDER).empty()) GTEST_SKIP() << "Blender is not installed (scripts/install-deps.sh)";
  const double error = blender_playback_error(*this, dir_ / "anim/rest.obj", dir_ / "anim/poses", dir_, 3, 2);
  std::printf("Blender plays the tube's glTF to %.3g of the diagonal\n", error);
  EXPECT_LT(error, 1e-5);
}

TEST_F(Cli, BlenderPlaysASkeletonAsOneArmatureWithItsHierarchy) {
  if (std::string(HYPERSKIN_BLENDER).empty()) GTEST_SKIP() << "Blender is not installed (scripts/install-deps.sh)";
  const double error =
      blender_playback_error(*this, dir_ / "anim/rest.obj", dir_ / "anim/poses", dir_, 3, 2, "--skeleton");
  std::printf("Blender plays the tube's skeleton glTF to %.3g of the diagonal\n", error);
  EXPECT_LT(error, 1e-5);
}

TEST_F(Cli, BlenderPlaysTheHorseGallopSkeleton) {
  // The skeleton of the shared data's horse-gallop (30 bones, 4 influences, 48 frames).
  if (std::string(HYPERSKIN_BLENDER).empty()) GTEST_SKIP() << "Blender is not installed (scripts/install-deps.sh)";
  const fs::path data = fs::path(HYPERSKIN_DATA_DIR) / "horse-gallop";
  if (!fs::exists(data / "rest.obj")) GTEST_SKIP() << data << " not found";
  const double error = blender_playback_error(*this, data / "rest.obj", data / "poses", dir_, 30, 4,
                                              "--skeleton --skeleton-passes 3");
  std::printf("Blender plays horse-gallop's skeleton glTF to %.3g of the diagonal\n", error);
  EXPECT_LT(error, 1e-5);
}

TEST_F(Cli, BlenderPlaysTheHorseGallopGltf) {
  // The engine rig of the shared data's horse-gallop (30 bones, 4 influences, 48 frames).
  if (std::string(HYPERSKIN_BLENDER).empty()) GTEST_SKIP() << "Blender is not installed (scripts/install-deps.sh)";
  const fs::path data = fs::path(HYPERSKIN_DATA_DIR) / "horse-gallop";
  if (!fs::exists(data / "rest.obj")) GTEST_SKIP() << data << " not found";
  const double error = blender_playback_error(*this, data / "rest.obj", data / "poses", dir_, 30, 4);
  std::printf("Blender plays horse-gallop's glTF to %.3g of the diagonal\n", error);
  EXPECT_LT(error, 1e-5);
}
