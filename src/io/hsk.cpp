// The .hsk file (hsk.h; its layout is in the README, "The .hsk file"):
//
//   header   60 bytes: magic, version, flags, N, P, H, the bits, the encoder's E_RMS and KG error, and for each of
//            the three sections its compressed and decompressed size
//   sections three zstd frames: the pose names, the transforms (ranges, then delta-coded integers), the weights
//   checksum CRC-32 (zlib's) of everything before it
#include <hyperskin/io/hsk.h>
#include <zlib.h>
#include <zstd.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <numeric>

#include "detail/text_file.h"

namespace hyperskin::io {
namespace {

constexpr char kMagic[8] = {'\x89', 'H', 'S', 'K', '\r', '\n', '\x1a', '\n'};
constexpr size_t kHeaderSize = 60, kChecksumSize = 4;
constexpr size_t kMaxNameLength = 255;

// ---- Little-endian bytes.

void put_u16(std::string& out, uint32_t v) {
  out += static_cast<char>(v & 0xff);
  out += static_cast<char>((v >> 8) & 0xff);
}
void put_u32(std::string& out, uint32_t v) {
  for (int k = 0; k < 4; ++k) out += static_cast<char>((v >> (8 * k)) & 0xff);
}
void put_f32(std::string& out, float v) {
  uint32_t bits;
  std::memcpy(&bits, &v, 4);
  put_u32(out, bits);
}
/// LEB128: 7 bits per byte, low first; the high bit says that more follow.
void put_varint(std::string& out, uint64_t v) {
  while (v >= 0x80) {
    out += static_cast<char>((v & 0x7f) | 0x80);
    v >>= 7;
  }
  out += static_cast<char>(v);
}
uint64_t zigzag(int64_t v) { return (static_cast<uint64_t>(v) << 1) ^ static_cast<uint64_t>(v >> 63); }
int64_t unzigzag(uint64_t v) { return static_cast<int64_t>(v >> 1) ^ -static_cast<int64_t>(v & 1); }

/// Reads a decoded section, failing with a message that names the file and the section.
class Reader {
 public:
  Reader(std::string_view bytes, std::string where) : bytes_(bytes), where_(std::move(where)) {}
  [[noreturn]] void fail(const std::string& what) const {
    throw Error(ErrorCode::InvalidInput, where_ + ": " + what);
  }
  uint32_t u16() { return byte() | byte() << 8; }
  uint32_t u32() {
    uint32_t v = 0;
    for (int k = 0; k < 4; ++k) v |= static_cast<uint32_t>(byte()) << (8 * k);
    return v;
  }
  float f32() {
    const uint32_t bits = u32();
    float v;
    std::memcpy(&v, &bits, 4);
    return v;
  }
  uint64_t varint() {
    uint64_t v = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      const uint32_t b = byte();
      v |= static_cast<uint64_t>(b & 0x7f) << shift;
      if (!(b & 0x80)) return v;
    }
    fail("a number longer than 64 bits");
  }
  std::string_view take(size_t n) {
    if (n > bytes_.size() - at_) fail("ends early");
    const std::string_view s = bytes_.substr(at_, n);
    at_ += n;
    return s;
  }
  bool done() const { return at_ == bytes_.size(); }

 private:
  uint32_t byte() {
    if (at_ >= bytes_.size()) fail("ends early");
    return static_cast<unsigned char>(bytes_[at_++]);
  }
  std::string_view bytes_;
  std::string where_;
  size_t at_ = 0;
};

// ---- The sections, before compression.

void check_name(const std::string& name, const std::function<void(const std::string&)>& fail) {
  if (name.empty() || name.size() > kMaxNameLength) fail("a pose name must have 1 to 255 bytes");
  if (name == "." || name == ".." || name.find_first_of(std::string("/\\\0", 3)) != std::string::npos)
    fail("pose name '" + name + "' cannot be a file name");
}

std::string names_section(const std::vector<std::string>& names) {
  std::string out;
  for (const std::string& name : names) {
    check_name(name, [](const std::string& why) { throw Error(ErrorCode::InvalidArgument, "encode_hsk: " + why); });
    put_varint(out, name.size());
    out += name;
  }
  return out;
}

std::string transforms_section(const QuantizedTransforms& t) {
  std::string out;
  for (int k = 0; k < 12 * t.handles; ++k) {
    put_f32(out, t.low[k]);
    put_f32(out, t.step[k]);
  }
  for (int k = 0; k < 12 * t.handles; ++k) {
    int64_t previous = 0;
    for (int p = 0; p < t.poses; ++p) {
      const int64_t q = t.values[static_cast<size_t>(k) * t.poses + p];
      put_varint(out, zigzag(q - previous));
      previous = q;
    }
  }
  return out;
}

/// Every handle's integers but the last's (it is implied), as zigzag varints, handle by handle: zstd finds the runs
/// of zeros of the handles a region does not use.
std::string weights_section(const QuantizedWeights& w) {
  std::string out;
  out.reserve(w.values.size() * 2);
  for (const int32_t q : w.values) put_varint(out, zigzag(q));
  return out;
}

std::string compress(const std::string& raw, int level) {
  std::string out(ZSTD_compressBound(raw.size()), '\0');
  const size_t size = ZSTD_compress(out.data(), out.size(), raw.data(), raw.size(), level);
  if (ZSTD_isError(size)) throw Error(ErrorCode::Numerical, std::string("zstd: ") + ZSTD_getErrorName(size));
  out.resize(size);
  return out;
}

void check_file(const HskFile& f) {
  const QuantizedWeights& w = f.weights;
  const QuantizedTransforms& t = f.transforms;
  if (w.handles != t.handles || w.handles < 1 || w.vertices < 1 || t.poses < 1 ||
      f.pose_names.size() != static_cast<size_t>(t.poses) ||
      w.values.size() != static_cast<size_t>(w.handles - 1) * w.vertices ||
      t.values.size() != static_cast<size_t>(12) * t.handles * t.poses || t.low.size() != 12u * t.handles ||
      t.step.size() != 12u * t.handles)
    throw Error(ErrorCode::InvalidArgument, "encode_hsk: the weights, transforms and pose names disagree in size");
  if (w.bits < 1 || w.bits > 20 || t.bits < 1 || t.bits > 24)
    throw Error(ErrorCode::InvalidArgument, "encode_hsk: bits out of range");
}

}  // namespace

Rig HskFile::rig() const {
  Rig r;
  r.weights = weights.decoded();
  r.transforms = transforms.decoded();
  return r;
}

// ---- Encoding.

size_t hsk_fixed_size(const std::vector<std::string>& pose_names, int level) {
  return kHeaderSize + compress(names_section(pose_names), level).size() + kChecksumSize;
}
size_t hsk_transforms_size(const QuantizedTransforms& transforms, int level) {
  return compress(transforms_section(transforms), level).size();
}
size_t hsk_weights_size(const QuantizedWeights& weights, int level) {
  return compress(weights_section(weights), level).size();
}

std::string encode_hsk(const HskFile& file, int level) {
  check_file(file);
  const std::string raw[3] = {names_section(file.pose_names), transforms_section(file.transforms),
                              weights_section(file.weights)};
  std::string packed[3];
  for (int k = 0; k < 3; ++k) packed[k] = compress(raw[k], level);
  std::string out(kMagic, sizeof kMagic);
  put_u16(out, kHskVersion);
  put_u16(out, 0);  // flags: none in version 1
  put_u32(out, static_cast<uint32_t>(file.weights.vertices));
  put_u32(out, static_cast<uint32_t>(file.transforms.poses));
  put_u32(out, static_cast<uint32_t>(file.weights.handles));
  out += static_cast<char>(file.weights.bits);
  out += static_cast<char>(file.transforms.bits);
  put_u16(out, 0);  // reserved
  put_f32(out, file.e_rms);
  put_f32(out, file.kg_error);
  for (int k = 0; k < 3; ++k) {
    put_u32(out, static_cast<uint32_t>(packed[k].size()));
    put_u32(out, static_cast<uint32_t>(raw[k].size()));
  }
  for (const std::string& p : packed) out += p;
  put_u32(out, static_cast<uint32_t>(crc32(0L, reinterpret_cast<const Bytef*>(out.data()), static_cast<uInt>(out.size()))));
  return out;
}

// ---- Decoding.

HskFile parse_hsk(std::string_view bytes, const std::string& label, size_t max_payload) {
  Reader header(bytes, label);
  auto fail = [&](const std::string& what) { header.fail(what); };
  if (bytes.size() < sizeof kMagic || std::memcmp(bytes.data(), kMagic, sizeof kMagic) != 0)
    fail("not a .hsk file (its first bytes are not \\x89HSK\\r\\n\\x1a\\n)");
  if (bytes.size() < kHeaderSize + kChecksumSize) fail("truncated (" + std::to_string(bytes.size()) + " bytes)");
  header.take(sizeof kMagic);
  const uint32_t version = header.u16(), flags = header.u16();
  if (version != kHskVersion)
    fail("format version " + std::to_string(version) + ", but this hyperskin reads version " +
         std::to_string(kHskVersion));
  if (flags != 0) fail("unknown flags " + std::to_string(flags));
  const uint64_t n = header.u32(), P = header.u32(), H = header.u32();
  const int weight_bits = static_cast<unsigned char>(header.take(1)[0]);
  const int transform_bits = static_cast<unsigned char>(header.take(1)[0]);
  header.u16();
  HskFile file;
  file.e_rms = header.f32();
  file.kg_error = header.f32();
  uint64_t packed[3], raw[3];
  for (int k = 0; k < 3; ++k) packed[k] = header.u32(), raw[k] = header.u32();
  const uint64_t expected = kHeaderSize + packed[0] + packed[1] + packed[2] + kChecksumSize;
  if (bytes.size() < expected)
    fail("truncated: " + std::to_string(bytes.size()) + " bytes, its header says " + std::to_string(expected));
  if (bytes.size() > expected) fail("trailing bytes after the checksum (" + std::to_string(bytes.size()) + " bytes, its header says " + std::to_string(expected) + ")");
  Reader tail(bytes.substr(expected - kChecksumSize), label);
  const uint32_t stored = tail.u32();
  const uint32_t actual = static_cast<uint32_t>(
      crc32(0L, reinterpret_cast<const Bytef*>(bytes.data()), static_cast<uInt>(expected - kChecksumSize)));
  if (stored != actual) fail("checksum mismatch: the file is corrupt");
  if (n < 1 || P < 1 || H < 1 || n > INT32_MAX || P > INT32_MAX || H > 65535)
    fail("sizes out of range (N " + std::to_string(n) + ", P " + std::to_string(P) + ", H " + std::to_string(H) + ")");
  if (!std::isfinite(file.e_rms) || !std::isfinite(file.kg_error)) fail("a measured error that is not finite");
  if (weight_bits < 1 || weight_bits > 20 || transform_bits < 1 || transform_bits > 24)
    fail("bits out of range (weights " + std::to_string(weight_bits) + ", transforms " +
         std::to_string(transform_bits) + ")");
  // The decompressed sizes the counts imply, checked before anything is allocated.
  const uint64_t entries = 12 * H * P;
  if (raw[0] < P || raw[0] > P * (kMaxNameLength + 2)) fail("the pose names' section has the wrong size");
  if (raw[1] < 96 * H + entries || raw[1] > 96 * H + entries * 4) fail("the transforms' section has the wrong size");
  const uint64_t stored_weights = (H - 1) * n;
  if (raw[2] < stored_weights || raw[2] > stored_weights * 4) fail("the weights' section has the wrong size");
  if (raw[0] + raw[1] + raw[2] > max_payload)
    fail("it would decompress to " + std::to_string(raw[0] + raw[1] + raw[2]) + " bytes, more than the " +
         std::to_string(max_payload) + " allowed");

  std::string sections[3];
  size_t at = kHeaderSize;
  const char* names[3] = {"pose names", "transforms", "weights"};
  for (int k = 0; k < 3; ++k) {
    const std::string_view frame = bytes.substr(at, packed[k]);
    at += packed[k];
    const unsigned long long content = ZSTD_getFrameContentSize(frame.data(), frame.size());
    if (content != raw[k]) fail(std::string("the ") + names[k] + " section is not the zstd frame its header says");
    sections[k].resize(raw[k]);
    const size_t size = ZSTD_decompress(sections[k].data(), sections[k].size(), frame.data(), frame.size());
    if (ZSTD_isError(size) || size != raw[k])
      fail(std::string("the ") + names[k] + " section does not decompress (" +
           (ZSTD_isError(size) ? ZSTD_getErrorName(size) : "wrong size") + ")");
  }

  Reader names_reader(sections[0], label + ", pose names");
  for (uint64_t p = 0; p < P; ++p) {
    const uint64_t length = names_reader.varint();
    if (length < 1 || length > kMaxNameLength) names_reader.fail("a name of " + std::to_string(length) + " bytes");
    std::string name(names_reader.take(length));
    check_name(name, [&](const std::string& why) { names_reader.fail(why); });
    file.pose_names.push_back(std::move(name));
  }
  if (!names_reader.done()) names_reader.fail("bytes after the last name");

  QuantizedTransforms& t = file.transforms;
  t.bits = transform_bits, t.poses = static_cast<int>(P), t.handles = static_cast<int>(H);
  Reader transforms_reader(sections[1], label + ", transforms");
  for (uint64_t k = 0; k < 12 * H; ++k) {
    t.low.push_back(transforms_reader.f32());
    t.step.push_back(transforms_reader.f32());
    if (!std::isfinite(t.low.back()) || !std::isfinite(t.step.back()) || t.step.back() < 0)
      transforms_reader.fail("a range that is not finite, or a negative step");
  }
  t.values.resize(entries);
  const int64_t top = (int64_t(1) << transform_bits) - 1;
  for (uint64_t k = 0; k < 12 * H; ++k) {
    int64_t q = 0;
    for (uint64_t p = 0; p < P; ++p) {
      const uint64_t coded = transforms_reader.varint();
      if (coded > static_cast<uint64_t>(2 * top + 1)) transforms_reader.fail("a value out of range");
      q += unzigzag(coded);
      if (q < 0 || q > top) transforms_reader.fail("a value out of range");
      t.values[k * P + p] = static_cast<uint32_t>(q);
    }
  }
  if (!transforms_reader.done()) transforms_reader.fail("bytes after the last value");

  QuantizedWeights& w = file.weights;
  w.bits = weight_bits, w.vertices = static_cast<int>(n), w.handles = static_cast<int>(H);
  w.values.resize(stored_weights);
  // Error feedback can overshoot a step or so; anything far outside [0, Q] is not a weight.
  const int64_t limit = int64_t(8) << weight_bits;
  Reader weights_reader(sections[2], label + ", weights");
  for (uint64_t k = 0; k < stored_weights; ++k) {
    const uint64_t coded = weights_reader.varint();
    if (coded > static_cast<uint64_t>(4 * limit)) weights_reader.fail("a weight out of range");
    const int64_t q = unzigzag(coded);
    if (q < -limit || q > limit) weights_reader.fail("a weight out of range");
    w.values[k] = static_cast<int32_t>(q);
  }
  if (!weights_reader.done()) weights_reader.fail("bytes after the last weight");
  return file;
}

HskFile read_hsk(const std::string& path) { return parse_hsk(detail::read_whole_file(path), path); }

void write_hsk(const std::string& path, const HskFile& file, int level) {
  detail::write_whole_file(path, encode_hsk(file, level));
}

}  // namespace hyperskin::io
