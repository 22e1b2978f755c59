#pragma once
/// @file progress_printer.h
/// What the CLI shows while it works, on stderr:
/// - by default one line per stage (read, each step, refinement, write), and on a terminal also a live line that
///   rewrites itself with the current stage, iteration, E_RMS and elapsed time;
/// - with -v/--verbose a line per iteration as well;
/// - with -q/--quiet nothing but warnings and errors.
/// No carriage returns or escape sequences when stderr is not a terminal.

#include <hyperskin/progress.h>

#include <chrono>
#include <string>

namespace hyperskin::app {

enum class Verbosity { quiet, normal, verbose };

class ProgressPrinter {
 public:
  /// @param[in] live  rewrite a live line (stderr is a terminal)
  ProgressPrinter(Verbosity verbosity, bool live);
  ~ProgressPrinter() { clear_live(); }

  /// One stage line: "[name    ] text                     E_RMS e        s s" (e < 0: no E_RMS).
  void stage(const std::string& name, const std::string& text, double e_rms, double seconds);
  /// A line printed whatever the verbosity (warnings, the final line), after clearing the live line.
  void line(const std::string& text);

  /// The library's callback: throws Interrupted on Ctrl-C; asks the library to stop (it then returns its best result
  /// so far) once the deadline has passed (if timed_out is given), setting *timed_out.
  ProgressCallback callback(std::chrono::steady_clock::time_point deadline, bool* timed_out);

 private:
  void show(const Progress& p);
  void clear_live();

  Verbosity verbosity_;
  bool live_;
  bool live_shown_ = false;
  std::chrono::steady_clock::time_point started_, last_live_;
};

/// The name a stage's lines show: "step 1" for vertex_transforms, "step 2" for closest_flat, "step 3" for simplex.
std::string stage_label(const std::string& stage);

}  // namespace hyperskin::app
