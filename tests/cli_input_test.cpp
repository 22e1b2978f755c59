// Issue 5 at the command line: one case per kind of bad input (a clear one-line error naming the file or option, the
// documented exit code, nothing left behind) and per kind of degenerate but legal animation (exit 0, a warning naming
// the problem, a rig with finite weights and transforms). The library-level counterparts are in fit_test.cpp
// (DegenerateFit) and obj_test.cpp.
#include <gtest/gtest.h>
#include <hyperskin/io/npy.h>
#include <hyperskin/io/obj.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "cli_util.h"

namespace fs = std::filesystem;
using hyperskin::io::ObjMesh;

namespace {

using hyperskin::test::q;
using hyperskin::test::read_text;
using hyperskin::test::RunResult;

void write_text(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p, std::ios::binary) << text;
}

/// The number after `"key": ` in a JSON text, after the first occurrence of `after` (NaN when not found).
double json_number(const std::string& json, const std::string& after, const std::string& key) {
  const size_t start = json.find(after);
  if (start == std::string::npos) return std::nan("");
  const size_t at = json.find("\"" + key + "\": ", start);
  if (at == std::string::npos) return std::nan("");
  return std::strtod(json.c_str() + at + key.size() + 4, nullptr);
}

/// The E_RMS that `hyperskin fit` wrote into report.json.
double reported_e_rms(const fs::path& rig) {
  return json_number(read_text(rig / "report.json"), "\"metrics\"", "e_rms");
}

/// Everything under `dir` that the test did not put there: entries other than `expected`, or hidden ones (staging).
std::vector<std::string> unexpected_entries(const fs::path& dir, const std::vector<std::string>& expected) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (std::find(expected.begin(), expected.end(), name) == expected.end()) out.push_back(name);
  }
  return out;
}

/// The example animation's size (anim/ in every test's directory): 6 rings of 6 vertices, 3 poses.
constexpr int kVertices = 36, kPoses = 3;

/// A temporary directory with a small built-in example animation in anim/.
class CliInput : public ::testing::Test {
 protected:
  void SetUp() override {
    if (std::string(HYPERSKIN_CLI).empty()) GTEST_SKIP() << "CLI not built";
    std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    std::replace(name.begin(), name.end(), '/', '_');
    dir_ = fs::temp_directory_path() / ("hyperskin_cli_input_" + std::to_string(::getpid()) + "_" + name);
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    ASSERT_EQ(run("example -q " + q(dir_ / "anim") + " --bones 2 --poses 3 --rings 6 --segments 6 --noise 1e-3").code,
              0);
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }

 public:
  RunResult run(const std::string& args) const { return hyperskin::test::run_cli(args, dir_ / "stderr.txt"); }

  fs::path dir() const { return dir_; }
  fs::path rest() const { return dir_ / "anim/rest.obj"; }
  fs::path poses() const { return dir_ / "anim/poses"; }
  fs::path pose(int p) const {
    char name[16];
    std::snprintf(name, sizeof name, "%04d.obj", p);
    return poses() / name;
  }
  /// "--rest anim/rest.obj anim/poses": the example's files.
  std::string example_inputs() const { return "--rest " + q(rest()) + " " + q(poses()); }
  /// The example's files with -H.
  std::string example_args(int handles = 2) const { return example_inputs() + " -H " + std::to_string(handles); }

  /// Replaces line `line_no` (1-based) of the file.
  void replace_line(const fs::path& file, int line_no, const std::string& line) const {
    std::istringstream in(read_text(file));
    std::string out, l;
    for (int k = 1; std::getline(in, l); ++k) out += (k == line_no ? line : l) + "\n";
    write_text(file, out);
  }

  /// Writes rest.obj and poses/0001.obj... under dir/name; returns "--rest REST POSES".
  std::string write_animation(const std::string& name, const Eigen::MatrixXd& rest, const Eigen::MatrixXi& faces,
                              const std::vector<Eigen::MatrixXd>& poses) const {
    const fs::path d = dir_ / name;
    fs::create_directories(d / "poses");
    hyperskin::io::write_obj((d / "rest.obj").string(), rest, faces);
    for (size_t p = 0; p < poses.size(); ++p) {
      char file[16];
      std::snprintf(file, sizeof file, "%04d.obj", static_cast<int>(p + 1));
      hyperskin::io::write_obj((d / "poses" / file).string(), poses[p], faces);
    }
    return "--rest " + q(d / "rest.obj") + " " + q(d / "poses");
  }

  /// The example's rest mesh and its poses (n by 3 each).
  ObjMesh example_rest() const { return hyperskin::io::read_obj(rest().string()); }
  std::vector<Eigen::MatrixXd> example_poses() const {
    std::vector<Eigen::MatrixXd> out;
    for (int p = 1; p <= kPoses; ++p) out.push_back(hyperskin::io::read_obj(pose(p).string()).vertices);
    return out;
  }

 protected:
  fs::path dir_;
};

// ---- Item 1: bad input. One line on stderr naming the file (or option) and the problem, the documented exit code,
// and no output: neither --out (whose parent directory did not exist either) nor a staging directory.

struct BadInput {
  std::string name;
  int exit_code;                                  // README, "Exit codes"
  std::vector<std::string> says;                  // substrings of the error line
  std::function<std::string(CliInput&)> prepare;  // writes the bad files; returns the fit arguments but -q and -o
};

// Line 5 of every example pose is a 'v' line; the bad lines replace it, so that the messages name line 5.
const BadInput kBadInputs[] = {
    // Missing, unreadable and empty files. The tests run as root, so a chmod 000 file would still be readable: the
    // unreadable files are a directory where a file is expected, and a path that passes through a regular file.
    {"MissingPoseFile",
     4,
     {"nope.obj: cannot open for reading (No such file or directory)"},
     [](CliInput& t) { return t.example_args() + " " + q(t.dir() / "nope.obj"); }},
    {"MissingRestFile",
     4,
     {"nope.obj: cannot open for reading (No such file or directory)"},
     [](CliInput& t) { return "--rest " + q(t.dir() / "nope.obj") + " -H 2 " + q(t.poses()); }},
    {"UnreadableRestIsADirectory",
     4,
     {"adir: read error (Is a directory)"},
     [](CliInput& t) {
       fs::create_directories(t.dir() / "adir");
       return "--rest " + q(t.dir() / "adir") + " -H 2 " + q(t.poses());
     }},
    {"UnreadablePathThroughAFile",
     4,
     {"file/0001.obj: cannot open for reading (Not a directory)"},
     [](CliInput& t) {
       write_text(t.dir() / "file", "x");
       return t.example_args() + " " + q(t.dir() / "file/0001.obj");
     }},
    {"EmptyPoseFile",
     3,
     {"0002.obj: no vertices"},
     [](CliInput& t) {
       write_text(t.pose(2), "");
       return t.example_args();
     }},
    {"RestWithoutVertexLines",
     3,
     {"rest.obj: no vertices"},
     [](CliInput& t) {
       write_text(t.rest(), "# exported by nothing\no empty\n");
       return t.example_args();
     }},
    {"DirectoryWithoutObjFiles",
     3,
     {"empty: no .obj files"},
     [](CliInput& t) {
       write_text(t.dir() / "empty/readme.txt", "v 1 2 3\n");
       return "--rest " + q(t.rest()) + " -H 2 " + q(t.dir() / "empty");
     }},
    {"OnlyTheRestPose",
     3,
     {"no poses: only the rest pose", "rest.obj was given"},
     [](CliInput& t) { return "-H 2 " + q(t.rest()); }},
    // Not an OBJ file.
    {"BinaryFile",
     3,
     {"0002.obj: not an OBJ file (binary data)"},
     [](CliInput& t) {
       write_text(t.pose(2), std::string("\x7f"
                                         "ELF\x02\x01\x01\0\0\0\0\0\0\0\0\0v 1 2 3\n",
                                         24));
       return t.example_args();
     }},
    {"HtmlFile",
     3,
     {"0002.obj: not an OBJ file", "HTML"},
     [](CliInput& t) {
       write_text(
           t.pose(2),
           "<!DOCTYPE html>\n<html><head><title>404 Not Found</title></head>\n<body>No such mesh</body></html>\n");
       return t.example_args();
     }},
    {"TruncatedVertexLine",
     3,
     {"0002.obj:5: 'v' line has fewer than 3 coordinates"},
     [](CliInput& t) {  // the file ends in the middle of line 5
       const std::string text = read_text(t.pose(2));
       size_t at = 0;
       for (int k = 0; k < 4; ++k) at = text.find('\n', at) + 1;
       write_text(t.pose(2), text.substr(0, at) + "v 0.5 0.2");
       return t.example_args();
     }},
    {"TruncatedFaceLine",
     3,
     {"0001.obj:", ": face with 2 vertices (need at least 3)"},
     [](CliInput& t) {  // the file ends in the middle of its last face
       std::string text = read_text(t.pose(1));
       text.resize(text.rfind(' '));
       write_text(t.pose(1), text);
       return t.example_args();
     }},
    // Malformed numbers.
    {"MalformedNumber",
     3,
     {"0002.obj:5: malformed number 'abc' in 'v' line"},
     [](CliInput& t) {
       t.replace_line(t.pose(2), 5, "v 0.5 abc 0.25");
       return t.example_args();
     }},
    {"DecimalComma",
     3,
     {"0002.obj:5: malformed number '0,5' in 'v' line"},
     [](CliInput& t) {
       t.replace_line(t.pose(2), 5, "v 0,5 0.25 1");
       return t.example_args();
     }},
    {"TruncatedNumber",
     3,
     {"0002.obj:5: malformed number '1.5e' in 'v' line"},
     [](CliInput& t) {
       t.replace_line(t.pose(2), 5, "v 0.5 0.25 1.5e");
       return t.example_args();
     }},
    // Face indices out of range or zero.
    {"FaceIndexOutOfRange",
     3,
     {"0002.obj:5: face index 999 out of range (the file has 35 vertices)"},
     [](CliInput& t) {
       t.replace_line(t.pose(2), 5, "f 1 2 999");
       return t.example_args();
     }},
    {"FaceIndexZero",
     3,
     {"0002.obj:5: face index 0 (OBJ indices start at 1)"},
     [](CliInput& t) {
       t.replace_line(t.pose(2), 5, "f 0 1 2");
       return t.example_args();
     }},
    {"NegativeFaceIndexBeforeTheFirstVertex",
     3,
     {"0002.obj:5: face index -99 points before the first vertex"},
     [](CliInput& t) {
       t.replace_line(t.pose(2), 5, "f -99 1 2");
       return t.example_args();
     }},
    // A pose with another vertex count than the rest pose.
    {"PoseWithAnotherVertexCount",
     3,
     {"0003.obj: 3 vertices, but the rest pose", "rest.obj has 36"},
     [](CliInput& t) {
       write_text(t.pose(3), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
       return t.example_args();
     }},
    // NaN or infinite coordinates.
    {"NanCoordinate",
     3,
     {"0002.obj:5: non-finite coordinate 'nan'"},
     [](CliInput& t) {
       t.replace_line(t.pose(2), 5, "v nan 0 0");
       return t.example_args();
     }},
    {"InfiniteCoordinate",
     3,
     {"rest.obj:5: non-finite coordinate '-inf'"},
     [](CliInput& t) {
       t.replace_line(t.rest(), 5, "v 0 -inf 0");
       return t.example_args();
     }},
    {"CoordinateBeyondDoubleRange",
     3,
     {"0002.obj:5: number '1e999' out of range in 'v' line"},
     [](CliInput& t) {
       t.replace_line(t.pose(2), 5, "v 1e999 0 0");
       return t.example_args();
     }},
    // H < 1 and H > N (H > 3P + 1 is a warning, below).
    {"ZeroHandles", 2, {"--handles must be at least 1 (got 0)"}, [](CliInput& t) { return t.example_args(0); }},
    {"NegativeHandles", 2, {"--handles must be at least 1 (got -3)"}, [](CliInput& t) { return t.example_args(-3); }},
    {"HandlesNotANumber",
     2,
     {"--handles", "abc"},
     [](CliInput& t) { return "--rest " + q(t.rest()) + " -H abc " + q(t.poses()); }},
    {"MoreHandlesThanVertices",
     2,
     {"--handles 37 is more than the 36 vertices"},
     [](CliInput& t) { return t.example_args(kVertices + 1); }},
};

void PrintTo(const BadInput& c, std::ostream* os) { *os << c.name; }

class CliBadInput : public CliInput, public ::testing::WithParamInterface<BadInput> {};

TEST_P(CliBadInput, FailsWithOneLineNamingTheProblemAndWritesNothing) {
  const BadInput& c = GetParam();
  const std::string args = c.prepare(*this);
  const fs::path out = dir() / "new/rig";  // the parent does not exist either: it must not be left behind
  const RunResult r = run("fit -q -o " + q(out) + " " + args);
  EXPECT_EQ(r.code, c.exit_code) << r.err;
  for (const auto& s : c.says) EXPECT_NE(r.err.find(s), std::string::npos) << "expected '" << s << "' in:\n" << r.err;
  EXPECT_EQ(r.err.rfind("hyperskin: error: ", 0), 0u) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << "not one line:\n" << r.err;
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(dir() / "new")) << "the created parent of --out was left behind";
  const auto extra = unexpected_entries(dir(), {"anim", "stderr.txt", "adir", "file", "empty", "nope.obj"});
  EXPECT_TRUE(extra.empty()) << "left behind: " << extra.front();
}

INSTANTIATE_TEST_SUITE_P(Issue5Item1, CliBadInput, ::testing::ValuesIn(kBadInputs),
                         [](const ::testing::TestParamInfo<BadInput>& info) { return info.param.name; });

// ---- Legal input that deserves a warning: item 1's warnings and item 2's degenerate animations. Exit 0, the warning
// on stderr (with -q too) and in report.json, and a complete rig with finite values of the right shapes.

struct Prepared {
  std::string args;  // the fit's input files ("--rest REST POSES...")
  int vertices = kVertices, poses = kPoses, handles = 2;
  int fitted_handles = 0;  // the handles the rig has, if fewer than asked for (0 = handles)
};

struct WarnedInput {
  std::string name;
  std::vector<std::string> warns;  // substrings of the warnings ("hyperskin: warning: ..." lines); {} = no check
  double max_e_rms;                // the fit must still be this good
  std::function<Prepared(CliInput&)> prepare;
};

/// A rotation about a fixed skew axis, by an angle that grows with p.
Eigen::Matrix3d rotation(int p) {
  return Eigen::AngleAxisd(0.4 * (p + 1), Eigen::Vector3d(1, 2, 0.5).normalized()).matrix();
}

/// Every pose one rotation and translation of the example's rest pose; returns the fit's input files.
std::string rigid_body_animation(CliInput& t) {
  const ObjMesh rest = t.example_rest();
  std::vector<Eigen::MatrixXd> poses;
  for (int p = 0; p < kPoses; ++p)
    poses.push_back((rest.vertices * rotation(p).transpose()).rowwise() + Eigen::RowVector3d(0.3 * p, -0.2, 0.1));
  return t.write_animation("rigid", rest.vertices, rest.faces, poses);
}

const WarnedInput kWarnedInputs[] = {
    // Item 1: poses whose faces differ from the rest pose's (the rest pose's are used: checked in the test below),
    // the rest pose passed again among the poses, and more handles than 3P + 1 (explained, with a suggestion).
    {"PoseFacesDifferFromTheRestPose",
     {"0002.obj: faces differ from the rest pose", "rest.obj's; using the rest pose's faces"},
     5.0,
     [](CliInput& t) {
       ObjMesh pose = hyperskin::io::read_obj(t.pose(2).string());
       std::swap(pose.faces(0, 1), pose.faces(0, 2));
       hyperskin::io::write_obj(t.pose(2).string(), pose.vertices, pose.faces.topRows(pose.faces.rows() - 1));
       return Prepared{t.example_inputs()};
     }},
    {"RestPosePassedAgain",
     {"identical to the rest pose", "(was the rest pose passed again among the poses?)"},
     5.0,
     [](CliInput& t) {
       return Prepared{t.example_inputs() + " " + q(t.rest()), kVertices, kPoses + 1};
     }},
    {"MoreHandlesThanThePosesDetermine",
     {"11 handles are more than the 10 that 3 poses can tell apart (3P + 1", "fitted 10 handles"},
     5.0,
     [](CliInput& t) {
       return Prepared{t.example_inputs(), kVertices, kPoses, 11, 10};
     }},
    // Item 2: degenerate but legal animations.
    {"SinglePose",
     {"only 1 pose"},
     5.0,
     [](CliInput& t) {
       return Prepared{"--rest " + q(t.rest()) + " " + q(t.pose(1)), kVertices, 1};
     }},
    {"StaticAnimation",
     {"no pose differs from the rest pose (a static animation): one handle is enough"},
     1e-6,
     [](CliInput& t) {
       const ObjMesh rest = t.example_rest();
       return Prepared{t.write_animation("static", rest.vertices, rest.faces, {rest.vertices, rest.vertices}),
                       kVertices, 2};
     }},
    {"RigidBodyAnimationWithOneHandle",  // one handle reproduces it exactly: nothing to warn about (checked below)
     {},
     1e-4,
     [](CliInput& t) {
       return Prepared{rigid_body_animation(t), kVertices, kPoses, 1};
     }},
    // With more handles the fit is as exact, and a warning says that one handle would do.
    {"RigidBodyAnimationWithThreeHandles",
     {"every pose is one rigid motion of the rest pose", "one handle is enough"},
     1e-4,
     [](CliInput& t) {
       return Prepared{rigid_body_animation(t), kVertices, kPoses, 3};
     }},
    {"ManyDisconnectedPieces",
     {"the mesh has 4 separate pieces"},
     5.0,
     [](CliInput& t) {  // four copies of the tube side by side, each with its own motion
       const ObjMesh rest = t.example_rest();
       const std::vector<Eigen::MatrixXd> poses = t.example_poses();
       const int n = kVertices, f = static_cast<int>(rest.faces.rows()), k = 4;
       Eigen::MatrixXd all_rest(n * k, 3);
       Eigen::MatrixXi all_faces(f * k, 3);
       std::vector<Eigen::MatrixXd> all_poses(kPoses, Eigen::MatrixXd(n * k, 3));
       for (int c = 0; c < k; ++c) {
         const Eigen::RowVector3d shift(0, 10.0 * c, 0);
         all_rest.middleRows(n * c, n) = rest.vertices.rowwise() + shift;
         all_faces.middleRows(f * c, f) = rest.faces.array() + n * c;
         for (int p = 0; p < kPoses; ++p) all_poses[p].middleRows(n * c, n) = poses[(p + c) % kPoses].rowwise() + shift;
       }
       return Prepared{t.write_animation("pieces", all_rest, all_faces, all_poses), n * k, kPoses, 4};
     }},
    {"IsolatedVertices",
     {"5 vertices belong to no face"},
     5.0,
     [](CliInput& t) {  // five extra vertices that no face uses, each riding along above a vertex of the mesh
       const ObjMesh rest = t.example_rest();
       std::vector<Eigen::MatrixXd> poses = t.example_poses();
       auto add = [](const Eigen::MatrixXd& v) {
         Eigen::MatrixXd out(v.rows() + 5, 3);
         out << v, v.topRows(5).rowwise() + Eigen::RowVector3d(0, 0, 0.3);
         return out;
       };
       for (auto& p : poses) p = add(p);
       return Prepared{t.write_animation("isolated", add(rest.vertices), rest.faces, poses), kVertices + 5};
     }},
    {"DuplicateVertices",
     {"18 vertices duplicate another vertex in every pose (they get the same weights)"},
     5.0,
     [](CliInput& t) {  // the first half of the vertices twice (a seam); every other face uses the copies
       const ObjMesh rest = t.example_rest();
       std::vector<Eigen::MatrixXd> poses = t.example_poses();
       const int n = kVertices, extra = n / 2;
       auto add = [&](const Eigen::MatrixXd& v) {
         Eigen::MatrixXd out(n + extra, 3);
         out << v, v.topRows(extra);
         return out;
       };
       Eigen::MatrixXi faces = rest.faces;
       for (int face = 0; face < faces.rows(); face += 2)
         for (int c = 0; c < 3; ++c)
           if (faces(face, c) < extra) faces(face, c) += n;
       for (auto& p : poses) p = add(p);
       return Prepared{t.write_animation("duplicates", add(rest.vertices), faces, poses), n + extra};
     }},
    {"PlanarMesh",
     {"the rest pose is planar"},
     50.0,
     [](CliInput& t) {
       ObjMesh rest = t.example_rest();
       std::vector<Eigen::MatrixXd> poses = t.example_poses();
       rest.vertices.col(2).setZero();
       for (auto& p : poses) p.col(2).setZero();
       return Prepared{t.write_animation("planar", rest.vertices, rest.faces, poses)};
     }},
    {"LineLikeMesh",
     {"the rest pose is line-like (all vertices on one line)"},
     50.0,
     [](CliInput& t) {
       ObjMesh rest = t.example_rest();
       std::vector<Eigen::MatrixXd> poses = t.example_poses();
       rest.vertices.rightCols(2).setZero();
       for (auto& p : poses) p.rightCols(2).setZero();
       return Prepared{t.write_animation("line", rest.vertices, rest.faces, poses)};
     }},
    {"PointCloudWithoutFaces",
     {"no faces (a point cloud)"},
     5.0,
     [](CliInput& t) {
       return Prepared{t.write_animation("cloud", t.example_rest().vertices, Eigen::MatrixXi(0, 3), t.example_poses())};
     }},
    {"VeryManyHandlesForASmallMesh",
     {"12 handles are more than the 10", "fitted 10 handles"},
     1.0,
     [](CliInput& t) {  // H = N = 12
       EXPECT_EQ(t.run("example -q " + q(t.dir() / "small") + " --bones 2 --poses 3 --rings 3 --segments 4").code, 0);
       return Prepared{"--rest " + q(t.dir() / "small/rest.obj") + " " + q(t.dir() / "small/poses"), 12, kPoses, 12,
                       10};
     }},
};

void PrintTo(const WarnedInput& c, std::ostream* os) { *os << c.name; }

class CliWarnedInput : public CliInput, public ::testing::WithParamInterface<WarnedInput> {};

TEST_P(CliWarnedInput, WritesARigAndWarns) {
  const WarnedInput& c = GetParam();
  const Prepared in = c.prepare(*this);
  const fs::path out = dir() / "rig";
  const RunResult r = run("fit -q --write-poses -H " + std::to_string(in.handles) + " -o " + q(out) + " " + in.args);
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string report = read_text(out / "report.json");
  for (const auto& s : c.warns) {
    EXPECT_NE(r.err.find(s), std::string::npos) << "expected '" << s << "' in:\n" << r.err;
    EXPECT_NE(report.find(s), std::string::npos) << "expected '" << s << "' in report.json";
  }
  // With -q, stderr holds nothing but the warnings.
  std::istringstream lines(r.err);
  for (std::string line; std::getline(lines, line);) EXPECT_EQ(line.rfind("hyperskin: warning: ", 0), 0u) << line;
  if (c.name == "RigidBodyAnimationWithOneHandle") {
    EXPECT_EQ(r.err, "");
  }

  const auto w = hyperskin::io::read_npy((out / "weights.npy").string());
  const auto tr = hyperskin::io::read_npy((out / "transforms.npy").string());
  const int H = in.fitted_handles > 0 ? in.fitted_handles : in.handles;
  EXPECT_EQ(w.shape, (std::vector<std::int64_t>{in.vertices, H}));
  EXPECT_EQ(tr.shape, (std::vector<std::int64_t>{in.poses, H, 3, 4}));
  EXPECT_TRUE(std::all_of(w.data.begin(), w.data.end(), [](double x) { return std::isfinite(x); }));
  EXPECT_TRUE(std::all_of(tr.data.begin(), tr.data.end(), [](double x) { return std::isfinite(x); }));
  for (size_t i = 0; i + H <= w.data.size(); i += H) {
    double sum = 0;
    for (int j = 0; j < H; ++j) sum += w.data[i + j];
    ASSERT_NEAR(sum, 1.0, 1e-6) << "weights of vertex " << i / H;
  }
  EXPECT_TRUE(fs::exists(out / "skin.txt"));
  EXPECT_LE(reported_e_rms(out), c.max_e_rms);
  if (c.name == "PoseFacesDifferFromTheRestPose") {  // the rig's poses have the rest pose's faces
    EXPECT_EQ(hyperskin::io::read_obj((out / "poses/0002.obj").string()).faces, example_rest().faces);
  }
}

INSTANTIATE_TEST_SUITE_P(Issue5, CliWarnedInput, ::testing::ValuesIn(kWarnedInputs),
                         [](const ::testing::TestParamInfo<WarnedInput>& info) { return info.param.name; });

// ---- Item 1: coordinates far from 1 in size. The fit normalises internally and reports in the input's units: the
// same E_RMS and weights as for the animation in its own units, and the bounding-box diagonal in the input's units.

TEST_F(CliInput, HugeAndTinyCoordinatesFitAsInTheirOwnUnits) {
  ASSERT_EQ(run("fit -q -o " + q(dir() / "unit") + " " + example_args()).code, 0);
  const double e_rms = reported_e_rms(dir() / "unit");
  const double diagonal = json_number(read_text(dir() / "unit/report.json"), "\"metrics\"", "rest_diagonal");
  const auto weights = hyperskin::io::read_npy((dir() / "unit/weights.npy").string());
  ASSERT_GT(e_rms, 0.0);  // the example has noise: a real error to compare

  for (const double scale : {1e-300, 1e-100, 1e-9, 1e9, 1e100, 1e300}) {
    SCOPED_TRACE(scale);
    // x·scale, moved by about 900 diagonals, written with all 17 digits.
    auto scaled = [&](const fs::path& from, const fs::path& to) {
      const ObjMesh m = hyperskin::io::read_obj(from.string());
      std::string text;
      char line[128];
      for (int i = 0; i < m.vertices.rows(); ++i) {
        std::snprintf(line, sizeof line, "v %.17g %.17g %.17g\n", m.vertices(i, 0) * scale + 3000 * scale,
                      m.vertices(i, 1) * scale - 2000 * scale, m.vertices(i, 2) * scale + 1000 * scale);
        text += line;
      }
      for (int f = 0; f < m.faces.rows(); ++f)
        text += "f " + std::to_string(m.faces(f, 0) + 1) + " " + std::to_string(m.faces(f, 1) + 1) + " " +
                std::to_string(m.faces(f, 2) + 1) + "\n";
      write_text(to, text);
    };
    const fs::path d = dir() / "scaled";
    fs::remove_all(d);
    scaled(rest(), d / "rest.obj");
    for (int p = 1; p <= kPoses; ++p) scaled(pose(p), d / "poses" / pose(p).filename());
    const RunResult r = run("fit -q -H 2 -o " + q(d / "rig") + " --rest " + q(d / "rest.obj") + " " + q(d / "poses"));
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(r.err, "");  // nothing to warn about
    EXPECT_NEAR(reported_e_rms(d / "rig"), e_rms, 1e-6 * e_rms);
    EXPECT_NEAR(json_number(read_text(d / "rig/report.json"), "\"metrics\"", "rest_diagonal"), diagonal * scale,
                1e-9 * diagonal * scale);
    const auto w = hyperskin::io::read_npy((d / "rig/weights.npy").string());
    ASSERT_EQ(w.shape, weights.shape);
    for (size_t i = 0; i < w.data.size(); ++i) ASSERT_NEAR(w.data[i], weights.data[i], 1e-6) << i;
  }
}

// --out with a trailing slash (as shells complete it) names the directory itself. It used to put the staging directory
// inside the target and fail after the fit with "cannot replace it (Invalid argument)".
TEST_F(CliInput, OutputWithATrailingSlashIsTheDirectory) {
  const RunResult r = run("fit -q -o " + q(dir() / "new/rig/") + " " + example_args());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(dir() / "new/rig/weights.npy"));
  EXPECT_TRUE(unexpected_entries(dir() / "new", {"rig"}).empty());
  EXPECT_TRUE(
      unexpected_entries(dir() / "new/rig", {"weights.npy", "transforms.npy", "skin.txt", "report.json"}).empty());
}

}  // namespace
