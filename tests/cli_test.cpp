// End-to-end tests of the command-line tool: outputs, and bad input giving a clear error, its exit code and no output.
#include <gtest/gtest.h>
#include <hyperskin/io/npy.h>
#include <hyperskin/io/obj.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

namespace fs = std::filesystem;

#ifndef HYPERSKIN_CLI
#define HYPERSKIN_CLI ""
#endif

namespace {

struct RunResult {
  int code;
  std::string err;
};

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

  static std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

  RunResult run(const std::string& args) {
    const fs::path err = dir_ / "stderr.txt";
    const int status = std::system((std::string(HYPERSKIN_CLI) + " " + args + " 2> " + q(err)).c_str());
    std::ifstream f(err);
    std::stringstream s;
    s << f.rdbuf();
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, s.str()};
  }

  std::string fit_args(const fs::path& out) {
    return "fit -q --rest " + q(dir_ / "anim/rest.obj") + " -H 3 -o " + q(out) + " " + q(dir_ / "anim/poses");
  }

  fs::path dir_;
};

}  // namespace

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

TEST_F(Cli, TimeLimitWritesTheBestRigSoFarWithAWarning) {
  const fs::path out = dir_ / "rig";
  const RunResult r = run("fit --rest " + q(dir_ / "anim/rest.obj") + " -H 3 -o " + q(out) + " --time-limit 0.000001 " +
                          q(dir_ / "anim/poses"));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: --time-limit"), std::string::npos) << r.err;
  const auto w = hyperskin::io::read_npy((out / "weights.npy").string());
  EXPECT_EQ(w.shape, (std::vector<std::int64_t>{48 * 24, 3}));
}

TEST_F(Cli, TooManyHandlesForThePosesGivesAWarningWithASuggestion) {
  // 5 poses determine at most 3·5 + 1 = 16 handles.
  const fs::path out = dir_ / "rig";
  const RunResult r = run("fit --rest " + q(dir_ / "anim/rest.obj") + " -H 17 -o " + q(out) + " --flat-max-iters 3 " +
                          q(dir_ / "anim/poses"));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("Try --handles 16"), std::string::npos) << r.err;
}

TEST_F(Cli, HelpDocumentsEveryFitOption) {
  const fs::path help = dir_ / "help.txt";
  ASSERT_EQ(std::system((std::string(HYPERSKIN_CLI) + " fit --help > " + q(help)).c_str()), 0);
  std::ifstream f(help);
  std::stringstream s;
  s << f.rdbuf();
  for (const char* opt :
       {"--rest", "--handles", "--out", "--write-poses", "--flat-max-iters", "--flat-tol", "--simplex-max-sweeps",
        "--normal-weight", "--start-fraction", "--time-limit", "--threads", "--quiet"})
    EXPECT_NE(s.str().find(opt), std::string::npos) << opt;
}
