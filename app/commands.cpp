#include "commands.h"

#include <hyperskin/io/gltf.h>
#include <hyperskin/io/npy.h>
#include <hyperskin/io/obj.h>
#include <hyperskin/io/skin_txt.h>
#include <hyperskin/metrics.h>
#include <hyperskin/skinning.h>
#include <omp.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>

namespace fs = std::filesystem;
using nlohmann::json;

namespace hyperskin::app {
namespace {

std::atomic<bool> g_interrupted{false};
struct Interrupted {};

void on_sigint(int) { g_interrupted = true; }

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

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

/// Runs body, turning every failure into a one-line message on stderr and an exit code.
template <class Body>
int guarded(Body&& body) {
  std::signal(SIGINT, on_sigint);
  // A file-size limit (ulimit -f) must fail the write with an error we report, not kill the process.
  std::signal(SIGXFSZ, SIG_IGN);
  try {
    return body();
  } catch (const Interrupted&) {
    std::fprintf(stderr, "hyperskin: interrupted; no output was written\n");
    return kInterrupted;
  } catch (const Error& e) {
    std::fprintf(stderr, "hyperskin: error: %s\n", e.what());
    return exit_code_of(e.code());
  } catch (const fs::filesystem_error& e) {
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

void set_threads(const CommonArgs& common) {
  if (common.threads > 0) omp_set_num_threads(common.threads);
}

/// An output directory that appears only when complete: files go into a hidden sibling, renamed into place by
/// commit(). Destroying it uncommitted removes the partial files.
class StagedDirectory {
 public:
  StagedDirectory(const std::string& target, bool force, const std::vector<std::string>& inputs) : target_(target) {
    if (target_.empty()) throw Error(ErrorCode::InvalidArgument, "--out: no output directory given");
    // "rig/" names the directory rig: without this its parent would be rig itself, and the staging directory would
    // go inside the target, which commit() then cannot rename.
    while (!target_.has_filename() && target_.has_relative_path()) target_ = target_.parent_path();
    std::error_code ec;
    if (fs::exists(target_, ec)) {
      if (!fs::is_directory(target_, ec))
        throw Error(ErrorCode::Io, "--out " + target + ": exists and is not a directory");
      if (!fs::is_empty(target_, ec) && !force)
        throw Error(ErrorCode::Io,
                    "--out " + target + ": directory exists and is not empty (use --force to replace it)");
    }
    // Never replace a directory that holds an input.
    const fs::path canonical_target = fs::weakly_canonical(fs::absolute(target_), ec);
    for (const auto& in : inputs) {
      const fs::path p = fs::weakly_canonical(fs::absolute(in), ec);
      auto [t, q] = std::mismatch(canonical_target.begin(), canonical_target.end(), p.begin(), p.end());
      if (t == canonical_target.end())
        throw Error(ErrorCode::InvalidArgument, "--out " + target + ": would overwrite the input " + in);
    }
    fs::path parent = fs::absolute(target_).parent_path();
    // The parent directories that do not exist yet are created now, and removed again if no output is committed.
    for (fs::path p = parent; !p.empty() && !fs::exists(p, ec) && !ec; p = p.parent_path()) {
      created_parent_ = p;
      if (p == p.root_path()) break;
    }
    fs::create_directories(parent, ec);
    staging_ = parent / ("." + fs::absolute(target_).filename().string() + ".partial-" + std::to_string(getpid()));
    fs::remove_all(staging_, ec);
    if (!fs::create_directory(staging_, ec)) {
      const std::string why = ec.message();
      remove_created_parents();
      throw Error(ErrorCode::Io,
                  "--out " + target + ": cannot create a directory in " + parent.string() + " (" + why + ")");
    }
  }
  ~StagedDirectory() {
    std::error_code ec;
    if (committed_) return;
    fs::remove_all(staging_, ec);
    remove_created_parents();
  }
  StagedDirectory(const StagedDirectory&) = delete;
  StagedDirectory& operator=(const StagedDirectory&) = delete;

  std::string file(const std::string& name) const { return (staging_ / name).string(); }

  /// A message about a file in the staging directory, with the path the user asked for instead.
  std::string as_target(std::string message) const {
    const std::string staged = staging_.string(), target = target_.string();
    for (size_t at = message.find(staged); at != std::string::npos; at = message.find(staged, at + target.size()))
      message.replace(at, staged.size(), target);
    return message;
  }

  void commit() {
    std::error_code ec;
    fs::path old;
    if (fs::exists(target_, ec)) {
      old = staging_;
      old += ".old";
      fs::rename(target_, old, ec);
      if (ec) throw Error(ErrorCode::Io, "--out " + target_.string() + ": cannot replace it (" + ec.message() + ")");
    }
    fs::rename(staging_, target_, ec);
    if (ec) {
      if (!old.empty()) fs::rename(old, target_, ec);
      throw Error(ErrorCode::Io, "--out " + target_.string() + ": cannot move the result into place");
    }
    committed_ = true;
    if (!old.empty()) fs::remove_all(old, ec);
  }

 private:
  /// Removes the parent directories that the constructor created, from the innermost up, while they are empty.
  void remove_created_parents() const {
    if (created_parent_.empty()) return;
    std::error_code ec;
    for (fs::path p = staging_.parent_path(); fs::remove(p, ec) && p != created_parent_; p = p.parent_path()) {
    }
  }

  fs::path target_, staging_;
  fs::path created_parent_;  ///< the outermost parent directory created by the constructor; empty if none
  bool committed_ = false;
};

/// A single output file that appears only when complete: written to a hidden sibling, renamed by commit().
class StagedFile {
 public:
  StagedFile(const std::string& option, const std::string& target, bool force, const std::vector<std::string>& inputs)
      : target_(target) {
    std::error_code ec;
    if (fs::is_directory(target_, ec)) throw Error(ErrorCode::Io, option + " " + target + ": is a directory");
    if (fs::exists(target_, ec) && !force)
      throw Error(ErrorCode::Io, option + " " + target + ": exists (use --force to replace it)");
    for (const auto& in : inputs)
      if (fs::equivalent(target_, in, ec))
        throw Error(ErrorCode::InvalidArgument, option + " " + target + ": would overwrite the input " + in);
    const fs::path parent = fs::absolute(target_).parent_path();
    if (!fs::is_directory(parent, ec))
      throw Error(ErrorCode::Io, option + " " + target + ": the directory " + parent.string() + " does not exist");
    staging_ = parent / ("." + fs::absolute(target_).filename().string() + ".partial-" + std::to_string(getpid()));
  }
  ~StagedFile() {
    std::error_code ec;
    if (!committed_) fs::remove(staging_, ec);
  }
  StagedFile(const StagedFile&) = delete;
  StagedFile& operator=(const StagedFile&) = delete;

  std::string path() const { return staging_.string(); }
  void commit() {
    std::error_code ec;
    fs::rename(staging_, target_, ec);
    if (ec) throw Error(ErrorCode::Io, target_.string() + ": cannot move the result into place (" + ec.message() + ")");
    committed_ = true;
  }

 private:
  fs::path target_, staging_;
  bool committed_ = false;
};

/// Progress printer for the library's callback; throws Interrupted on Ctrl-C, and asks the library to stop (it then
/// returns its best result so far) once `deadline` has passed, setting `timed_out`.
ProgressCallback make_progress(bool quiet, std::chrono::steady_clock::time_point deadline, bool* timed_out) {
  return [=](const Progress& p) {
    if (g_interrupted) throw Interrupted{};
    if (timed_out && std::chrono::steady_clock::now() > deadline) {
      *timed_out = true;
      return false;
    }
    if (quiet) return true;
    if (p.error >= 0)
      std::fprintf(stderr, "[%-17s] %-44s E_RMS %-10.5g %7.2f s\n", p.stage.c_str(), p.message.c_str(), p.error,
                   p.seconds);
    else
      std::fprintf(stderr, "[%-17s] %-55s %7.2f s\n", p.stage.c_str(), p.message.c_str(), p.seconds);
    return true;
  };
}

/// Row-major P x H x 3 x 4 copy of the rig's transforms (the layout of transforms.npy).
std::vector<double> transforms_pj34(const Rig& rig) {
  const int P = rig.num_poses(), H = rig.num_handles();
  std::vector<double> out(static_cast<size_t>(P) * H * 12);
  for (int p = 0; p < P; ++p)
    for (int j = 0; j < H; ++j)
      for (int e = 0; e < 12; ++e) out[(static_cast<size_t>(p) * H + j) * 12 + e] = rig.transforms(12 * p + e, j);
  return out;
}

json metrics_json(const Metrics& m, const Rig& rig, int n, int P) {
  const WeightStats w = weight_stats(rig.weights);
  return {{"e_rms", m.e_rms},
          {"kg_error", m.kg_error},
          {"max_distance_over_diagonal", m.max_distance},
          {"mean_distance_over_diagonal", m.mean_distance},
          {"rest_diagonal", m.diagonal},
          {"bpvf", bits_per_vertex_frame(n, P, rig.num_handles())},
          {"weights",
           {{"min", w.min},
            {"max", w.max},
            {"max_row_sum_error", w.max_row_sum_error},
            {"mean_nonzeros", w.mean_nonzeros},
            {"max_nonzeros", w.max_nonzeros},
            {"mean_above_0.1", w.mean_above_tenth}}}};
}

void write_text(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary);
  f << text;
  f.close();
  if (!f) throw Error(ErrorCode::Io, path + ": cannot write");
}

}  // namespace

int run_fit(const FitArgs& args, const CommonArgs& common) {
  return guarded([&] {
    set_threads(common);
    const auto started = std::chrono::steady_clock::now();
    std::vector<std::string> inputs = args.poses;
    if (!args.rest.empty()) inputs.push_back(args.rest);
    FitOptions options = args.options;
    if (args.no_refine) options.refine.max_iterations = 0;
    const RefineOptions& refine = options.refine;
    // Checked here too (fit() checks it after reading the input), so that no other message about H comes first.
    if (options.handles < 1)
      throw Error(ErrorCode::InvalidArgument,
                  "--handles must be at least 1 (got " + std::to_string(options.handles) + ")");
    if (args.no_refine && (refine.rigid || refine.max_influences > 0 || refine.solve_rest || refine.smoothness > 0))
      throw Error(ErrorCode::InvalidArgument,
                  "--rigid, --max-influences, --smooth and --solve-rest are part of the refinement; drop --no-refine");
    if (refine.max_influences > options.handles)
      throw Error(ErrorCode::InvalidArgument, "--max-influences " + std::to_string(refine.max_influences) +
                                                  " is more than --handles " + std::to_string(options.handles));
    if (!args.gltf.empty()) {
      if (!refine.rigid)
        throw Error(ErrorCode::InvalidArgument,
                    "--gltf needs --rigid: glTF animation has only rotation, translation and scale per joint, so it "
                    "cannot play the sheared affine transforms of a default fit");
      const int limit = io::kGltfMaxInfluences;
      const int effective = refine.max_influences > 0 ? refine.max_influences : options.handles;
      if (effective > limit)
        throw Error(ErrorCode::InvalidArgument,
                    "--gltf takes at most " + std::to_string(limit) + " influences per vertex (JOINTS_0 and " +
                        "JOINTS_1); add --max-influences 4 (what most engines use) or up to " + std::to_string(limit));
    }
    StagedDirectory out(args.out, args.force, inputs);  // fails now, not after the fit, if --out is unusable
    std::unique_ptr<StagedFile> glb;
    if (!args.gltf.empty()) glb = std::make_unique<StagedFile>("--gltf", args.gltf, args.force, inputs);

    auto t = std::chrono::steady_clock::now();
    std::vector<std::string> read_warnings;
    const Animation animation = io::read_animation(args.rest, args.poses, &read_warnings);
    const double seconds_read = seconds_since(t);
    const int n = animation.num_vertices(), P = animation.num_poses();
    if (!common.quiet)
      std::fprintf(stderr, "[read             ] %d vertices, %d faces, %d poses, %d handles %20.2f s\n", n,
                   static_cast<int>(animation.faces.rows()), P, args.options.handles, seconds_read);

    bool timed_out = false;
    const auto deadline = started + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                        std::chrono::duration<double>(args.time_limit));
    FitResult result =
        fit(animation, options, make_progress(common.quiet, deadline, args.time_limit > 0 ? &timed_out : nullptr));
    if (timed_out)
      result.warnings.push_back("--time-limit " + std::to_string(args.time_limit) +
                                " s reached: wrote the best rig found so far (E_RMS " +
                                std::to_string(result.metrics.e_rms) + ")");
    result.warnings.insert(result.warnings.begin(), read_warnings.begin(), read_warnings.end());
    for (const auto& w : result.warnings) std::fprintf(stderr, "hyperskin: warning: %s\n", w.c_str());
    const Rig& rig = result.rig;

    t = std::chrono::steady_clock::now();
    try {
      const int H = rig.num_handles();
      io::write_npy(out.file("weights.npy"), {n, H}, Eigen::MatrixXd(rig.weights.transpose()).data());  // row-major
      io::write_npy(out.file("transforms.npy"), {P, H, 3, 4}, transforms_pj34(rig).data());
      if (rig.rest.size() > 0)
        io::write_npy(out.file("rest.npy"), {n, 3}, Eigen::MatrixXd(rig.rest.transpose()).data());  // row-major
      if (glb) io::write_gltf(glb->path(), animation, rig);
      io::write_skin_txt(out.file("skin.txt"), rig,
                         {"hyperskin " + std::string(HYPERSKIN_VERSION) + " (Hyperspectral Inverse Skinning)",
                          "Running time: " + std::to_string(seconds_since(started) / 60.0) + " (m)",
                          "E_RMS: " + std::to_string(result.metrics.e_rms)});
      if (args.write_poses) {
        const Eigen::MatrixXd poses = skin(rig.rest_or(animation.rest), rig);
        fs::create_directory(out.file("poses"));
        for (int p = 0; p < P; ++p)
          io::write_obj(out.file("poses/" + animation.pose_names[p] + ".obj"), poses.middleRows(3 * p, 3).transpose(),
                        animation.faces);
      }
      const double seconds_write = seconds_since(t);

      const FitOptions& o = options;
      json report = {{"hyperskin_version", HYPERSKIN_VERSION},
                     {"inputs",
                      {{"rest", args.rest.empty() ? "(first pose)" : args.rest},
                       {"poses", args.poses},
                       {"vertices", n},
                       {"faces", animation.faces.rows()},
                       {"pose_count", P},
                       {"first_pose", animation.pose_names.front()},
                       {"last_pose", animation.pose_names.back()}}},
                     {"parameters",
                      {{"handles", o.handles},
                       {"time_limit", args.time_limit},
                       {"threads", omp_get_max_threads()},
                       {"vertex_transforms",
                        {{"normal_weight", o.vertex_transforms.normal_weight},
                         {"isolated_neighbors", o.vertex_transforms.isolated_neighbors}}},
                       {"closest_flat",
                        {{"start_fraction", o.closest_flat.start_fraction},
                         {"start_trial_iterations", o.closest_flat.start_trial_iterations},
                         {"max_iterations", o.closest_flat.max_iterations},
                         {"relative_tolerance", o.closest_flat.relative_tolerance},
                         {"tolerance_window", o.closest_flat.tolerance_window},
                         {"weight_by_min_singular", o.closest_flat.weight_by_min_singular},
                         {"unweighted_finish", o.closest_flat.unweighted_finish},
                         {"normalize_columns", o.closest_flat.normalize_columns},
                         {"extrapolate", o.closest_flat.extrapolate},
                         {"anderson_depth", o.closest_flat.anderson_depth},
                         {"lbfgs_memory", o.closest_flat.lbfgs_memory},
                         {"subsample_vertices", o.closest_flat.subsample_vertices}}},
                       {"simplex",
                        {{"max_sweeps", o.simplex.max_sweeps},
                         {"relative_tolerance", o.simplex.relative_tolerance},
                         {"working_set", o.simplex.working_set},
                         {"joint_steps", o.simplex.joint_steps},
                         {"joint_max_handles", o.simplex.joint_max_handles},
                         {"dense_lp", o.simplex.dense_lp},
                         {"subsample_points", o.simplex.subsample_points}}},
                       {"refine",
                        {{"max_iterations", o.refine.max_iterations},
                         {"relative_tolerance", o.refine.relative_tolerance},
                         {"max_influences", o.refine.max_influences},
                         {"rigid", o.refine.rigid},
                         {"smoothness", o.refine.smoothness},
                         {"solve_rest", o.refine.solve_rest}}}}},
                     {"seconds",
                      {{"read", seconds_read},
                       {"vertex_transforms", result.seconds_vertex_transforms},
                       {"closest_flat", result.seconds_closest_flat},
                       {"simplex", result.seconds_simplex},
                       {"refine", result.seconds_refine},
                       {"write", seconds_write},
                       {"total", seconds_since(started)}}},
                     {"closest_flat",
                      {{"iterations", result.flat_iterations},
                       {"coarse_iterations", result.flat_coarse_iterations},
                       {"start_fraction_used", result.start_fraction},
                       {"e_rms", result.flat_e_rms},
                       {"e_rms_history", result.flat_history}}},
                     {"simplex", {{"sweeps", result.simplex_sweeps}}},
                     {"refine",
                      {{"iterations", result.refine_iterations},
                       {"e_rms_before", result.unrefined_metrics.e_rms},
                       {"e_rms_after", result.metrics.e_rms},
                       {"max_influences", o.refine.max_influences},
                       {"rigid", o.refine.rigid},
                       {"solved_rest", rig.rest.size() > 0},
                       {"objective_history", result.refine_history},
                       {"placement_objective_history", result.refine_placement_history}}},
                     {"stopped_early", result.stopped_early},
                     {"warnings", result.warnings},
                     {"metrics", metrics_json(result.metrics, rig, n, P)}};
      write_text(out.file("report.json"), report.dump(2) + "\n");
    } catch (const Error& e) {  // name the files as the user will know them, not by their staging path
      throw Error(e.code(), out.as_target(e.what()));
    }
    out.commit();
    if (glb) glb->commit();
    if (!common.quiet)
      std::fprintf(stderr, "[done             ] E_RMS %.5g  KG %.4g  max %.3g·d  -> %s  (%.2f s total)\n",
                   result.metrics.e_rms, result.metrics.kg_error, result.metrics.max_distance, args.out.c_str(),
                   seconds_since(started));
    return static_cast<int>(kOk);
  });
}

int run_eval(const EvalArgs& args, const CommonArgs& common) {
  return guarded([&] {
    set_threads(common);
    const Animation animation = io::read_animation(args.rest, args.poses);
    const int n = animation.num_vertices(), P = animation.num_poses();
    const std::string wpath = (fs::path(args.rig) / "weights.npy").string();
    const std::string tpath = (fs::path(args.rig) / "transforms.npy").string();
    const io::NpyArray w = io::read_npy(wpath), t = io::read_npy(tpath);
    if (w.shape.size() != 2 || w.shape[0] != n)
      throw Error(ErrorCode::InvalidInput, wpath + ": expected an N by H array with N = " + std::to_string(n));
    const int H = static_cast<int>(w.shape[1]);
    if (t.shape != std::vector<std::int64_t>{P, H, 3, 4})
      throw Error(ErrorCode::InvalidInput, tpath + ": expected shape (" + std::to_string(P) + ", " + std::to_string(H) +
                                               ", 3, 4) to match the poses and weights");
    Rig rig;
    rig.weights = Eigen::Map<const Eigen::Matrix<double, -1, -1, Eigen::RowMajor>>(w.data.data(), n, H);
    rig.transforms.resize(12 * P, H);
    for (int p = 0; p < P; ++p)
      for (int j = 0; j < H; ++j)
        for (int e = 0; e < 12; ++e) rig.transforms(12 * p + e, j) = t.data[(static_cast<size_t>(p) * H + j) * 12 + e];
    const std::string rpath = (fs::path(args.rig) / "rest.npy").string();
    if (fs::exists(rpath)) {  // a rig fitted with --solve-rest carries its own rest positions
      const io::NpyArray r = io::read_npy(rpath);
      if (r.shape != std::vector<std::int64_t>{n, 3})
        throw Error(ErrorCode::InvalidInput, rpath + ": expected shape (" + std::to_string(n) + ", 3)");
      rig.rest = Eigen::Map<const Eigen::Matrix<double, -1, -1, Eigen::RowMajor>>(r.data.data(), n, 3);
    }
    const Metrics m = compare_animations(animation.rest, animation.poses, skin(rig.rest_or(animation.rest), rig));
    const json j = metrics_json(m, rig, n, P);
    if (args.json) {
      std::printf("%s\n", j.dump(2).c_str());
    } else {
      const WeightStats ws = weight_stats(rig.weights);
      std::printf("vertices %d  poses %d  handles %d\n", n, P, H);
      std::printf("E_RMS            %.6g\n", m.e_rms);
      std::printf("KG error         %.6g %%\n", m.kg_error);
      std::printf("max distance     %.6g · diagonal\n", m.max_distance);
      std::printf("mean distance    %.6g · diagonal\n", m.mean_distance);
      std::printf("bpvf             %.6g\n", bits_per_vertex_frame(n, P, H));
      std::printf("weights          min %.3g  max %.3g  |row sum − 1| ≤ %.3g  non-zeros/vertex %.2f (max %d)\n", ws.min,
                  ws.max, ws.max_row_sum_error, ws.mean_nonzeros, ws.max_nonzeros);
    }
    return static_cast<int>(kOk);
  });
}

int run_example(const ExampleArgs& args, const CommonArgs& common) {
  return guarded([&] {
    set_threads(common);
    StagedDirectory out(args.out, args.force, {});
    const SyntheticAnimation s = make_synthetic_animation(args.synthetic);
    const Animation& a = s.animation;
    io::write_obj(out.file("rest.obj"), a.rest, a.faces);
    fs::create_directory(out.file("poses"));
    for (int p = 0; p < a.num_poses(); ++p)
      io::write_obj(out.file("poses/" + a.pose_names[p] + ".obj"), a.pose(p), a.faces);
    out.commit();
    if (!common.quiet)
      std::fprintf(stderr, "wrote a synthetic tube: %d vertices, %d poses, made by %d bones, to %s/{rest.obj,poses/}\n",
                   a.num_vertices(), a.num_poses(), args.synthetic.handles, args.out.c_str());
    return static_cast<int>(kOk);
  });
}

}  // namespace hyperskin::app
