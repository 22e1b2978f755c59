#include <hyperskin/io/dmat.h>
#include <hyperskin/types.h>

#include <charconv>
#include <climits>
#include <string_view>
#include <system_error>

#include "detail/text_file.h"

namespace hyperskin::io {

namespace {

using detail::is_blank;
using detail::parse_error;
using detail::parse_number;
using detail::quoted;
using detail::read_whole_file;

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

/// Every number in text (which starts at line first_line of path).
std::vector<double> parse_numbers(const std::string& path, std::string_view text, long first_line) {
  std::vector<double> values;
  for_each_token(text, first_line,
                 [&](std::string_view token, long line) { values.push_back(parse_number(path, line, token)); });
  return values;
}

}  // namespace

Eigen::MatrixXd read_dmat(const std::string& path) { return parse_dmat(read_whole_file(path), path); }

Eigen::MatrixXd parse_dmat(std::string_view all, const std::string& path) {
  const std::size_t newline = all.find('\n');
  const std::string_view header_line = all.substr(0, newline);
  const std::string_view body = newline == std::string_view::npos ? std::string_view() : all.substr(newline + 1);

  // Header: "cols rows". Each dimension must fit in an int, like every count in hyperskin: an empty matrix is never
  // checked against the file's size, and a 0 by 10^18 matrix would hang whatever loops over its columns.
  std::vector<long long> dims;
  bool header_ok = true;
  for_each_token(header_line, 1, [&](std::string_view token, long) {
    long long value = -1;
    const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
    if (ec != std::errc() || end != token.data() + token.size() || value < 0 || value > INT_MAX) header_ok = false;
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
  return parse_tmat(read_whole_file(path), path);
}

std::vector<Eigen::Matrix<double, 3, 4>> parse_tmat(std::string_view text, const std::string& path) {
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
