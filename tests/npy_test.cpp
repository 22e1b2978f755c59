#include <gtest/gtest.h>
#include <hyperskin/io/npy.h>
#include <hyperskin/types.h>

#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "test_util.h"

namespace {

using hyperskin::Error;
using hyperskin::ErrorCode;
using namespace hyperskin::io;
using namespace hyperskin::test;

/// A version 1.0 .npy file with the given header dict (padded like numpy) and raw data bytes.
std::string npy_bytes(std::string dict, const std::string& data) {
  const std::size_t unpadded = 10 + dict.size() + 1;
  dict.append((64 - unpadded % 64) % 64, ' ');
  dict += '\n';
  std::string bytes = "\x93NUMPY";
  bytes += '\x01';
  bytes += '\x00';
  bytes += static_cast<char>(dict.size() & 0xff);
  bytes += static_cast<char>(dict.size() >> 8);
  return bytes + dict + data;
}

template <class T>
std::string raw(const std::vector<T>& values) {
  return std::string(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(T));
}

TEST(Npy, HeaderLayout) {
  TempDir dir;
  const std::string path = dir.file("a.npy");
  const std::vector<double> data = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11};
  write_npy(path, {3, 4}, data.data());
  const std::string bytes = read_file(path);
  ASSERT_GE(bytes.size(), 10u);
  EXPECT_EQ(bytes.substr(0, 8), std::string("\x93NUMPY\x01\x00", 8));
  const std::size_t header_length = static_cast<unsigned char>(bytes[8]) | static_cast<unsigned char>(bytes[9]) << 8;
  EXPECT_EQ((10 + header_length) % 64, 0u);
  const std::string header = bytes.substr(10, header_length);
  EXPECT_EQ(header.rfind("{'descr': '<f8', 'fortran_order': False, 'shape': (3, 4), }", 0), 0u) << header;
  EXPECT_EQ(header.back(), '\n');
  EXPECT_EQ(bytes.size(), 10 + header_length + 12 * sizeof(double));
  EXPECT_EQ(bytes.substr(10 + header_length), raw(data));
}

TEST(Npy, RoundTripShapes) {
  TempDir dir;
  const std::string path = dir.file("a.npy");
  std::mt19937 rng(3);
  std::normal_distribution<double> normal;
  const std::vector<std::vector<std::int64_t>> shapes = {{3, 4}, {5}, {}, {2, 3, 3, 4}, {0, 3}, {1, 1, 1}, {7, 1}};
  for (const auto& shape : shapes) {
    std::size_t count = 1;
    for (auto d : shape) count *= d;
    std::vector<double> data(count);
    for (double& x : data) x = normal(rng);
    write_npy(path, shape, data.data());
    const NpyArray array = read_npy(path);
    EXPECT_EQ(array.shape, shape);
    EXPECT_EQ(array.data, data);
  }
}

TEST(Npy, ShapeText) {
  TempDir dir;
  const std::string path = dir.file("a.npy");
  const double x[5] = {1, 2, 3, 4, 5};
  write_npy(path, {5}, x);
  EXPECT_NE(read_file(path).find("'shape': (5,), }"), std::string::npos);
  write_npy(path, {}, x);
  EXPECT_NE(read_file(path).find("'shape': (), }"), std::string::npos);
}

TEST(Npy, ReadsFloat32AndFortranOrder) {
  TempDir dir;
  const std::string path = dir.file("a.npy");
  write_file(path, npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2), }",
                             raw(std::vector<float>{1.5f, -2, 3, 0.25f})));
  NpyArray array = read_npy(path);
  EXPECT_EQ(array.shape, (std::vector<std::int64_t>{2, 2}));
  EXPECT_EQ(array.data, (std::vector<double>{1.5, -2, 3, 0.25}));

  // A 2 by 3 by 2 array A(a, b, c) = 100a + 10b + c stored in Fortran order (first index fastest).
  std::vector<double> fortran;
  for (int c = 0; c < 2; ++c)
    for (int b = 0; b < 3; ++b)
      for (int a = 0; a < 2; ++a) fortran.push_back(100 * a + 10 * b + c);
  write_file(path, npy_bytes("{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3, 2), }", raw(fortran)));
  array = read_npy(path);
  std::vector<double> c_order;
  for (int a = 0; a < 2; ++a)
    for (int b = 0; b < 3; ++b)
      for (int c = 0; c < 2; ++c) c_order.push_back(100 * a + 10 * b + c);
  EXPECT_EQ(array.data, c_order);

  // Tolerated variants: key order, double quotes, Python 2 longs, no trailing comma.
  write_file(path, npy_bytes("{\"shape\": (2L, 1L), \"fortran_order\": False, \"descr\": \"<f8\"}",
                             raw(std::vector<double>{7, 8})));
  array = read_npy(path);
  EXPECT_EQ(array.shape, (std::vector<std::int64_t>{2, 1}));
  EXPECT_EQ(array.data, (std::vector<double>{7, 8}));
}

TEST(Npy, IntegerArraysAreReadAsDoubles) {
  // numpy's default integer type (int64) for faces, and the smaller ones; signed values sign-extended.
  TempDir dir;
  const std::string path = dir.file("faces.npy");
  std::string data;
  for (std::int64_t v : {0LL, 1LL, 2LL, -3LL, 4000000000LL, 5LL}) data.append(reinterpret_cast<const char*>(&v), 8);
  write_file(path, npy_bytes("{'descr': '<i8', 'fortran_order': False, 'shape': (2, 3), }", data));
  EXPECT_EQ(read_npy(path).data, (std::vector<double>{0, 1, 2, -3, 4000000000.0, 5}));
  std::string small;
  for (std::int16_t v : {7, -2}) small.append(reinterpret_cast<const char*>(&v), 2);
  write_file(path, npy_bytes("{'descr': '<i2', 'fortran_order': False, 'shape': (2,), }", small));
  EXPECT_EQ(read_npy(path).data, (std::vector<double>{7, -2}));
  write_file(path, npy_bytes("{'descr': '|u1', 'fortran_order': False, 'shape': (2,), }", std::string("\xff\x01")));
  EXPECT_EQ(read_npy(path).data, (std::vector<double>{255, 1}));
}

TEST(Npy, Errors) {
  TempDir dir;
  const std::string path = dir.file("bad.npy");
  const std::string good_dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }";
  const std::string six = raw(std::vector<double>(6, 1.0));
  const auto check = [&](const std::string& bytes, const std::string& needle) {
    SCOPED_TRACE(needle);
    write_file(path, bytes);
    expect_error([&] { read_npy(path); }, ErrorCode::InvalidInput, {path, needle});
  };
  check("", "bad magic");
  check("PK\x03\x04 this is a zip file", "bad magic");
  check(npy_bytes(good_dict, six).substr(0, 40), "truncated");
  check(npy_bytes(good_dict, six.substr(0, 47)), "shorter than its header says");
  check(npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (4000000000, 4000000000, 4000000000), }", six),
        "shorter than its header says");
  check(npy_bytes("{'descr': '<c16', 'fortran_order': False, 'shape': (2, 3), }", six), "unsupported dtype '<c16'");
  check(npy_bytes("{'descr': '>f8', 'fortran_order': False, 'shape': (2, 3), }", six), "unsupported dtype");
  check(npy_bytes("{'descr': '<f8', 'fortran_order': Maybe, 'shape': (2, 3), }", six), "malformed .npy header");
  check(npy_bytes("{'descr': '<f8', 'shape': (2, 3), }", six), "malformed .npy header");
  check(npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (2, -3), }", six), "malformed .npy header");
  check(npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3)", six), "malformed .npy header");
  check(npy_bytes("garbage", six), "malformed .npy header");
  std::string bad_version = npy_bytes(good_dict, six);
  bad_version[6] = 9;
  check(bad_version, "version");
  expect_error([&] { read_npy(dir.file("missing.npy")); }, ErrorCode::Io, {dir.file("missing.npy")});
  const double x = 1;
  expect_error([&] { write_npy(dir.file("no/such/dir/a.npy"), {1}, &x); }, ErrorCode::Io, {"no/such/dir/a.npy"});
}

TEST(Npy, RandomGarbageNeverCrashes) {
  TempDir dir;
  const std::string path = dir.file("garbage.npy");
  const std::string valid =
      npy_bytes("{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3), }", raw(std::vector<double>(6, 1.0)));
  std::mt19937 rng(11);
  for (int trial = 0; trial < 500; ++trial) {
    std::string bytes = valid.substr(0, rng() % (valid.size() + 1));
    for (int flips = rng() % 4; flips > 0 && !bytes.empty(); --flips) bytes[rng() % bytes.size()] = rng() % 256;
    write_file(path, bytes);
    try {
      const NpyArray array = read_npy(path);
      std::size_t count = 1;
      for (auto d : array.shape) count *= d;
      EXPECT_EQ(array.data.size(), count);
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::InvalidInput) << e.what();
    }
  }
}

}  // namespace
