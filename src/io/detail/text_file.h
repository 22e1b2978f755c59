#pragma once
/// @file text_file.h
/// Private helpers shared by the file-format readers and writers in src/io: whole-file I/O, error messages that name
/// the file and line, and small tokenising functions. Not part of the installed interface.

#include <cstdio>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace hyperskin::io::detail {

/// Closes a C stream; the deleter of FilePtr.
struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};

/// An owned C stream, closed when it goes out of scope.
using FilePtr = std::unique_ptr<std::FILE, FileCloser>;

/// A path's extension in lower case, with its dot (".obj"; "" if none): how the readers and writers tell formats.
std::string extension_of(const std::string& path);

/// The message for an errno value, e.g. "No such file or directory".
std::string errno_text(int err);

/// The whole file as bytes. Reads straight into a buffer of the file's size, then on to the end in chunks, so that a
/// file that grew meanwhile or a special file without a size still reads correctly; directories fail as read errors.
/// Throws Error(ErrorCode::Io) naming the path.
std::string read_whole_file(const std::string& path);

/// Throws Error(ErrorCode::Io) naming the path, as read_whole_file would, if the file cannot be opened for reading
/// (or is a directory).
void check_readable(const std::string& path);

/// Replaces the file's contents with content. Throws Error(ErrorCode::Io) naming the path if it cannot be opened,
/// written or closed (fclose flushes, so a full disk may only show up there).
void write_whole_file(const std::string& path, const std::string& content);

/// A token for an error message: at most 40 characters, control and non-ASCII bytes shown as '?', in single quotes.
std::string quoted(std::string_view token);

/// Throws Error(ErrorCode::InvalidInput) with the message "path:line: what".
[[noreturn]] void parse_error(const std::string& path, long line, const std::string& what);

/// Whether ch is whitespace other than a line break: space, tab, CR, vertical tab or form feed.
bool is_blank(char ch);

/// text without its leading and trailing blanks (see is_blank).
std::string_view trim(std::string_view text);

/// The blank-separated tokens of one line (see is_blank), without empty ones.
std::vector<std::string_view> split(std::string_view line);

/// Pops the next line off the front of rest and returns it without its '\n' (all of rest when there is no '\n').
std::string_view pop_line(std::string_view& rest);

/// line up to its first '#', the start of a comment in OBJ and skin.txt files.
std::string_view strip_comment(std::string_view line);

/// token without a leading '+' (from_chars rejects one, and some exporters write it); "+-1" and "++1" stay as they are.
std::string_view strip_plus(std::string_view token);

/// Parses a whole token (an optional leading '+' allowed) as a finite double, or throws naming the file and line.
double parse_number(const std::string& path, long line, std::string_view token);

}  // namespace hyperskin::io::detail
