#pragma once
/// @file progress.h
/// How long-running library calls report progress. The library never prints: it calls this callback, and the
/// caller (the CLI, the Python module) decides what to show.

#include <functional>
#include <string>

namespace hyperskin {

/// One progress event.
struct Progress {
  std::string stage;     ///< "vertex_transforms", "closest_flat", "simplex", "refine"
  std::string message;   ///< a human-readable line (no trailing newline)
  int iteration = -1;    ///< iteration within the stage, or -1 for a stage-level event
  double error = -1.0;   ///< E_RMS (see metrics.h) at this point, or -1 if not known
  double seconds = 0.0;  ///< seconds since the stage started
  /// The stage's last event, sent by fit() when the stage has finished: its message summarises the stage, its
  /// iteration is the count run and its seconds the stage's time. Front ends that show one line per stage show these.
  bool stage_done = false;
};

/// Called on progress; return false to ask the computation to stop early (it then returns its best result so far).
using ProgressCallback = std::function<bool(const Progress&)>;

}  // namespace hyperskin
