// io/hsk.h: the .hsk file's round trip, its sizes, its stability, and its errors on corrupt, truncated and foreign
// files.
#include <gtest/gtest.h>
#include <hyperskin/io/hsk.h>
#include <hyperskin/skinning.h>
#include <hyperskin/synthetic.h>
#include <zlib.h>

#include <cstring>

#include "test_util.h"

#ifndef HYPERSKIN_SOURCE_DIR
#define HYPERSKIN_SOURCE_DIR ""
#endif

namespace hyperskin {
namespace {

io::HskFile tube_file(int weight_bits = 10, int transform_bits = 14) {
  SyntheticOptions o;
  o.handles = 4;
  o.poses = 5;
  o.rings = 10;
  o.segments = 6;
  const SyntheticAnimation s = make_synthetic_animation(o);
  io::HskFile f;
  f.weights = quantize_weights(s.truth.weights, weight_bits, s.animation.rest, s.truth.transforms);
  f.transforms = quantize_transforms(s.truth.transforms, transform_bits);
  f.pose_names = s.animation.pose_names;
  f.e_rms = 0.125f;
  f.kg_error = 0.0625f;
  return f;
}

/// The bytes with the checksum made right again (to reach the checks behind it).
std::string with_checksum(std::string bytes) {
  const uint32_t crc = static_cast<uint32_t>(crc32(0L, reinterpret_cast<const Bytef*>(bytes.data()),
                                                   static_cast<uInt>(bytes.size() - 4)));
  for (int k = 0; k < 4; ++k) bytes[bytes.size() - 4 + k] = static_cast<char>((crc >> (8 * k)) & 0xff);
  return bytes;
}

TEST(Hsk, RoundTripIsExact) {
  for (const auto& [bw, bt] : {std::pair{4, 8}, std::pair{10, 14}, std::pair{20, 24}}) {
    const io::HskFile f = tube_file(bw, bt);
    const io::HskFile g = io::parse_hsk(io::encode_hsk(f), "tube.hsk");
    EXPECT_EQ(g.weights.values, f.weights.values);
    EXPECT_EQ(g.transforms.values, f.transforms.values);
    EXPECT_EQ(g.transforms.low, f.transforms.low);
    EXPECT_EQ(g.transforms.step, f.transforms.step);
    EXPECT_EQ(g.pose_names, f.pose_names);
    EXPECT_EQ(g.weights.bits, bw);
    EXPECT_EQ(g.transforms.bits, bt);
    EXPECT_EQ(g.e_rms, f.e_rms);
    // The decoded rig is the quantised one, bit for bit.
    EXPECT_EQ(g.rig().weights, f.rig().weights);
    EXPECT_EQ(g.rig().transforms, f.rig().transforms);
  }
}

TEST(Hsk, SizesAddUpToTheFile) {
  const io::HskFile f = tube_file();
  for (const int level : {1, 3, 19}) {
    const size_t total = io::hsk_fixed_size(f.pose_names, level) + io::hsk_transforms_size(f.transforms, level) +
                         io::hsk_weights_size(f.weights, level);
    EXPECT_EQ(total, io::encode_hsk(f, level).size()) << level;
  }
}

TEST(Hsk, TheCommittedVersion1FileDecodes) {
  if (std::string(HYPERSKIN_SOURCE_DIR).empty()) GTEST_SKIP();
  const io::HskFile f = io::read_hsk(std::string(HYPERSKIN_SOURCE_DIR) + "/tests/data/format_v1.hsk");
  EXPECT_EQ(f.pose_names, (std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(f.weights.bits, 4);
  EXPECT_EQ(f.transforms.bits, 8);
  EXPECT_EQ(f.e_rms, 0.5f);
  EXPECT_EQ(f.kg_error, 0.25f);
  const Rig rig = f.rig();
  Eigen::MatrixXd w(3, 2);
  w << 1, 0, 5.0 / 15, 10.0 / 15, 0, 1;
  EXPECT_LT((rig.weights - w).cwiseAbs().maxCoeff(), 1e-15);
  // Both handles are the identity in both poses, but handle 1 moves x by 1, then by 2.
  for (int p = 0; p < 2; ++p)
    for (int j = 0; j < 2; ++j) {
      Eigen::Matrix<double, 3, 4> expected = Eigen::Matrix<double, 3, 4>::Identity();
      if (j == 1) expected(0, 3) = p + 1;
      EXPECT_LT((rig.transform(p, j) - expected).cwiseAbs().maxCoeff(), 1e-6) << p << ", " << j;
    }
}

TEST(Hsk, BadFilesAreClearErrors) {
  const std::string good = io::encode_hsk(tube_file());
  auto expect = [](const std::string& bytes, const std::vector<std::string>& needles) {
    test::expect_error([&] { io::parse_hsk(bytes, "bad.hsk"); }, ErrorCode::InvalidInput, needles);
  };
  expect("", {"bad.hsk", "not a .hsk file"});
  expect("OBJ file\n", {"not a .hsk file"});
  expect(good.substr(0, 40), {"truncated"});
  expect(good.substr(0, good.size() - 1), {"truncated"});
  expect(good + "x", {"trailing bytes"});
  std::string flipped = good;
  flipped[good.size() / 2] ^= 0x10;
  expect(flipped, {"checksum"});
  std::string version = good;
  version[8] = 2;
  expect(with_checksum(version), {"version 2", "version 1"});
  std::string vertices = good;  // N = 2^31: sizes out of range
  vertices[12] = 0, vertices[13] = 0, vertices[14] = 0, vertices[15] = static_cast<char>(0x80);
  expect(with_checksum(vertices), {"out of range"});
  std::string more = good;  // one more vertex than the sections hold
  more[12] = static_cast<char>(more[12] + 1);
  expect(with_checksum(more), {"bad.hsk"});
  test::expect_error([&] { io::parse_hsk(good, "big.hsk", 100); }, ErrorCode::InvalidInput, {"more than the 100"});
}

TEST(Hsk, PoseNamesMustBeFileNames) {
  io::HskFile f = tube_file();
  for (const std::string& bad : std::vector<std::string>{"", "a/b", "..", std::string(256, 'x')}) {
    f.pose_names[0] = bad;
    test::expect_error([&] { io::encode_hsk(f); }, ErrorCode::InvalidArgument, {"encode_hsk"});
  }
}

}  // namespace
}  // namespace hyperskin
