#include <gtest/gtest.h>
#include <hyperskin/io/dmat.h>
#include <hyperskin/types.h>

#include <filesystem>
#include <string>
#include <vector>

#include "test_util.h"

namespace {

namespace fs = std::filesystem;
using hyperskin::ErrorCode;
using namespace hyperskin::io;
using namespace hyperskin::test;

TEST(ReadDmat, ColumnMajor) {
  TempDir dir;
  const std::string path = dir.file("m.dmat");
  write_file(path, "2 3\r\n1\r\n2\r\n3\r\n4 5\t6\r\n");  // 2 columns, 3 rows
  const Eigen::MatrixXd m = read_dmat(path);
  ASSERT_EQ(m.rows(), 3);
  ASSERT_EQ(m.cols(), 2);
  Eigen::MatrixXd expected(3, 2);
  expected << 1, 4, 2, 5, 3, 6;
  EXPECT_EQ(m, expected);

  write_file(path, "0 0\n");
  EXPECT_EQ(read_dmat(path).size(), 0);
  write_file(path, "5 0\n");  // 5 columns, no rows
  EXPECT_EQ(read_dmat(path).cols(), 5);
}

TEST(ReadDmat, Errors) {
  TempDir dir;
  const std::string path = dir.file("bad.dmat");
  const auto check = [&](const std::string& content, const std::string& needle) {
    SCOPED_TRACE(content);
    write_file(path, content);
    expect_error([&] { read_dmat(path); }, ErrorCode::InvalidInput, {path, needle});
  };
  check("", "bad DMAT header");
  check("2\n1 2\n", "bad DMAT header");
  check("2 x\n1 2\n", "bad DMAT header");
  check("2 -1\n", "bad DMAT header");
  check("2 2 2\n1 2 3 4\n", "bad DMAT header");
  check("2 2\n1 2 3\n", "expected 4 numbers");
  check("2 2\n1 2 3 4 5\n", "found 5");
  check("2 2\n1 2\n3 oops\n", ":3: malformed number 'oops'");
  check("2 2\n1 2\n3 nan\n", ":3: malformed number 'nan'");
  check("2000000000 2000000000\n1 2 3\n", "too short");
  // Found by fuzz/fuzz_dmat: an empty matrix with a huge dimension was accepted, and looping over it hung.
  check("6666000814262610157 0\n", "bad DMAT header");
  check("0 2147483648\n", "bad DMAT header");
  check(std::string("2 2\n1 2 \0\x7f 4\n", 13), ":2: malformed number");
  expect_error([&] { read_dmat(dir.file("missing.dmat")); }, ErrorCode::Io, {dir.file("missing.dmat")});
}

TEST(ReadTmat, TransposedBlocks) {
  TempDir dir;
  const std::string path = dir.file("t.Tmat");
  // Handle 0: identity with translation (7, 8, 9). Handle 1: B(c, k) = 10c + k.
  write_file(path,
             "1 0 0\n0 1 0\n0 0 1\n7 8 9\n"
             " 0  1  2\n10 11 12\n20 21 22\n30 31 32\n");
  const auto transforms = read_tmat(path);
  ASSERT_EQ(transforms.size(), 2u);
  Eigen::Matrix<double, 3, 4> first;
  first << 1, 0, 0, 7, 0, 1, 0, 8, 0, 0, 1, 9;
  EXPECT_EQ(transforms[0], first);
  for (int k = 0; k < 3; ++k)
    for (int c = 0; c < 4; ++c) EXPECT_EQ(transforms[1](k, c), 10 * c + k);
}

TEST(ReadTmat, Errors) {
  TempDir dir;
  const std::string path = dir.file("bad.Tmat");
  write_file(path, "1 0 0\n0 1 0\n0 0 1\n");
  expect_error([&] { read_tmat(path); }, ErrorCode::InvalidInput, {path, "not a multiple of 12"});
  write_file(path, "");
  expect_error([&] { read_tmat(path); }, ErrorCode::InvalidInput, {path, "no transforms"});
  write_file(path, "1 0 0\n0 1 0\n0 0 1\n0 0 zero\n");
  expect_error([&] { read_tmat(path); }, ErrorCode::InvalidInput, {path + ":4:", "'zero'"});
  expect_error([&] { read_tmat(dir.file("missing.Tmat")); }, ErrorCode::Io, {dir.file("missing.Tmat")});
}

TEST(TruthData, CylinderWeightsAndTransforms) {
  const fs::path truth = fs::path(HYPERSKIN_DATA_DIR) / "cylinder" / "truth";
  if (!fs::exists(truth / "weights.dmat")) GTEST_SKIP() << "no dataset at " << truth;
  const Eigen::MatrixXd weights = read_dmat((truth / "weights.dmat").string());
  ASSERT_EQ(weights.rows(), 420);
  ASSERT_EQ(weights.cols(), 4);
  EXPECT_GE(weights.minCoeff(), 0.0);
  EXPECT_LT((weights.rowwise().sum().array() - 1.0).abs().maxCoeff(), 1e-6);

  const auto transforms = read_tmat((truth / "cylinder-1.Tmat").string());
  ASSERT_EQ(transforms.size(), 4u);
  EXPECT_TRUE(transforms[0].isApprox(Eigen::Matrix<double, 3, 4>::Identity()));
}

}  // namespace
