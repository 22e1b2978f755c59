#include <gtest/gtest.h>
#include <hyperskin/io/skin_txt.h>

#include <limits>
#include <random>
#include <string>
#include <vector>

#include "test_util.h"

namespace {

using hyperskin::Error;
using hyperskin::ErrorCode;
using hyperskin::Rig;
using namespace hyperskin::io;
using namespace hyperskin::test;

/// A random rig: N vertices, H handles, P poses, each vertex with weights on up to 3 handles summing to 1.
Rig random_rig(int num_vertices, int num_handles, int num_poses, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Rig rig;
  rig.weights = Eigen::MatrixXd::Zero(num_vertices, num_handles);
  for (int i = 0; i < num_vertices; ++i) {
    for (int k = 0; k < 3; ++k) rig.weights(i, rng() % num_handles) += uniform(rng);
    rig.weights.row(i) /= rig.weights.row(i).sum();
  }
  rig.transforms.resize(12 * num_poses, num_handles);
  for (Eigen::Index e = 0; e < rig.transforms.size(); ++e) rig.transforms.data()[e] = uniform(rng) * 4 - 2;
  return rig;
}

TEST(SkinTxt, RoundTripIsExact) {
  TempDir dir;
  const std::string path = dir.file("skin.txt");
  const Rig rig = random_rig(30, 5, 4, 1);
  write_skin_txt(path, rig, {"made by a test", "second line"});
  const Rig back = read_skin_txt(path);
  EXPECT_EQ(back.weights, rig.weights);
  EXPECT_EQ(back.transforms, rig.transforms);
  EXPECT_EQ(back.transform(3, 4), rig.transform(3, 4));
}

TEST(SkinTxt, WrittenLayout) {
  TempDir dir;
  const std::string path = dir.file("skin.txt");
  Rig rig;
  rig.weights.resize(2, 2);
  rig.weights << 1, 0, 0.25, 0.75;
  rig.transforms = Eigen::MatrixXd::Zero(12, 2);  // P = 1
  for (int e = 0; e < 12; ++e) rig.transforms(e, 1) = e + 0.5;
  write_skin_txt(path, rig, {"hello"});
  const std::string text = read_file(path);
  EXPECT_EQ(text.rfind("#", 0), 0u);
  EXPECT_NE(text.find("\n# hello\n"), std::string::npos) << text;
  EXPECT_NE(text.find("*BONEANIMATION, BONEINDEX=0, NFRAMES=1\n0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 1\n"), std::string::npos)
      << text;
  EXPECT_NE(text.find("*BONEANIMATION, BONEINDEX=1, NFRAMES=1\n"
                      "0 0.5 1.5 2.5 3.5 4.5 5.5 6.5 7.5 8.5 9.5 10.5 11.5 0 0 0 1\n"),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("*VERTEXWEIGHTS, NVERTICES=2  #(vtx0Based bone0 w0 bone1 w1 ... )\n0  0 1\n1  0 0.25 1 0.75\n"),
            std::string::npos)
      << text;
}

TEST(SkinTxt, DropBelowOmitsSmallWeights) {
  TempDir dir;
  const std::string path = dir.file("skin.txt");
  Rig rig;
  rig.weights.resize(3, 3);
  rig.weights << 0.5, 0.4999, 1e-4, 1, 0, 0, 0.001, 0.001, 0.998;
  rig.transforms = Eigen::MatrixXd::Ones(24, 3);
  write_skin_txt(path, rig, {}, 0.01);
  const Rig back = read_skin_txt(path);
  Eigen::MatrixXd expected(3, 3);
  expected << 0.5, 0.4999, 0, 1, 0, 0, 0, 0, 0.998;
  EXPECT_EQ(back.weights, expected);
  EXPECT_EQ(back.num_poses(), 2);
}

TEST(SkinTxt, ReadsAuthorsStyle) {
  TempDir dir;
  const std::string path = dir.file("skin.txt");
  // The layout of SSDR and the hyperskinning authors' writer: an *OBJFILENAME section, separator lines after each
  // block, zero weights listed, single spaces or tabs, CRLF line ends.
  write_file(path,
             "#####################################################\r\n"
             "# (C) someone\r\n"
             "#\r\n"
             "*OBJFILENAME\r\n"
             "rest.obj\r\n"
             "*BONEANIMATION, BONEINDEX=1, NFRAMES=2\r\n"
             "0 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\r\n"
             "1\t1 0 0 5   0 1 0 6 0 0 1 7\r\n"  // 13 numbers: no homogeneous row
             "#####################################################\r\n"
             "*BONEANIMATION,BONEINDEX = 0,NFRAMES=2\r\n"
             "0 2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1\r\n"
             "\r\n"
             "1 2 0 0 1.5e-1 0 2 0 0 0 0 2 0 0 0 0 1\r\n"
             "*VERTEXWEIGHTS, NVERTICES=3 #(vtx0Based bone0 w0 bone1 w1 ... )\r\n"
             "0 0 0.3 1 0.7\r\n"
             "2 0 0.0 1 1.0\r\n"
             "1\t 1 1\r\n"
             "#####################################################\r\n");
  const Rig rig = read_skin_txt(path);
  ASSERT_EQ(rig.num_handles(), 2);
  ASSERT_EQ(rig.num_poses(), 2);
  ASSERT_EQ(rig.num_vertices(), 3);
  Eigen::MatrixXd weights(3, 2);
  weights << 0.3, 0.7, 0, 1, 0, 1;
  EXPECT_EQ(rig.weights, weights);
  Eigen::Matrix<double, 3, 4> t;
  t << 1, 0, 0, 5, 0, 1, 0, 6, 0, 0, 1, 7;
  EXPECT_EQ(rig.transform(1, 1), t);
  EXPECT_EQ(rig.transform(1, 0)(0, 3), 0.15);
  EXPECT_EQ(rig.transform(0, 0)(2, 2), 2.0);
  EXPECT_EQ(rig.transforms(12 * 1 + 4 * 0 + 3, 1), 5.0);  // entry 12p + 4k + c
}

TEST(SkinTxt, Errors) {
  TempDir dir;
  const std::string path = dir.file("bad.txt");
  const std::string bone0 = "*BONEANIMATION, BONEINDEX=0, NFRAMES=1\n0 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n";
  const std::string bone1 = "*BONEANIMATION, BONEINDEX=1, NFRAMES=1\n0 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n";
  const std::string weights = "*VERTEXWEIGHTS, NVERTICES=2\n0  0 1\n1  1 1\n";
  const auto check = [&](const std::string& content, const std::string& needle) {
    SCOPED_TRACE(content);
    write_file(path, content);
    expect_error([&] { read_skin_txt(path); }, ErrorCode::InvalidInput, {path, needle});
  };
  write_file(path, bone0 + bone1 + weights);
  EXPECT_EQ(read_skin_txt(path).num_handles(), 2);  // the pieces are valid together

  check("", "no *BONEANIMATION");
  check("# nothing but comments\n", "no *BONEANIMATION");
  check(bone0 + bone1, "no *VERTEXWEIGHTS");
  check("0 1 2\n" + bone0, ":1: data before the first section");
  check("*BONEANIMATION, BONEINDEX=0, NFRAMES=1\n0 1 0 0 0 0 1 0 oops 0 0 1 0 0 0 0 1\n" + bone1 + weights,
        ":2: malformed number 'oops'");
  check("*BONEANIMATION, BONEINDEX=0, NFRAMES=1\n0 1 0 0 0 0 1 0 0 0 0 1 0 0 0\n" + bone1 + weights,
        ":2: frame line has 15 numbers");
  check("*BONEANIMATION, BONEINDEX=0, NFRAMES=2\n0 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n" + bone1 + weights,
        ":3: *BONEANIMATION BONEINDEX=0 (line 1) has 1 frame lines, NFRAMES says 2");
  check("*BONEANIMATION, BONEINDEX=0, NFRAMES=3\n0 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n", "NFRAMES says 3");
  check("*BONEANIMATION, BONEINDEX=0, NFRAMES=0\n0 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n", ":2: more frame lines");
  check("*BONEANIMATION, BONEINDEX=0\n", ":1: missing NFRAMES=");
  check("*BONEANIMATION, BONEINDEX=x, NFRAMES=1\n", ":1: malformed BONEINDEX");
  check("*BONEANIMATION, BONEINDEX=99999999999999, NFRAMES=1\n", ":1: malformed BONEINDEX");
  check(bone0 + bone0 + weights, ":3: duplicate BONEINDEX=0");
  check(bone1 + weights, "no *BONEANIMATION block for BONEINDEX=0");
  check(bone0 + "*BONEANIMATION, BONEINDEX=1, NFRAMES=0\n" + weights, ":3: NFRAMES=0 differs");
  check(bone0 + bone1 + "*BONEVIEW\n", ":5: unknown section '*BONEVIEW'");
  check(bone0 + bone1 + weights + weights, ":8: second *VERTEXWEIGHTS");
  check(bone0 + bone1 + "*VERTEXWEIGHTS, NVERTICES=2\n0  0 1\n2  1 1\n", ":7: vertex index 2 out of range");
  check(bone0 + bone1 + "*VERTEXWEIGHTS, NVERTICES=2\n0  0 1\n0  1 1\n", ":7: second weight line for vertex 0");
  check(bone0 + bone1 + "*VERTEXWEIGHTS, NVERTICES=3\n0  0 1\n1  1 1\n", ":5: NVERTICES=3 but 2 vertex lines");
  check(bone0 + bone1 + "*VERTEXWEIGHTS, NVERTICES=2000000000\n0  0 1\n", "NVERTICES=2000000000 but 1 vertex lines");
  check(bone0 + bone1 + "*VERTEXWEIGHTS, NVERTICES=2\n0  0 1\n1  2 1\n", ":7: bone index 2 out of range");
  check(bone0 + bone1 + "*VERTEXWEIGHTS, NVERTICES=2\n0  0 1 1\n1  1 1\n", ":6: weight line has a bone index");
  check(bone0 + bone1 + "*VERTEXWEIGHTS, NVERTICES=2\n0  0 inf\n1  1 1\n", ":6: malformed number 'inf'");
  check(bone0 + bone1 + "*VERTEXWEIGHTS, NVERTICES=2\n-1  0 1\n1  1 1\n", ":6: malformed vertex index '-1'");
  check(std::string("\x7f") + "ELF" + std::string(3, '\0'), "binary data");
  expect_error([&] { read_skin_txt(dir.file("missing.txt")); }, ErrorCode::Io, {dir.file("missing.txt")});
}

TEST(SkinTxt, WriterErrors) {
  TempDir dir;
  const Rig rig = random_rig(4, 2, 1, 5);
  const std::string unwritable = dir.file("no/such/dir/skin.txt");
  expect_error([&] { write_skin_txt(unwritable, rig); }, ErrorCode::Io, {unwritable});
  Rig bad = rig;
  bad.transforms.conservativeResize(11, Eigen::NoChange);
  expect_error([&] { write_skin_txt(dir.file("a.txt"), bad); }, ErrorCode::InvalidArgument, {"12P by 2"});
  bad = rig;
  bad.weights(0, 0) = std::numeric_limits<double>::quiet_NaN();
  expect_error([&] { write_skin_txt(dir.file("a.txt"), bad); }, ErrorCode::InvalidArgument, {"non-finite"});
}

TEST(SkinTxt, RandomGarbageNeverCrashes) {
  TempDir dir;
  const std::string path = dir.file("skin.txt");
  write_skin_txt(path, random_rig(5, 3, 2, 9), {"x"});
  const std::string valid = read_file(path);
  std::mt19937 rng(13);
  const std::string alphabet = "*#=, \n0123456789.-eBONEANIMATIONVERTEXWEIGHTS";
  for (int trial = 0; trial < 500; ++trial) {
    std::string text = valid.substr(0, rng() % (valid.size() + 1));
    for (int edits = rng() % 4; edits > 0 && !text.empty(); --edits)
      text[rng() % text.size()] = alphabet[rng() % alphabet.size()];
    write_file(path, text);
    try {
      const Rig rig = read_skin_txt(path);
      EXPECT_EQ(rig.transforms.cols(), rig.weights.cols());
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::InvalidInput) << e.what();
    }
  }
}

}  // namespace
