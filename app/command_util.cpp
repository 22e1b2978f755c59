#include "command_util.h"

#include <hyperskin/fit.h>
#include <omp.h>

#include <csignal>
#include <cstdio>
#include <filesystem>

#include "cli_options.h"

namespace hyperskin::app {

std::atomic<bool> g_interrupted{false};

namespace {

void on_sigint(int) { g_interrupted = true; }

int exit_code_of(ErrorCode code) {
  switch (code) {
    case ErrorCode::InvalidArgument:
      return kUsage;
    case ErrorCode::InvalidInput:
      return kInvalidInput;
    case ErrorCode::Io:
      return kIoError;
    case ErrorCode::Numerical:
      return kNumerical;
  }
  return kNumerical;
}

}  // namespace

std::string message_of(const Error& e) { return e.spelled(flag_of); }

int run_guarded(const std::function<int()>& body) {
  std::signal(SIGINT, on_sigint);
  // A file-size limit (ulimit -f) must fail the write with an error we report, not kill the process.
  std::signal(SIGXFSZ, SIG_IGN);
  try {
    return body();
  } catch (const Interrupted&) {
    std::fprintf(stderr, "hyperskin: interrupted; no output was written\n");
    return kInterrupted;
  } catch (const Error& e) {
    std::fprintf(stderr, "hyperskin: error: %s\n", message_of(e).c_str());
    return exit_code_of(e.code());
  } catch (const std::filesystem::filesystem_error& e) {
    std::fprintf(stderr, "hyperskin: error: %s\n", e.what());
    return kIoError;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "hyperskin: error: out of memory\n");
    return kNumerical;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hyperskin: error: %s\n", e.what());
    return kNumerical;
  }
}

void set_threads(int threads) {
  check_option(*find_option("threads"), threads);  // FitOptions::threads' declaration
  if (threads > 0) omp_set_num_threads(threads);
}

}  // namespace hyperskin::app
