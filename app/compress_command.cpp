// hyperskin compress and decompress: an animation as a .hsk file within a budget or an error (io/compress.h), and
// back to OBJ poses.
#include <hyperskin/io/compress.h>
#include <hyperskin/io/obj.h>
#include <hyperskin/io/scene.h>
#include <hyperskin/io/staging.h>
#include <hyperskin/metrics.h>
#include <hyperskin/skinning.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "command_util.h"
#include "commands.h"

namespace fs = std::filesystem;

namespace hyperskin::app {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

std::string seconds_text(double seconds) {
  char text[32];
  std::snprintf(text, sizeof text, "%.1f s", seconds);
  return text;
}

/// "123.4 kB" style sizes, decimal as the file managers show them.
std::string size_text(size_t bytes) {
  char text[32];
  if (bytes < 10000) std::snprintf(text, sizeof text, "%zu bytes", bytes);
  else if (bytes < 10000000) std::snprintf(text, sizeof text, "%.1f kB", bytes / 1e3);
  else std::snprintf(text, sizeof text, "%.1f MB", bytes / 1e6);
  return text;
}

void write_sweep(const std::string& path, const std::vector<io::CompressTrial>& trials) {
  const std::vector<bool> front = io::pareto_front(trials);
  std::ofstream out(path);
  out << "handles,influences,weight_bits,transform_bits,bytes,bpvf,e_rms,kg_error,pareto,fit_seconds\n";
  char line[256];
  for (size_t k = 0; k < trials.size(); ++k) {
    const io::CompressTrial& t = trials[k];
    std::snprintf(line, sizeof line, "%d,%d,%d,%d,%zu,%.6g,%.6g,%.6g,%d,%.3f\n", t.handles, t.influences,
                  t.weight_bits, t.transform_bits, t.bytes, t.bpvf, t.e_rms, t.kg_error, front[k] ? 1 : 0, t.seconds);
    out << line;
  }
  out.close();
  if (!out) throw Error(ErrorCode::Io, path + ": cannot write");
}

}  // namespace

int run_compress(const CompressArgs& args, const CommonArgs& common) {
  return run_guarded([&] {
    const auto started = std::chrono::steady_clock::now();
    const int modes = (args.bpvf > 0) + (args.target_error > 0) + !args.sweep.empty();
    if (modes != 1)
      throw Error(ErrorCode::InvalidArgument, "give one of --bpvf B, --target-error E and --sweep FILE.csv");
    if (args.sweep.empty() && args.out.empty())
      throw Error(ErrorCode::InvalidArgument, "--out FILE.hsk is required with --bpvf and --target-error");
    const std::vector<std::string> inputs = input_files(args.input);
    std::unique_ptr<io::StagedFile> out;
    if (!args.out.empty()) out = std::make_unique<io::StagedFile>("--out", args.out, args.force, inputs);
    std::unique_ptr<io::StagedFile> sweep;
    if (!args.sweep.empty()) sweep = std::make_unique<io::StagedFile>("--sweep", args.sweep, args.force, inputs);

    ProgressPrinter printer(common.verbosity, isatty(STDERR_FILENO));
    std::vector<std::string> warnings;
    auto t = std::chrono::steady_clock::now();
    const Animation animation = io::read_animation(args.input.inputs, args.input.source, &warnings);
    const int n = animation.num_vertices(), P = animation.num_poses();
    printer.stage("read", std::to_string(n) + " vertices, " + std::to_string(P) + " poses", -1, seconds_since(t));
    for (const std::string& w : warnings) printer.line("hyperskin: warning: " + w);
    FitOptions fit_options;
    fit_options.threads = common.threads;
    const ProgressCallback callback = printer.callback({}, nullptr);

    if (sweep) {
      std::vector<int> counts = args.sweep_handles;
      if (counts.empty())
        for (int H = 4; H <= std::min({3 * P + 1, n, 256}); H *= 2) counts.push_back(H);
      const std::vector<io::CompressTrial> trials = io::rate_distortion_sweep(animation, counts, fit_options, callback);
      write_sweep(sweep->path(), trials);
      sweep->commit();
      if (common.verbosity != Verbosity::quiet)
        printer.line("hyperskin: wrote " + args.sweep + ": " + std::to_string(trials.size()) + " points of " +
                     std::to_string(counts.size()) + " handle counts in " + seconds_text(seconds_since(started)));
      return static_cast<int>(kOk);
    }

    io::CompressOptions options;
    options.bpvf = args.bpvf;
    options.target_error = args.target_error;
    options.max_handles = args.max_handles;
    options.fit = fit_options;
    const io::CompressResult result = io::compress_animation(animation, options, callback);
    for (const std::string& w : result.warnings) printer.line("hyperskin: warning: " + w);
    try {
      std::ofstream file(out->path(), std::ios::binary);
      file.write(result.bytes.data(), static_cast<std::streamsize>(result.bytes.size()));
      file.close();
      if (!file) throw Error(ErrorCode::Io, out->path() + ": cannot write");
    } catch (const Error& e) {
      throw Error(e.code(), out->as_target(e.what()));
    }
    out->commit();
    if (common.verbosity != Verbosity::quiet) {
      const io::CompressTrial& c = result.chosen;
      char text[400];
      std::snprintf(text, sizeof text,
                    "hyperskin: wrote %s: %s, %.4g bpvf%s; decoded E_RMS %.4g, KG %.3g %%; H %d, K %d, %d-bit "
                    "weights, %d-bit transforms; %.1f s",
                    args.out.c_str(), size_text(c.bytes).c_str(), c.bpvf,
                    args.bpvf > 0 ? (" (budget " + format_option_value(args.bpvf) + ")").c_str()
                                  : (" (target E_RMS " + format_option_value(args.target_error) + ")").c_str(),
                    c.e_rms, c.kg_error, c.handles, c.influences, c.weight_bits, c.transform_bits,
                    seconds_since(started));
      printer.line(text);
    }
    return static_cast<int>(kOk);
  });
}

int run_decompress(const DecompressArgs& args, const CommonArgs& common) {
  return run_guarded([&] {
    set_threads(common.threads);
    std::vector<std::string> inputs = args.original;
    inputs.push_back(args.file);
    inputs.push_back(args.rest);
    io::StagedDirectory out(args.out, args.force, inputs, "--out");
    const io::HskFile file = io::read_hsk(args.file);
    const Animation rest = io::is_scene_file(args.rest) ? io::read_scene_rest(args.rest) : [&] {
      const io::ObjMesh mesh = io::read_obj(args.rest);
      Animation a;
      a.rest = mesh.vertices;
      a.faces = mesh.faces;
      a.texcoords = mesh.texcoords;
      a.face_texcoords = mesh.face_texcoords;
      return a;
    }();
    const int n = file.weights.vertices, P = file.transforms.poses;
    if (rest.num_vertices() != n)
      throw Error(ErrorCode::InvalidInput, args.rest + ": " + std::to_string(rest.num_vertices()) +
                                               " vertices, but " + args.file + " holds a rig of " + std::to_string(n));
    // The originals are read before anything is written, so that a mismatch leaves no output behind.
    Animation original;
    if (!args.original.empty()) {
      io::AnimationSource source;
      source.rest = args.rest;
      original = io::read_animation(args.original, source);
      if (original.num_vertices() != n || original.num_poses() != P)
        throw Error(ErrorCode::InvalidInput, "the original animation has " + std::to_string(original.num_vertices()) +
                                                 " vertices and " + std::to_string(original.num_poses()) + " poses, " +
                                                 args.file + " " + std::to_string(n) + " and " + std::to_string(P));
    }
    const auto started = std::chrono::steady_clock::now();
    const Rig rig = file.rig();
    const Eigen::MatrixXd poses = skin(rest.rest, rig);
    try {
      for (int p = 0; p < P; ++p)
        io::write_obj(out.file(file.pose_names[p] + ".obj"), poses.middleRows(3 * p, 3).transpose(), rest.faces,
                      rest.texcoords, rest.face_texcoords);
    } catch (const Error& e) {
      throw Error(e.code(), out.as_target(e.what()));
    }
    out.commit();
    if (common.verbosity == Verbosity::quiet) return static_cast<int>(kOk);
    const double bpvf = 8.0 * static_cast<double>(fs::file_size(args.file)) / (double(n) * P);
    char text[300];
    std::snprintf(text, sizeof text,
                  "hyperskin: wrote %s/*.obj: %d poses of %d vertices in %.2f s; %.4g bpvf; E_RMS %.4g, KG %.3g %%",
                  args.out.c_str(), P, n, seconds_since(started), bpvf, file.e_rms, file.kg_error);
    std::string line = std::string(text) + " (measured by the encoder)";
    if (!args.original.empty()) {
      const Metrics m = compare_animations(original.rest, original.poses, poses);
      std::snprintf(text, sizeof text, "; against the original now: E_RMS %.4g, KG %.3g %%", m.e_rms, m.kg_error);
      line += text;
    }
    std::fprintf(stderr, "%s\n", line.c_str());
    return static_cast<int>(kOk);
  });
}

}  // namespace hyperskin::app
