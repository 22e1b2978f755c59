// hyperskin: inverse linear blend skinning from mesh animations (the command-line front end).
// Parses arguments and hands over to commands.cpp; every default shown in --help comes from the options structs.
#include <CLI/CLI.hpp>
#include <algorithm>

#include "commands.h"

using namespace hyperskin;
using namespace hyperskin::app;

int main(int argc, char** argv) {
  CLI::App cli{"hyperskin " HYPERSKIN_VERSION
               ": inverse linear blend skinning (Hyperspectral Inverse Skinning, Liu et al. 2020).\n"
               "Finds H handles, per-vertex weights and one 3x4 transform per handle per pose that reproduce a\n"
               "mesh animation by linear blend skinning.\n\n"
               "Exit codes: 0 ok, 2 bad option, 3 bad input file, 4 cannot read/write, 5 solver failure, 130 Ctrl-C."};
  cli.require_subcommand(1);
  // Errors in the arguments look like every other error: one line, naming the option (README, "Exit codes").
  cli.failure_message([](const CLI::App*, const CLI::Error& e) {
    std::string what = e.what();
    std::replace(what.begin(), what.end(), '\n', ' ');
    return "hyperskin: error: " + what + " (see --help)\n";
  });
  CommonArgs common;
  // Every command takes these, so that each command's --help lists them.
  auto add_common = [&](CLI::App* cmd) {
    cmd->add_option("--threads", common.threads, "Threads to use (0 = all cores)")->capture_default_str();
    cmd->add_flag("-q,--quiet", common.quiet, "No progress output on stderr");
  };

  // ---- fit
  FitArgs fit;
  CLI::App* fit_cmd = cli.add_subcommand("fit", "Fit a rig to an animation and write it to --out");
  add_common(fit_cmd);
  fit_cmd->add_option("poses", fit.poses, "Pose OBJ files, or directories of them (natural order: 2.obj < 10.obj)")
      ->required();
  fit_cmd->add_option("--rest", fit.rest, "Rest-pose OBJ (default: the first pose is the rest pose)");
  fit_cmd->add_option("-H,--handles", fit.options.handles, "Number of handles H (≥ 1)")->required();
  fit_cmd
      ->add_option("-o,--out", fit.out,
                   "Output directory: weights.npy (N x H), transforms.npy (P x H x 3 x 4), skin.txt, report.json")
      ->required();
  fit_cmd->add_flag("--write-poses", fit.write_poses, "Also write the reconstructed poses to OUT/poses/*.obj");
  fit_cmd->add_flag("--force", fit.force, "Replace --out if it exists and is not empty");
  fit_cmd
      ->add_option("--time-limit", fit.time_limit,
                   "Seconds; when reached, write the best rig found so far with a warning (0 = no limit)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  auto& vt = fit.options.vertex_transforms;
  fit_cmd
      ->add_option("--normal-weight", vt.normal_weight,
                   "Step 1: weight of the virtual points along the normal (0 = plain one-ring, as the authors)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  fit_cmd->add_option("--isolated-neighbors", vt.isolated_neighbors, "Step 1: neighbours of vertices in no face")
      ->capture_default_str()
      ->check(CLI::Range(3, 64));
  auto& cf = fit.options.closest_flat;
  fit_cmd
      ->add_option("--start-fraction", cf.start_fraction,
                   "Step 2: fraction of best-fitted vertices for the PCA start (0 = try several, keep the best)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  fit_cmd->add_option("--start-trials", cf.start_trial_iterations, "Step 2: iterations run from each candidate start")
      ->capture_default_str()
      ->check(CLI::Range(0, 100));
  fit_cmd->add_option("--flat-max-iters", cf.max_iterations, "Step 2: most iterations")
      ->capture_default_str()
      ->check(CLI::Range(0, 100000));
  fit_cmd
      ->add_option("--flat-tol", cf.relative_tolerance,
                   "Step 2: stop when the energy falls by less than this fraction over --flat-window iterations")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  fit_cmd->add_option("--flat-window", cf.tolerance_window, "Step 2: see --flat-tol")
      ->capture_default_str()
      ->check(CLI::Range(1, 100));
  fit_cmd->add_flag("--ssv-weight", cf.weight_by_min_singular,
                    "Step 2: weight vertices by the smallest singular value of their system (the authors' default)");
  fit_cmd->add_flag("!--no-unweighted-finish", cf.unweighted_finish,
                    "Step 2: stop after the weighted phase (the authors' energy) instead of finishing unweighted");
  fit_cmd
      ->add_option("--flat-coarse", cf.subsample_vertices,
                   "Step 2: with more than twice this many vertices, converge on a subset of at least this many "
                   "first (N/10 on large meshes, more with few poses), then finish on all (0 = off)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  fit_cmd
      ->add_option("--lbfgs", cf.lbfgs_memory,
                   "Step 2: L-BFGS over this many past iterations (0 = the paper's alternation of local and global "
                   "steps, with --no-extrapolate and --anderson; the --ssv-weight phase always alternates)")
      ->capture_default_str()
      ->check(CLI::Range(0, 100));
  fit_cmd->add_flag("!--no-extrapolate", cf.extrapolate,
                    "Step 2 with --lbfgs 0: plain alternation, no extrapolated steps");
  fit_cmd
      ->add_option("--anderson", cf.anderson_depth,
                   "Step 2 with --lbfgs 0: Anderson acceleration over this many past iterations instead of the "
                   "extrapolation (0 = off)")
      ->capture_default_str()
      ->check(CLI::Range(0, 50));
  fit_cmd->add_flag("!--no-normalize", cf.normalize_columns,
                    "Step 2: do not re-normalise the flat's points after each global step");
  auto& sx = fit.options.simplex;
  fit_cmd->add_option("--simplex-max-sweeps", sx.max_sweeps, "Step 3: most sweeps of the row LPs")
      ->capture_default_str()
      ->check(CLI::Range(0, 100000));
  fit_cmd
      ->add_option("--simplex-tol", sx.relative_tolerance,
                   "Step 3: stop when a sweep shrinks the volume by less than this fraction")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  fit_cmd
      ->add_option("--simplex-coarse", sx.subsample_points,
                   "Step 3: with more than twice this many vertices, start from the simplex of a subset of at least "
                   "this many (N/10 on large meshes; 0 = off)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  fit_cmd->add_flag("!--simplex-clp", sx.dense_lp,
                    "Step 3: solve the row LPs with COIN-OR Clp instead of the built-in dense dual simplex (slower; "
                    "Clp is also the fallback wherever the dense solver fails)");
  fit_cmd
      ->add_option("--simplex-joint-steps", sx.joint_steps,
                   "Step 3: most joint LP steps over all facets after the sweeps (0 = none)")
      ->capture_default_str()
      ->check(CLI::Range(0, 100000));
  fit_cmd
      ->add_option("--simplex-joint-max-handles", sx.joint_max_handles,
                   "Step 3: the joint steps run only for H up to this (each costs seconds at H = 30)")
      ->capture_default_str()
      ->check(CLI::Range(2, 1000000));

  auto& rf = fit.options.refine;
  fit_cmd
      ->add_option("--refine-iters", rf.max_iterations,
                   "Refinement: most passes after Step 3 (alternating exact solves of transforms, weights, and with "
                   "--solve-rest the rest positions)")
      ->capture_default_str()
      ->check(CLI::Range(0, 100000));
  fit_cmd->add_flag("--no-refine", fit.no_refine, "Refinement: off (the paper's rig: Step 3's simplex as it is)");
  fit_cmd
      ->add_option("--refine-tol", rf.relative_tolerance,
                   "Refinement: stop when a pass lowers the error by less than this fraction")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.999999));
  fit_cmd
      ->add_option("-K,--max-influences", rf.max_influences,
                   "At most K non-zero weights per vertex (game engines take 4 or 8; 0 = no limit)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  fit_cmd->add_flag("--rigid", rf.rigid,
                    "Every handle transform a rotation + translation in every pose (required by --gltf)");
  fit_cmd
      ->add_option("--smooth", rf.smoothness,
                   "Weight of the Laplacian smoothness of the weights over the mesh edges (1 = a weight jump of 1 "
                   "across an edge costs an E_RMS of 1 at a vertex; try 10 to 1000)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  fit_cmd->add_flag("--solve-rest", rf.solve_rest,
                    "Re-estimate the rest positions too; the rig then carries its own rest.npy (N x 3)");
  fit_cmd->add_option("--gltf", fit.gltf,
                      "Also write a binary glTF 2.0 file (.glb) with the rest mesh, a skin and one keyframe per pose; "
                      "needs --rigid and at most 8 influences (-K)");

  // ---- eval
  EvalArgs eval;
  CLI::App* eval_cmd = cli.add_subcommand("eval", "Measure a rig (weights.npy, transforms.npy) against an animation");
  add_common(eval_cmd);
  eval_cmd->add_option("poses", eval.poses, "Pose OBJ files or directories")->required();
  eval_cmd->add_option("--rest", eval.rest, "Rest-pose OBJ (default: the first pose)");
  eval_cmd->add_option("--rig", eval.rig, "Directory written by 'hyperskin fit'")->required();
  eval_cmd->add_flag("--json", eval.json, "Print the metrics as JSON");

  // ---- example
  ExampleArgs example;
  CLI::App* ex_cmd = cli.add_subcommand("example", "Write a built-in synthetic animation (a tube bent by bones)");
  add_common(ex_cmd);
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

  try {
    cli.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = cli.exit(e);
    return code == 0 ? kOk : kUsage;
  }
  if (fit_cmd->parsed()) return run_fit(fit, common);
  if (eval_cmd->parsed()) return run_eval(eval, common);
  return run_example(example, common);
}
