#pragma once
/// @file commands.h
/// The CLI's commands. Each returns the process exit code; all I/O and printing of hyperskin happens here.

#include <hyperskin/fit.h>
#include <hyperskin/synthetic.h>

#include <string>
#include <vector>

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

struct CommonArgs {
  int threads = 0;  ///< 0 = all cores
  bool quiet = false;
};

struct FitArgs {
  std::string rest;                ///< optional rest OBJ
  std::vector<std::string> poses;  ///< OBJ files or directories
  std::string out;                 ///< output directory
  bool write_poses = false;
  bool force = false;
  bool no_refine = false;  ///< --no-refine: options.refine.max_iterations = 0
  std::string gltf;        ///< --gltf FILE.glb; empty = none
  double time_limit = 0;  ///< seconds; 0 = none. When reached, the best rig so far is written, with a warning.
  FitOptions options;
};

struct EvalArgs {
  std::string rest;
  std::string rig;  ///< directory with weights.npy and transforms.npy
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
