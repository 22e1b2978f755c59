#pragma once
/// @file test_util.h
/// Fixtures shared by the I/O tests: a self-removing temporary directory, whole-file reads and writes, and a check
/// that a call throws a hyperskin::Error with a given code and message.

#include <gtest/gtest.h>
#include <hyperskin/types.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <system_error>
#include <vector>

namespace hyperskin::test {

/// A fresh directory under the system temp directory, removed with everything in it at the end of the test.
class TempDir {
 public:
  explicit TempDir(const std::string& prefix = "hyperskin_test") {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() / (prefix + "_" + std::to_string(rd()) + std::to_string(rd()));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  /// The path of name inside the directory (nothing is created).
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

/// Writes content to path as is (binary mode), replacing the file.
inline void write_file(const std::string& path, const std::string& content) {
  std::ofstream out(path, std::ios::binary);
  out << content;
}

/// The whole file as bytes (binary mode); empty if it cannot be read.
inline std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// How much the weights vary over the mesh: Σ over the faces' edges of |W(a,:) − W(b,:)|² (an edge shared by two
/// faces counts twice). For the smoothness tests.
inline double weight_roughness(const Eigen::MatrixXd& weights, const Eigen::MatrixXi& faces) {
  double sum = 0;
  for (Eigen::Index f = 0; f < faces.rows(); ++f)
    for (int c = 0; c < 3; ++c) sum += (weights.row(faces(f, c)) - weights.row(faces(f, (c + 1) % 3))).squaredNorm();
  return sum;
}

/// Runs f, expecting an Error with the given code whose one-line message contains every needle.
template <class F>
void expect_error(F&& f, ErrorCode code, const std::vector<std::string>& needles) {
  try {
    f();
    ADD_FAILURE() << "no exception thrown";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_EQ(e.code(), code) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    for (const std::string& needle : needles) EXPECT_NE(what.find(needle), std::string::npos) << what;
  }
}

}  // namespace hyperskin::test
