#include <hyperskin/io/point_cache.h>
#include <hyperskin/types.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>

#include "detail/text_file.h"

namespace hyperskin::io {
namespace {

constexpr std::string_view kPc2Signature("POINTCACHE2\0", 12);

/// Reads little- or big-endian 32-bit values at byte offsets of `bytes` (the caller checks the size).
std::uint32_t word(std::string_view bytes, std::size_t at, bool big) {
  std::uint32_t v = 0;
  for (int k = 0; k < 4; ++k) {
    const std::uint32_t b = static_cast<unsigned char>(bytes[at + (big ? k : 3 - k)]);
    v = (v << 8) | b;
  }
  return v;
}
std::int32_t int32(std::string_view bytes, std::size_t at, bool big) {
  return static_cast<std::int32_t>(word(bytes, at, big));
}
float float32(std::string_view bytes, std::size_t at, bool big) { return std::bit_cast<float>(word(bytes, at, big)); }

void put(std::string& out, std::uint32_t v, bool big) {
  for (int k = 0; k < 4; ++k) out += static_cast<char>((v >> (big ? 24 - 8 * k : 8 * k)) & 0xFF);
}
void put_float(std::string& out, double v, bool big) { put(out, std::bit_cast<std::uint32_t>(static_cast<float>(v)), big); }

/// The P·N·3 positions starting at `at`, after checking the size the header promises.
Eigen::MatrixXd positions(std::string_view bytes, std::size_t at, long long points, long long frames, bool big,
                          const std::string& name) {
  if (points < 0 || frames < 0)
    throw Error(ErrorCode::InvalidInput, name + ": negative point or frame count in the header");
  if (points == 0 || frames == 0) throw Error(ErrorCode::InvalidInput, name + ": no points or no frames");
  const unsigned long long need = static_cast<unsigned long long>(points) * frames * 12;  // < 2^62
  if (points > (1 << 28) || frames > (1 << 28) || need > bytes.size() - std::min(bytes.size(), at))
    throw Error(ErrorCode::InvalidInput, name + ": shorter than its header promises (" + std::to_string(points) +
                                             " points in " + std::to_string(frames) + " frames need " +
                                             std::to_string(at + need) + " bytes, the file has " +
                                             std::to_string(bytes.size()) + ")");
  if (need < bytes.size() - at)
    throw Error(ErrorCode::InvalidInput, name + ": " + std::to_string(bytes.size() - at - need) +
                                             " bytes after the frames its header promises");
  Eigen::MatrixXd poses(3 * frames, points);
  for (long long p = 0; p < frames; ++p)
    for (long long i = 0; i < points; ++i)
      for (int c = 0; c < 3; ++c) {
        const double v = float32(bytes, at + ((p * points + i) * 3 + c) * 4, big);
        if (!std::isfinite(v))
          throw Error(ErrorCode::InvalidInput, name + ": non-finite position (point " + std::to_string(i) +
                                                   ", frame " + std::to_string(p) + ")");
        poses(3 * p + c, i) = v;
      }
  return poses;
}

}  // namespace

PointCache parse_pc2(std::string_view bytes, const std::string& name) {
  if (bytes.size() < 32 || bytes.substr(0, 12) != kPc2Signature)
    throw Error(ErrorCode::InvalidInput, name + ": not a PC2 file (no POINTCACHE2 signature)");
  const std::int32_t version = int32(bytes, 12, false), points = int32(bytes, 16, false),
                     samples = int32(bytes, 28, false);
  const float start = float32(bytes, 20, false), rate = float32(bytes, 24, false);
  if (version != 1) throw Error(ErrorCode::InvalidInput, name + ": PC2 version " + std::to_string(version) + " (only 1 is known)");
  if (!std::isfinite(start) || !(rate > 0) || !std::isfinite(rate))
    throw Error(ErrorCode::InvalidInput, name + ": bad start frame or sample rate in the header");
  PointCache cache;
  cache.poses = positions(bytes, 32, points, samples, false, name);
  for (int k = 0; k < samples; ++k) cache.frames.push_back(start + k * static_cast<double>(rate));
  return cache;
}

PointCache parse_mdd(std::string_view bytes, const std::string& name) {
  if (bytes.size() < 8) throw Error(ErrorCode::InvalidInput, name + ": not an MDD file (shorter than its header)");
  const std::int32_t frames = int32(bytes, 0, true), points = int32(bytes, 4, true);
  if (frames < 0 || points < 0) throw Error(ErrorCode::InvalidInput, name + ": negative frame or point count in the header");
  if (frames == 0 || points == 0) throw Error(ErrorCode::InvalidInput, name + ": no points or no frames");
  if (static_cast<unsigned long long>(frames) * 4 > bytes.size() - 8)
    throw Error(ErrorCode::InvalidInput, name + ": shorter than its header promises (" + std::to_string(frames) + " frame times)");
  PointCache cache;
  for (int k = 0; k < frames; ++k) {
    const double t = float32(bytes, 8 + 4 * static_cast<std::size_t>(k), true);
    if (!std::isfinite(t) || (k > 0 && t < cache.times.back()))
      throw Error(ErrorCode::InvalidInput, name + ": frame times that are not finite or not increasing (frame " +
                                               std::to_string(k) + ")");
    cache.times.push_back(t);
  }
  cache.poses = positions(bytes, 8 + 4 * static_cast<std::size_t>(frames), points, frames, true, name);
  return cache;
}

PointCache read_pc2(const std::string& path) { return parse_pc2(detail::read_whole_file(path), path); }
PointCache read_mdd(const std::string& path) { return parse_mdd(detail::read_whole_file(path), path); }

void write_pc2(const std::string& path, const Eigen::MatrixXd& poses, double start_frame, double sample_rate) {
  const long long P = poses.rows() / 3, n = poses.cols();
  std::string out(kPc2Signature);
  put(out, 1, false);
  put(out, static_cast<std::uint32_t>(n), false);
  put_float(out, start_frame, false);
  put_float(out, sample_rate, false);
  put(out, static_cast<std::uint32_t>(P), false);
  for (long long p = 0; p < P; ++p)
    for (long long i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c) put_float(out, poses(3 * p + c, i), false);
  detail::write_whole_file(path, out);
}

void write_mdd(const std::string& path, const Eigen::MatrixXd& poses, const std::vector<double>& times) {
  const long long P = poses.rows() / 3, n = poses.cols();
  if (static_cast<long long>(times.size()) != P)
    throw Error(ErrorCode::InvalidArgument, path + ": one time per frame is needed");
  std::string out;
  put(out, static_cast<std::uint32_t>(P), true);
  put(out, static_cast<std::uint32_t>(n), true);
  for (double t : times) put_float(out, t, true);
  for (long long p = 0; p < P; ++p)
    for (long long i = 0; i < n; ++i)
      for (int c = 0; c < 3; ++c) put_float(out, poses(3 * p + c, i), true);
  detail::write_whole_file(path, out);
}

}  // namespace hyperskin::io
