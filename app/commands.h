#pragma once
/// @file commands.h
/// The CLI's commands. Each returns the process exit code; all of the CLI's printing happens in app/.

#include <hyperskin/fit.h>
#include <hyperskin/synthetic.h>

#include <string>
#include <vector>

#include "progress_printer.h"

namespace hyperskin::app {

/// What every command takes.
struct CommonArgs {
  Verbosity verbosity = Verbosity::normal;
  int threads = 0;  ///< for eval and example (fit has its own, in FitOptions)
};

struct FitArgs {
  std::string rest;                ///< optional rest OBJ
  std::vector<std::string> poses;  ///< OBJ files or directories
  std::string out;                 ///< output directory
  bool write_poses = false;
  bool force = false;
  std::string gltf;              ///< --gltf FILE.glb; empty = none
  double time_limit = 0;         ///< seconds; 0 = none. When reached, the best rig so far is written, with a warning.
  std::string preset;            ///< the preset the options started from ("" = none)
  FitOptions options;            ///< the preset's options with the flags given applied
  std::string command_line;      ///< for report.json
};

struct EvalArgs {
  std::string rest;
  std::string rig;  ///< a rig directory, a DMAT rig directory or a skin.txt file (io/rig.h)
  std::vector<std::string> poses;
  bool json = false;
};

struct ExampleArgs {
  std::string out;  ///< directory for rest.obj and poses/
  SyntheticOptions synthetic;
  bool force = false;
};

int run_fit(const FitArgs& args, const CommonArgs& common);
int run_eval(const EvalArgs& args, const CommonArgs& common);
int run_example(const ExampleArgs& args, const CommonArgs& common);

}  // namespace hyperskin::app
