#pragma once
/// @file command_util.h
/// What every command shares: exit codes, turning errors into one line on stderr, Ctrl-C, and the thread count.

#include <hyperskin/types.h>

#include <atomic>
#include <functional>
#include <string>

namespace hyperskin::app {

/// Exit codes, one per class of error (documented in --help and the README).
enum ExitCode : int {
  kOk = 0,
  kUsage = 2,         ///< bad command line or option value
  kInvalidInput = 3,  ///< malformed or inconsistent input files
  kIoError = 4,       ///< a file or directory could not be read or written
  kNumerical = 5,     ///< a solve failed
  kInterrupted = 130  ///< Ctrl-C
};

/// Set by the SIGINT handler that run_guarded installs.
extern std::atomic<bool> g_interrupted;
/// Thrown (by the progress callback) once Ctrl-C was pressed; run_guarded reports it.
struct Interrupted {};

/// The message of an error, with the options it names spelled as CLI flags.
std::string message_of(const Error& e);

/// Runs body, turning every failure into a one-line message on stderr ("hyperskin: error: ...") and an exit code.
int run_guarded(const std::function<int()>& body);

/// Sets OpenMP's thread count for eval and example (0 = all cores), checked like FitOptions::threads.
void set_threads(int threads);

}  // namespace hyperskin::app
