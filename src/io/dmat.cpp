#include <hyperskin/io/dmat.h>
#include <hyperskin/types.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string_view>
#include <system_error>

namespace hyperskin::io {

namespace {

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
using FilePtr = std::unique_ptr<std::FILE, FileCloser>;

std::string errno_text(int err) { return std::error_code(err, std::generic_category()).message(); }

/// The whole file as bytes. Reads straight into a buffer of the file's size, then on to the end in chunks, so that a
/// file that grew meanwhile or a special file without a size still reads correctly; directories fail as read errors.
std::string read_whole_file(const std::string& path) {
  FilePtr file(std::fopen(path.c_str(), "rb"));
  if (!file) throw Error(ErrorCode::Io, path + ": cannot open for reading (" + errno_text(errno) + ")");
  std::string data;
  std::error_code ec;
  if (const auto size = std::filesystem::file_size(path, ec); !ec && size > 0) {
    data.resize(static_cast<std::size_t>(size));
    data.resize(std::fread(data.data(), 1, data.size(), file.get()));
  }
  char chunk[1 << 16];
  std::size_t n;
  while ((n = std::fread(chunk, 1, sizeof chunk, file.get())) > 0) data.append(chunk, n);
  if (std::ferror(file.get())) throw Error(ErrorCode::Io, path + ": read error (" + errno_text(errno) + ")");
  return data;
}

/// A token for an error message: at most 40 characters, control and non-ASCII bytes shown as '?'.
std::string quoted(std::string_view token) {
  constexpr std::size_t kMax = 40;
  std::string out = "'";
  for (std::size_t k = 0; k < std::min(token.size(), kMax); ++k) {
    const unsigned char ch = static_cast<unsigned char>(token[k]);
    out += (ch >= 0x20 && ch < 0x7f) ? static_cast<char>(ch) : '?';
  }
  if (token.size() > kMax) out += "...";
  return out + "'";
}

[[noreturn]] void parse_error(const std::string& path, long line, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, path + ":" + std::to_string(line) + ": " + what);
}

bool is_blank(char ch) { return ch == ' ' || ch == '\t' || ch == '\r' || ch == '\v' || ch == '\f'; }

/// Splits text into whitespace-separated tokens, calling on_token(token, line_number) for each.
template <class OnToken>
void for_each_token(std::string_view text, long first_line, OnToken&& on_token) {
  long line = first_line;
  std::size_t pos = 0;
  while (pos < text.size()) {
    if (text[pos] == '\n') {
      ++line;
      ++pos;
    } else if (is_blank(text[pos])) {
      ++pos;
    } else {
      const std::size_t begin = pos;
      while (pos < text.size() && text[pos] != '\n' && !is_blank(text[pos])) ++pos;
      on_token(text.substr(begin, pos - begin), line);
    }
  }
}

/// Parses a whole token as a finite double, or throws naming the file and line.
double parse_number(const std::string& path, long line, std::string_view token) {
  if (token.size() > 1 && token[0] == '+' && token[1] != '-' && token[1] != '+') token.remove_prefix(1);
  double value = 0.0;
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (ec != std::errc() || end != token.data() + token.size() || !std::isfinite(value))
    parse_error(path, line, "malformed number " + quoted(token));
  return value;
}

/// Every number in text (which starts at line first_line of path).
std::vector<double> parse_numbers(const std::string& path, std::string_view text, long first_line) {
  std::vector<double> values;
  for_each_token(text, first_line,
                 [&](std::string_view token, long line) { values.push_back(parse_number(path, line, token)); });
  return values;
}

}  // namespace

Eigen::MatrixXd read_dmat(const std::string& path) {
  const std::string text = read_whole_file(path);
  const std::string_view all(text);
  const std::size_t newline = all.find('\n');
  const std::string_view header_line = all.substr(0, newline);
  const std::string_view body = newline == std::string_view::npos ? std::string_view() : all.substr(newline + 1);

  // Header: "cols rows".
  std::vector<long long> dims;
  bool header_ok = true;
  for_each_token(header_line, 1, [&](std::string_view token, long) {
    long long value = -1;
    const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
    if (ec != std::errc() || end != token.data() + token.size() || value < 0) header_ok = false;
    dims.push_back(value);
  });
  if (!header_ok || dims.size() != 2)
    parse_error(path, 1, "bad DMAT header " + quoted(header_line) + " (expected 'cols rows')");
  const long long cols = dims[0], rows = dims[1];

  // Each number takes at least two bytes, so a header asking for more than the file can hold is caught before
  // anything is allocated.
  if (cols != 0 && rows > static_cast<long long>(body.size() / 2 + 1) / cols)
    throw Error(ErrorCode::InvalidInput, path + ": header says " + std::to_string(cols) + " by " +
                                             std::to_string(rows) + " but the file is too short");
  const std::vector<double> values = parse_numbers(path, body, 2);
  const long long expected = cols * rows;
  if (static_cast<long long>(values.size()) != expected)
    throw Error(ErrorCode::InvalidInput, path + ": expected " + std::to_string(expected) + " numbers (" +
                                             std::to_string(cols) + " columns by " + std::to_string(rows) +
                                             " rows), found " + std::to_string(values.size()));
  return Eigen::Map<const Eigen::MatrixXd>(values.data(), rows, cols);  // the file is column-major, like Eigen
}

std::vector<Eigen::Matrix<double, 3, 4>> read_tmat(const std::string& path) {
  const std::string text = read_whole_file(path);
  const std::vector<double> values = parse_numbers(path, text, 1);
  if (values.empty()) throw Error(ErrorCode::InvalidInput, path + ": no transforms (empty file)");
  if (values.size() % 12 != 0)
    throw Error(ErrorCode::InvalidInput, path + ": " + std::to_string(values.size()) +
                                             " numbers, not a multiple of 12 (4 lines of 3 per handle)");

  std::vector<Eigen::Matrix<double, 3, 4>> transforms(values.size() / 12);
  for (std::size_t h = 0; h < transforms.size(); ++h) {
    // The handle's block B is 4 by 3, stored row by row, and T = Bᵀ.
    for (int c = 0; c < 4; ++c)
      for (int k = 0; k < 3; ++k) transforms[h](k, c) = values[12 * h + 3 * c + k];
  }
  return transforms;
}

}  // namespace hyperskin::io
