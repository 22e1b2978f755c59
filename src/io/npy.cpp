#include <hyperskin/io/npy.h>
#include <hyperskin/types.h>

#include <bit>
#include <charconv>
#include <cstring>
#include <string_view>
#include <system_error>

#include "detail/text_file.h"

namespace hyperskin::io {

namespace {

using detail::read_whole_file;
using detail::write_whole_file;

// The .npy data is little-endian and we copy it as is.
static_assert(std::endian::native == std::endian::little, "npy I/O assumes a little-endian host");

constexpr std::string_view kMagic = "\x93NUMPY";
constexpr std::size_t kHeaderAlignment = 64;  // numpy pads the header so that the data starts 64-byte aligned

std::uint32_t read_le(std::string_view bytes, std::size_t offset, int width) {
  std::uint32_t value = 0;
  for (int k = width - 1; k >= 0; --k) value = (value << 8) | static_cast<unsigned char>(bytes[offset + k]);
  return value;
}

/// The three entries of a .npy header dictionary.
struct NpyHeader {
  std::string descr;
  bool fortran_order = false;
  std::vector<std::int64_t> shape;
};

/// Parses the Python dict literal of a .npy header, e.g. "{'descr': '<f8', 'fortran_order': False, 'shape': (3,), }".
class HeaderParser {
 public:
  HeaderParser(std::string_view text, const std::string& path) : text_(text), path_(path) {}

  NpyHeader parse() {
    NpyHeader header;
    bool seen_descr = false, seen_order = false, seen_shape = false;
    expect('{');
    while (!consume('}')) {
      const std::string key = parse_string();
      expect(':');
      if (key == "descr") {
        header.descr = parse_string();
        seen_descr = true;
      } else if (key == "fortran_order") {
        header.fortran_order = parse_bool();
        seen_order = true;
      } else if (key == "shape") {
        header.shape = parse_shape();
        seen_shape = true;
      } else {
        fail("unknown key '" + key + "'");
      }
      if (!consume(',')) {
        expect('}');
        break;
      }
    }
    if (!seen_descr || !seen_order || !seen_shape) fail("missing 'descr', 'fortran_order' or 'shape'");
    return header;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw Error(ErrorCode::InvalidInput, path_ + ": malformed .npy header: " + what);
  }

  void skip_space() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\t' || text_[pos_] == '\n')) ++pos_;
  }

  bool consume(char ch) {
    skip_space();
    if (pos_ < text_.size() && text_[pos_] == ch) {
      ++pos_;
      return true;
    }
    return false;
  }

  void expect(char ch) {
    if (!consume(ch)) fail(std::string("expected '") + ch + "'");
  }

  std::string parse_string() {
    skip_space();
    if (pos_ >= text_.size() || (text_[pos_] != '\'' && text_[pos_] != '"')) fail("expected a quoted string");
    const char quote = text_[pos_++];
    const std::size_t end = text_.find(quote, pos_);
    if (end == std::string_view::npos) fail("unterminated string");
    std::string value(text_.substr(pos_, end - pos_));
    pos_ = end + 1;
    return value;
  }

  bool parse_bool() {
    skip_space();
    if (text_.substr(pos_, 4) == "True") {
      pos_ += 4;
      return true;
    }
    if (text_.substr(pos_, 5) == "False") {
      pos_ += 5;
      return false;
    }
    fail("'fortran_order' is not True or False");
  }

  /// "()", "(5,)", "(3, 4)" or "(3, 4,)".
  std::vector<std::int64_t> parse_shape() {
    std::vector<std::int64_t> shape;
    expect('(');
    while (!consume(')')) {
      skip_space();
      std::int64_t dim = 0;
      const auto [end, ec] = std::from_chars(text_.data() + pos_, text_.data() + text_.size(), dim);
      if (ec != std::errc() || dim < 0) fail("bad dimension in 'shape'");
      pos_ = static_cast<std::size_t>(end - text_.data());
      if (pos_ < text_.size() && text_[pos_] == 'L') ++pos_;  // Python 2 wrote longs as "3L"
      shape.push_back(dim);
      if (!consume(',')) {
        expect(')');
        break;
      }
    }
    return shape;
  }

  std::string_view text_;
  const std::string& path_;
  std::size_t pos_ = 0;
};

std::string shape_text(const std::vector<std::int64_t>& shape) {
  std::string text = "(";
  for (std::size_t k = 0; k < shape.size(); ++k) text += (k ? ", " : "") + std::to_string(shape[k]);
  if (shape.size() == 1) text += ',';  // Python's 1-tuple
  return text + ")";
}

}  // namespace

void write_npy(const std::string& path, const std::vector<std::int64_t>& shape, const double* data) {
  std::size_t count = 1;
  for (const std::int64_t dim : shape) {
    if (dim < 0) throw Error(ErrorCode::InvalidArgument, path + ": negative dimension in shape " + shape_text(shape));
    count *= static_cast<std::size_t>(dim);
  }
  if (count > 0 && data == nullptr) throw Error(ErrorCode::InvalidArgument, path + ": no data to write");

  std::string header = "{'descr': '<f8', 'fortran_order': False, 'shape': " + shape_text(shape) + ", }";
  // magic (6) + version (2) + header length (2) + header + '\n' must be a multiple of 64.
  const std::size_t prefix = kMagic.size() + 4;
  const std::size_t unpadded = prefix + header.size() + 1;
  header.append((kHeaderAlignment - unpadded % kHeaderAlignment) % kHeaderAlignment, ' ');
  header += '\n';
  if (header.size() > 0xffff) throw Error(ErrorCode::InvalidArgument, path + ": shape too long for a .npy header");

  std::string bytes;
  bytes.reserve(prefix + header.size() + count * sizeof(double));
  bytes += kMagic;
  bytes += '\x01';  // format version 1.0
  bytes += '\x00';
  bytes += static_cast<char>(header.size() & 0xff);
  bytes += static_cast<char>(header.size() >> 8);
  bytes += header;
  bytes.append(reinterpret_cast<const char*>(data), count * sizeof(double));
  write_whole_file(path, bytes);
}

NpyArray read_npy(const std::string& path) { return parse_npy(read_whole_file(path), path); }

NpyArray parse_npy(std::string_view bytes, const std::string& path) {
  if (bytes.size() < kMagic.size() + 4 || bytes.substr(0, kMagic.size()) != kMagic)
    throw Error(ErrorCode::InvalidInput, path + ": not a .npy file (bad magic string)");

  // Version 1.x stores the header length in 2 bytes, 2.x and 3.x in 4.
  const int major = static_cast<unsigned char>(bytes[6]);
  if (major < 1 || major > 3)
    throw Error(ErrorCode::InvalidInput, path + ": unsupported .npy format version " + std::to_string(major));
  const int length_width = major == 1 ? 2 : 4;
  const std::size_t header_start = kMagic.size() + 2 + length_width;
  if (bytes.size() < header_start) throw Error(ErrorCode::InvalidInput, path + ": truncated .npy header");
  const std::size_t header_length = read_le(bytes, kMagic.size() + 2, length_width);
  if (header_length > bytes.size() - header_start)
    throw Error(ErrorCode::InvalidInput, path + ": truncated .npy header");

  const NpyHeader header = HeaderParser(bytes.substr(header_start, header_length), path).parse();
  // Floats, and integers (faces, joint indices): every value becomes a double (exact for integers below 2^53).
  struct Dtype {
    std::string_view descr;
    std::size_t size;
    bool is_float, is_signed;
  };
  static constexpr Dtype kDtypes[] = {{"<f8", 8, true, true},  {"<f4", 4, true, true},  {"<i8", 8, false, true},
                                      {"<i4", 4, false, true}, {"<i2", 2, false, true}, {"|i1", 1, false, true},
                                      {"<u8", 8, false, false}, {"<u4", 4, false, false}, {"<u2", 2, false, false},
                                      {"|u1", 1, false, false}};
  const Dtype* dtype = nullptr;
  for (const Dtype& d : kDtypes)
    if (header.descr == d.descr) dtype = &d;
  if (!dtype)
    throw Error(ErrorCode::InvalidInput, path + ": unsupported dtype '" + header.descr +
                                             "' (need float64, float32 or a little-endian integer type)");
  const std::size_t item_size = dtype->size;

  // Count the values without overflow: never more than the bytes present allow.
  const std::size_t data_start = header_start + header_length;
  const std::size_t available = (bytes.size() - data_start) / item_size;
  std::size_t count = 1;
  bool too_short = false;
  for (const std::int64_t dim : header.shape) {
    if (dim == 0) {
      count = 0;
      too_short = false;
      break;
    }
    if (count > available / static_cast<std::size_t>(dim))
      too_short = true;
    else
      count *= static_cast<std::size_t>(dim);
  }
  if (too_short || count > available)
    throw Error(ErrorCode::InvalidInput, path + ": file is shorter than its header says (shape " +
                                             shape_text(header.shape) + ", " + header.descr + ")");

  NpyArray array;
  array.shape = header.shape;
  array.data.resize(count);
  const char* raw = bytes.data() + data_start;
  for (std::size_t k = 0; k < count; ++k) {
    const char* at = raw + item_size * k;
    if (dtype->is_float) {
      if (item_size == 8) {
        std::memcpy(&array.data[k], at, 8);
      } else {
        float value;
        std::memcpy(&value, at, 4);
        array.data[k] = value;
      }
      continue;
    }
    std::uint64_t bits = 0;
    for (std::size_t b = item_size; b-- > 0;) bits = (bits << 8) | static_cast<unsigned char>(at[b]);
    if (dtype->is_signed && item_size < 8 && (bits >> (8 * item_size - 1)) & 1) bits |= ~0ull << (8 * item_size);
    array.data[k] = dtype->is_signed ? static_cast<double>(static_cast<std::int64_t>(bits)) : static_cast<double>(bits);
  }

  if (header.fortran_order && header.shape.size() > 1) {
    // Walk the C-order multi-index like an odometer (last axis fastest), tracking its Fortran-order offset, whose
    // strides grow from the first axis.
    const std::size_t rank = header.shape.size();
    std::vector<std::size_t> stride(rank, 1), index(rank, 0);
    for (std::size_t a = 1; a < rank; ++a) stride[a] = stride[a - 1] * static_cast<std::size_t>(header.shape[a - 1]);
    std::vector<double> c_order(count);
    std::size_t offset = 0;
    for (std::size_t k = 0; k < count; ++k) {
      c_order[k] = array.data[offset];
      for (std::size_t a = rank; a-- > 0;) {
        if (++index[a] < static_cast<std::size_t>(header.shape[a])) {
          offset += stride[a];
          break;
        }
        offset -= stride[a] * (index[a] - 1);
        index[a] = 0;
      }
    }
    array.data = std::move(c_order);
  }
  return array;
}

}  // namespace hyperskin::io
