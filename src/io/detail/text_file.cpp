#include "text_file.h"

#include <hyperskin/types.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <system_error>

namespace hyperskin::io::detail {

std::string extension_of(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

std::string errno_text(int err) { return std::error_code(err, std::generic_category()).message(); }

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

void check_readable(const std::string& path) {
  FilePtr file(std::fopen(path.c_str(), "rb"));
  if (!file) throw Error(ErrorCode::Io, path + ": cannot open for reading (" + errno_text(errno) + ")");
  char byte;
  if (std::fread(&byte, 1, 1, file.get()) == 0 && std::ferror(file.get()))
    throw Error(ErrorCode::Io, path + ": read error (" + errno_text(errno) + ")");
}

void write_whole_file(const std::string& path, const std::string& content) {
  FilePtr file(std::fopen(path.c_str(), "wb"));
  if (!file) throw Error(ErrorCode::Io, path + ": cannot open for writing (" + errno_text(errno) + ")");
  const bool written = std::fwrite(content.data(), 1, content.size(), file.get()) == content.size();
  const bool closed = std::fclose(file.release()) == 0;  // fclose flushes: a full disk may only show up here
  if (!written || !closed) throw Error(ErrorCode::Io, path + ": write error (" + errno_text(errno) + ")");
}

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

void parse_error(const std::string& path, long line, const std::string& what) {
  throw Error(ErrorCode::InvalidInput, path + ":" + std::to_string(line) + ": " + what);
}

bool is_blank(char ch) { return ch == ' ' || ch == '\t' || ch == '\r' || ch == '\v' || ch == '\f'; }

std::string_view trim(std::string_view text) {
  while (!text.empty() && is_blank(text.front())) text.remove_prefix(1);
  while (!text.empty() && is_blank(text.back())) text.remove_suffix(1);
  return text;
}

std::vector<std::string_view> split(std::string_view line) {
  std::vector<std::string_view> tokens;
  std::size_t pos = 0;
  while (pos < line.size()) {
    while (pos < line.size() && is_blank(line[pos])) ++pos;
    const std::size_t begin = pos;
    while (pos < line.size() && !is_blank(line[pos])) ++pos;
    if (pos > begin) tokens.push_back(line.substr(begin, pos - begin));
  }
  return tokens;
}

std::string_view pop_line(std::string_view& rest) {
  const std::size_t newline = rest.find('\n');
  const std::string_view line = rest.substr(0, newline);
  rest.remove_prefix(newline == std::string_view::npos ? rest.size() : newline + 1);
  return line;
}

std::string_view strip_comment(std::string_view line) {
  if (const std::size_t hash = line.find('#'); hash != std::string_view::npos) line = line.substr(0, hash);
  return line;
}

std::string_view strip_plus(std::string_view token) {
  if (token.size() > 1 && token[0] == '+' && token[1] != '-' && token[1] != '+') token.remove_prefix(1);
  return token;
}

double parse_number(const std::string& path, long line, std::string_view token) {
  token = strip_plus(token);
  double value = 0.0;
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (ec != std::errc() || end != token.data() + token.size() || !std::isfinite(value))
    parse_error(path, line, "malformed number " + quoted(token));
  return value;
}

}  // namespace hyperskin::io::detail
