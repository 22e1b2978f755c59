#include "progress_printer.h"

#include <sys/ioctl.h>
#include <unistd.h>

#include <cstdio>

#include "command_util.h"

namespace hyperskin::app {

std::string stage_label(const std::string& stage) {
  if (stage == "vertex_transforms") return "step 1";
  if (stage == "closest_flat") return "step 2";
  if (stage == "simplex") return "step 3";
  return stage;
}

ProgressPrinter::ProgressPrinter(Verbosity verbosity, bool live)
    : verbosity_(verbosity), live_(live && verbosity == Verbosity::normal), started_(std::chrono::steady_clock::now()) {}

void ProgressPrinter::clear_live() {
  if (!live_shown_) return;
  std::fputs("\r\033[K", stderr);
  live_shown_ = false;
}

void ProgressPrinter::line(const std::string& text) {
  clear_live();
  std::fprintf(stderr, "%s\n", text.c_str());
}

void ProgressPrinter::stage(const std::string& name, const std::string& text, double e_rms, double seconds) {
  if (verbosity_ == Verbosity::quiet) return;
  clear_live();
  char error[32] = "";
  if (e_rms >= 0) std::snprintf(error, sizeof error, "E_RMS %.4g", e_rms);
  std::fprintf(stderr, "[%-8s] %-56s %-16s %7.2f s\n", name.c_str(), text.c_str(), error, seconds);
}

void ProgressPrinter::show(const Progress& p) {
  if (verbosity_ == Verbosity::quiet) return;
  if (p.stage_done) {
    stage(stage_label(p.stage), p.message, p.error, p.seconds);
    return;
  }
  if (verbosity_ == Verbosity::verbose) {
    stage(stage_label(p.stage), p.message, p.error, p.seconds);
    return;
  }
  if (!live_) return;
  // The live line, at most ten times a second.
  const auto now = std::chrono::steady_clock::now();
  if (live_shown_ && now - last_live_ < std::chrono::milliseconds(100)) return;
  last_live_ = now;
  char error[32] = "";
  if (p.error >= 0) std::snprintf(error, sizeof error, "  E_RMS %.4g", p.error);
  const double elapsed = std::chrono::duration<double>(now - started_).count();
  char text[512];
  std::snprintf(text, sizeof text, "[%s] %s%s  (%.1f s)", stage_label(p.stage).c_str(), p.message.c_str(), error,
                elapsed);
  // Cut to the terminal's width: a line that wraps could not be rewritten in place.
  winsize size{};
  const size_t width = ioctl(STDERR_FILENO, TIOCGWINSZ, &size) == 0 && size.ws_col > 1 ? size.ws_col - 1 : 79;
  std::string shown(text);
  if (shown.size() > width) shown.resize(width);
  std::fprintf(stderr, "\r\033[K%s", shown.c_str());
  std::fflush(stderr);
  live_shown_ = true;
}

ProgressCallback ProgressPrinter::callback(std::chrono::steady_clock::time_point deadline, bool* timed_out) {
  return [this, deadline, timed_out](const Progress& p) {
    if (g_interrupted) {
      clear_live();
      throw Interrupted{};
    }
    if (timed_out && std::chrono::steady_clock::now() > deadline) {
      *timed_out = true;
      return false;
    }
    show(p);
    return true;
  };
}

}  // namespace hyperskin::app
