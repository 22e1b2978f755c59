// hyperskin: inverse linear blend skinning from mesh animations (the command-line front end). Parses the arguments
// and hands over to the commands; every option of the method, with its default and range, comes from the library's
// declarations (options.h, cli_options.h).
#include <hyperskin/version.h>

#include <CLI/CLI.hpp>
#include <algorithm>

#include "cli_options.h"
#include "command_util.h"
#include "commands.h"
#include "malloc_tunables.h"

using namespace hyperskin;
using namespace hyperskin::app;

namespace {

/// The command line as one string, each argument quoted for the shell where it needs to be.
std::string command_line(int argc, char** argv) {
  std::string out;
  for (int k = 0; k < argc; ++k) {
    std::string a = argv[k];
    if (a.empty() || a.find_first_of(" \t\n'\"\\$`*?[]{}()<>|&;#~") != std::string::npos) {
      std::string quoted = "'";
      for (char c : a) quoted += c == '\'' ? std::string("'\\''") : std::string(1, c);
      a = quoted + "'";
    }
    out += (k ? " " : "") + a;
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  use_malloc_tunables(argv);  // (starts this program again, once: see malloc_tunables.h)
  CLI::App cli{"hyperskin " HYPERSKIN_VERSION
               ": inverse linear blend skinning (Hyperspectral Inverse Skinning, Liu et al. 2020).\n"
               "Finds H handles, per-vertex weights and one 3x4 transform per handle per pose that reproduce a\n"
               "mesh animation by linear blend skinning.\n\n"
               "Exit codes: 0 ok, 2 bad option, 3 bad input file, 4 cannot read/write, 5 solver failure, 130 Ctrl-C."};
  cli.set_version_flag("--version", "hyperskin " HYPERSKIN_VERSION);
  cli.require_subcommand(1);
  // Errors in the arguments look like every other error: one line, naming the option (README, "Exit codes").
  cli.failure_message([](const CLI::App*, const CLI::Error& e) {
    std::string what = e.what();
    std::replace(what.begin(), what.end(), '\n', ' ');
    return "hyperskin: error: " + what + " (see --help)\n";
  });
  CommonArgs common;
  bool quiet = false, verbose = false;
  // The animation's inputs, for every command that reads one (io/animation.h).
  auto add_inputs = [&](CLI::App* cmd, InputArgs& in) {
    cmd->add_option("inputs", in.inputs,
                    "Pose OBJ files or directories of them (natural order: 2.obj < 10.obj), or one scene file (.fbx, "
                    ".glb, .gltf, .dae, .x, ...), point cache (.pc2, .mdd) or .npy (P x N x 3)")
        ->required()
        ->group(kInputGroup);
    cmd->add_option("--rest", in.source.rest,
                    "Rest pose: an OBJ (default for OBJ and .npy inputs: the first pose), a scene file, or an N x 3 "
                    ".npy; required for point caches, which hold no faces")
        ->group(kInputGroup);
    cmd->add_option("--faces", in.source.faces, "Faces for .npy inputs: an F x 3 .npy of 0-based vertex indices")
        ->group(kInputGroup);
    cmd->add_option("--take", in.source.scene.take,
                    "Scene files: the animation to read, by name or 0-based index (needed when there are several)")
        ->group(kInputGroup);
    cmd->add_option("--frames", in.source.scene.frames,
                    "Scene files: frames A:B or A:B:STEP (frame f at time f / fps; default: every keyframe)")
        ->group(kInputGroup);
    cmd->add_option("--fps", in.source.scene.frames_per_second,
                    "Frame rate: scene files are sampled at this rate (default: at their own keyframes); for other "
                    "inputs, the rate of their frames, for the glTF animation (default 24)")
        ->check(CLI::NonNegativeNumber)
        ->group(kInputGroup);
    cmd->add_option("--mesh", in.source.scene.meshes, "Scene files: read only this mesh (node or mesh name; repeatable)")
        ->group(kInputGroup);
  };
  auto add_verbosity = [&](CLI::App* cmd) {
    cmd->add_flag("-q,--quiet", quiet, "No progress on stderr (warnings and errors still show)")->group(kBasicGroup);
    cmd->add_flag("-v,--verbose", verbose, "A progress line per iteration, not only per stage")->group(kBasicGroup);
  };

  // ---- fit
  FitArgs fit;
  FitOptionFlags flags;
  CLI::App* fit_cmd = cli.add_subcommand("fit", "Fit a rig to an animation and write it to --out");
  add_inputs(fit_cmd, fit.input);
  fit_cmd->get_option("inputs")->required(false);  // or --clip
  fit_cmd->add_option("--clip", fit.clips,
                      "Instead of the inputs: one clip of the character (a folder of poses or any input file); repeat "
                      "for each clip. One weight matrix is fitted to all clips, each with its own transforms; "
                      "transforms.npy holds every clip's poses in the order given, report.json each clip's pose range "
                      "and error, the glTF one animation per clip. The clips share the rest pose (--rest)")
      ->expected(1)  // one path per --clip: what follows is the next input, not more of this clip
      ->allow_extra_args(false)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll)
      ->group(kInputGroup);
  flags.add_group(fit_cmd, OptionGroup::basic, kBasicGroup);
  flags.without_default("handles", "required, unless --target-error chooses it or --weights/--transforms give it");
  flags.add_preset(fit_cmd, kBasicGroup);
  fit_cmd->add_option("--target-error", fit.target_error,
                      "Instead of --handles: the fewest handles whose rig reaches this E_RMS (doubling, then "
                      "bisection; each a full fit; report.json records the search)")
      ->check(CLI::PositiveNumber)
      ->group(kBasicGroup);
  fit_cmd->add_option("--max-handles", fit.max_handles,
                      "With --target-error: the most handles to try (default 0: up to 3P + 1 and N)")
      ->check(CLI::NonNegativeNumber)
      ->group(kBasicGroup);
  fit_cmd->add_option("--weights", fit.weights_from,
                      "Keep these weights and solve only the transforms (a new clip on an existing skin): an N x H "
                      ".npy, or the rig directory of an earlier fit; --rigid applies, -K and --smooth do not; with "
                      "--rigid --skeleton, the rig directory's skeleton is kept too (its bone lengths fixed)")
      ->group(kExistingRigGroup);
  fit_cmd->add_option("--transforms", fit.transforms_from,
                      "Keep these transforms and solve only the weights (a new skin for given bone motion): a "
                      "P x H x 3 x 4 .npy, or the rig directory of an earlier fit; -K and --smooth apply (--rigid "
                      "checks that they are rigid)")
      ->excludes("--weights")
      ->group(kExistingRigGroup);
  fit_cmd->add_option("--lock-handles", fit.lock_handles,
                      "With --transforms: keep only these handles' transforms (0-based, e.g. 0,3 for a root that must "
                      "stay) and solve the others' with the weights; --rigid, -K and --smooth apply")
      ->delimiter(',')
      ->needs("--transforms")
      ->group(kExistingRigGroup);
  fit_cmd->add_option("--time-limit", fit.time_limit,
                      "Seconds; when reached, write the best rig found so far with a warning (default 0: no limit)")
      ->check(CLI::NonNegativeNumber)
      ->group(kBasicGroup);
  add_verbosity(fit_cmd);
  fit_cmd->add_option("-o,--out", fit.out,
                      "Output directory: weights.npy (N x H), transforms.npy (P x H x 3 x 4), skin.txt, report.json")
      ->required()
      ->group(kOutputGroup);
  fit_cmd->add_option("--gltf", fit.gltf,
                      "Also write a glTF 2.0 file with the rest mesh, a skin under one root joint and one keyframe per "
                      "pose: binary for FILE.glb, JSON with FILE.bin beside it for FILE.gltf; needs --rigid and at "
                      "most 8 influences (-K)")
      ->group(kOutputGroup);
  fit_cmd->add_option("--gltf-min-weight", fit.gltf_min_weight,
                      "Weights below this are dropped (and each vertex's others renormalised) before the glTF export; "
                      "the error is measured again after (default 0.001; 0 keeps all)")
      ->check(CLI::Range(0.0, 0.5))
      ->group(kOutputGroup);
  fit_cmd->add_flag("--gltf-no-root", fit.gltf_no_root,
                    "No root joint above the handles' joints in the glTF (the root is then a plain node)")
      ->group(kOutputGroup);
  fit_cmd->add_flag("--report", fit.report,
                    "Also write OUT/report.html: the input and the rig's reconstruction playing side by side in any "
                    "browser, with the error and the weights as colours, plots and a summary (hyperskin report)")
      ->group(kOutputGroup);
  fit_cmd->add_flag("--write-poses", fit.write_poses, "Also write the reconstructed poses to OUT/poses/*.obj")
      ->group(kOutputGroup);
  fit_cmd->add_flag("--force", fit.force, "Replace --out (and --gltf) if they exist")->group(kOutputGroup);
  flags.add_group(fit_cmd, OptionGroup::engine, kEngineGroup);
  flags.add_group(fit_cmd, OptionGroup::solver, kSolverGroup);

  // ---- eval
  EvalArgs eval;
  CLI::App* eval_cmd = cli.add_subcommand("eval", "Measure a rig (fitted, or a known one) against an animation");
  add_inputs(eval_cmd, eval.input);
  eval_cmd->add_option("--rig", eval.rig,
                       "A directory written by 'hyperskin fit', a DMAT rig (weights.dmat and one .Tmat per pose, or "
                       "W.dmat and T.dmat), or a skin.txt file")
      ->required();
  eval_cmd->add_flag("--json", eval.json, "Print the metrics as JSON");
  eval_cmd->add_option("--per-vertex", eval.per_vertex,
                       "Write each vertex's RMS error over the poses, in the input's units, to this .npy (N floats)");
  add_declared(eval_cmd, *find_option("threads"), &common.threads);
  add_verbosity(eval_cmd);

  // ---- report
  ReportArgs report;
  CLI::App* report_cmd = cli.add_subcommand(
      "report",
      "Write a rig and its animation as one HTML page for any browser, offline: both playing side by side, the "
      "error and the weights as colours, plots and a summary");
  add_inputs(report_cmd, report.input);
  report_cmd->add_option("--rig", report.rig,
                         "A directory written by 'hyperskin fit' (its report.json adds the fit's options, times and "
                         "convergence), a DMAT rig or a skin.txt file")
      ->required();
  report_cmd->add_option("-o,--out", report.out, "The .html file to write (default: RIG/report.html)")
      ->group(kOutputGroup);
  report_cmd->add_option("--title", report.title, "The page's title (default: the animation's name)")
      ->group(kOutputGroup);
  report_cmd->add_flag("--force", report.force, "Replace --out if it exists")->group(kOutputGroup);
  add_declared(report_cmd, *find_option("threads"), &common.threads);
  add_verbosity(report_cmd);

  // ---- compress, decompress
  CompressArgs compress;
  CLI::App* compress_cmd = cli.add_subcommand(
      "compress", "Store an animation as a small .hsk file (a quantised rig): the most accurate within a budget of "
                  "bits per vertex per frame, or the smallest that reaches an error");
  add_inputs(compress_cmd, compress.input);
  compress_cmd->add_option("--bpvf", compress.bpvf,
                           "The budget: at most this many bits per vertex per frame (8 x file bytes / (N x P); the "
                           "rest mesh is not counted)")
      ->check(CLI::PositiveNumber)
      ->group(kBasicGroup);
  compress_cmd->add_option("--target-error", compress.target_error,
                           "Instead of --bpvf: the smallest file whose decoded E_RMS is at most this")
      ->check(CLI::PositiveNumber)
      ->group(kBasicGroup);
  compress_cmd->add_option("--max-handles", compress.max_handles,
                           "The most handles to try (default 0: min(3P + 1, N, 256))")
      ->check(CLI::NonNegativeNumber)
      ->group(kBasicGroup);
  add_declared(compress_cmd, *find_option("threads"), &common.threads);
  add_verbosity(compress_cmd);
  compress_cmd->add_option("-o,--out", compress.out, "The .hsk file to write")->group(kOutputGroup);
  compress_cmd->add_option("--sweep", compress.sweep,
                           "Instead: write the rate-distortion curve as CSV (handles, influences, bits, bytes, bpvf, "
                           "E_RMS, KG, whether on the Pareto front)")
      ->group(kOutputGroup);
  compress_cmd->add_option("--sweep-handles", compress.sweep_handles,
                           "The handle counts of --sweep (default 4, 8, 16, ... up to min(3P + 1, N, 256))")
      ->delimiter(',')
      ->check(CLI::PositiveNumber)
      ->group(kOutputGroup);
  compress_cmd->add_flag("--force", compress.force, "Replace --out (and --sweep) if they exist")->group(kOutputGroup);

  DecompressArgs decompress;
  CLI::App* decompress_cmd = cli.add_subcommand(
      "decompress", "Rebuild the poses of a .hsk file from it and the rest mesh, as OUT/NAME.obj in the input's order "
                    "and names; give the original poses too to measure the error again");
  decompress_cmd->add_option("file", decompress.file, "The .hsk file")->required()->group(kInputGroup);
  decompress_cmd->add_option("original", decompress.original,
                             "Optional: the original poses (as for fit), to measure the decoded error against them")
      ->group(kInputGroup);
  decompress_cmd->add_option("--rest", decompress.rest, "The rest mesh the file was made for (OBJ or scene file)")
      ->required()
      ->group(kInputGroup);
  decompress_cmd->add_option("-o,--out", decompress.out, "Output directory for NAME.obj")
      ->required()
      ->group(kOutputGroup);
  decompress_cmd->add_flag("--force", decompress.force, "Replace --out if it exists and is not empty")
      ->group(kOutputGroup);
  add_declared(decompress_cmd, *find_option("threads"), &common.threads);
  add_verbosity(decompress_cmd);

  // ---- convert
  ConvertArgs convert;
  CLI::App* convert_cmd = cli.add_subcommand(
      "convert", "Write any input as the OBJ folder fit reads (OUT/rest.obj, OUT/poses/*.obj), to check or share it");
  add_inputs(convert_cmd, convert.input);
  convert_cmd->add_option("-o,--out", convert.out, "Output directory")->required()->group(kOutputGroup);
  convert_cmd->add_flag("--force", convert.force, "Replace --out if it exists and is not empty")->group(kOutputGroup);
  add_declared(convert_cmd, *find_option("threads"), &common.threads);
  add_verbosity(convert_cmd);

  // ---- example
  ExampleArgs example;
  CLI::App* ex_cmd = cli.add_subcommand("example", "Write a built-in synthetic animation (a tube bent by bones)");
  ex_cmd->add_option("out", example.out, "Directory for rest.obj and poses/*.obj")->required();
  ex_cmd->add_option("--bones", example.synthetic.handles, "Bones that deform the tube")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  ex_cmd->add_option("--poses", example.synthetic.poses, "Poses")->capture_default_str()->check(CLI::Range(1, 10000));
  ex_cmd->add_option("--rings", example.synthetic.rings, "Vertex rings along the tube")
      ->capture_default_str()
      ->check(CLI::Range(2, 1000000));
  ex_cmd->add_option("--segments", example.synthetic.segments, "Vertices around each ring")
      ->capture_default_str()
      ->check(CLI::Range(3, 100000));
  ex_cmd->add_option("--seed", example.synthetic.seed, "Random seed")->capture_default_str();
  ex_cmd->add_option("--noise", example.synthetic.noise, "Gaussian noise on the poses (tube lengths)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  ex_cmd->add_flag("--force", example.force, "Replace OUT if it exists and is not empty");
  add_declared(ex_cmd, *find_option("threads"), &common.threads);
  add_verbosity(ex_cmd);

  try {
    cli.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = cli.exit(e);
    return code == 0 ? kOk : kUsage;
  }
  common.verbosity = quiet ? Verbosity::quiet : verbose ? Verbosity::verbose : Verbosity::normal;
  if (fit_cmd->parsed())
    return run_guarded([&] {
      if (fit.target_error > 0 && flags.given("handles"))
        throw Error(ErrorCode::InvalidArgument, "--handles and --target-error exclude each other");
      if (fit.clips.empty() && fit.input.inputs.empty())
        throw Error(ErrorCode::InvalidArgument, "the animation to fit is required: inputs, or --clip for each clip");
      if (!fit.clips.empty() && !fit.input.inputs.empty())
        throw Error(ErrorCode::InvalidArgument, "give the clips as --clip PATH each, without other inputs");
      if (fit.clips.size() == 1)
        throw Error(ErrorCode::InvalidArgument, "--clip is for several clips (one clip is just the input)");
      const bool kept = !fit.weights_from.empty() || !fit.transforms_from.empty();
      if (kept && fit.target_error > 0)
        throw Error(ErrorCode::InvalidArgument, std::string(fit.weights_from.empty() ? "--transforms" : "--weights") +
                                                    " and --target-error exclude each other (the rig's H is given)");
      if (fit.target_error == 0 && !kept && !flags.given("handles"))
        throw Error(ErrorCode::InvalidArgument,
                    "--handles is required (or --target-error E, to choose it, or --weights/--transforms, which give "
                    "it)");
      fit.handles_given = flags.given("handles");
      fit.options = flags.options();
      fit.preset = flags.preset();
      fit.command_line = command_line(argc, argv);
      return run_fit(fit, common);
    });
  if (eval_cmd->parsed()) return run_eval(eval, common);
  if (convert_cmd->parsed()) return run_convert(convert, common);
  if (report_cmd->parsed()) return run_report(report, common);
  if (compress_cmd->parsed()) return run_compress(compress, common);
  if (decompress_cmd->parsed()) return run_decompress(decompress, common);
  return run_example(example, common);
}
