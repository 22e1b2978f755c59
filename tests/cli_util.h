#pragma once
/// @file cli_util.h
/// Running the command-line tool from the end-to-end tests (cli_test.cpp, cli_input_test.cpp).

#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#ifndef HYPERSKIN_CLI
#define HYPERSKIN_CLI ""  // the path of the built CLI; empty when it was not built (the tests then skip)
#endif

namespace hyperskin::test {

/// What one run of the CLI gave: its exit code (-1 if it did not exit normally) and everything it wrote to stderr.
struct RunResult {
  int code;
  std::string err;
};

/// p in single quotes, for the shell.
inline std::string q(const std::filesystem::path& p) {
  std::string quoted = "'";
  quoted += p.string();  // not "'" + p.string() + "'": GCC 12 warns about that (-Wrestrict, GCC bug 105329)
  return quoted += "'";
}

/// Runs `HYPERSKIN_CLI args` through the shell, with stderr captured in err_file.
inline RunResult run_cli(const std::string& args, const std::filesystem::path& err_file) {
  const int status = std::system((std::string(HYPERSKIN_CLI) + " " + args + " 2> " + q(err_file)).c_str());
  std::ifstream f(err_file, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, s.str()};
}

/// The whole file as text (empty if it cannot be read).
inline std::string read_text(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

}  // namespace hyperskin::test
