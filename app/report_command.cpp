// hyperskin report: a rig and the animation it reproduces as one self-contained HTML page (io/html_report.h).
#include <hyperskin/io/html_report.h>
#include <hyperskin/io/report.h>
#include <hyperskin/io/staging.h>

#include <cstdio>
#include <filesystem>

#include "command_util.h"
#include "commands.h"

namespace fs = std::filesystem;

namespace hyperskin::app {

std::string animation_title(const InputArgs& input) {
  if (input.inputs.empty()) return "";
  fs::path first = fs::path(input.inputs.front()).lexically_normal();
  if (!first.has_filename()) first = first.parent_path();  // "poses/"
  if (input.inputs.size() == 1 && fs::is_directory(first)) {
    if (first.filename() == "poses" && fs::absolute(first).parent_path().has_filename())
      return fs::absolute(first).parent_path().filename().string();
    return first.filename().string();
  }
  if (input.inputs.size() > 1) first = first.parent_path();  // pose files: their folder
  return first.stem().string();
}

int run_report(const ReportArgs& args, const CommonArgs& common) {
  return run_guarded([&] {
    set_threads(common.threads);
    if (!io::html_report_available())  // before anything is read
      throw Error(ErrorCode::InvalidArgument, "this build of hyperskin has no HTML report viewer (configured with "
                                              "-DHYPERSKIN_REPORT_VIEWER=OFF)");
    const bool rig_is_directory = fs::is_directory(args.rig);
    std::string target = args.out;
    if (target.empty()) {
      if (!rig_is_directory)
        throw Error(ErrorCode::InvalidArgument, "--out is needed when --rig is a file (" + args.rig + ")");
      target = (fs::path(args.rig) / "report.html").string();
    }
    io::StagedFile out("--out", target, args.force, input_files(args.input));

    io::HtmlReportInfo info;
    const Animation animation = io::read_animation(args.input.inputs, args.input.source, &info.warnings);
    const Rig rig = read_rig_for(args.rig, animation);
    info.title = args.title.empty() ? animation_title(args.input) : args.title;
    const fs::path fit_report = fs::path(args.rig) / "report.json";
    if (rig_is_directory && fs::exists(fit_report)) {
      try {
        info.fit_report_json = io::read_fit_report_json(fit_report.string());
      } catch (const Error& e) {
        std::fprintf(stderr, "hyperskin: warning: %s; the report leaves out the fit's details\n", e.what());
      }
    }
    for (const std::string& w : info.warnings) std::fprintf(stderr, "hyperskin: warning: %s\n", w.c_str());
    try {
      io::write_html_report(out.path(), animation, rig, info);
    } catch (const Error& e) {
      throw Error(e.code(), out.as_target(e.what()));
    }
    out.commit();
    if (common.verbosity != Verbosity::quiet)
      std::fprintf(stderr, "hyperskin: wrote %s (%.1f MB): %d vertices, %d poses, %d handles; open it in a browser\n",
                   target.c_str(), static_cast<double>(fs::file_size(target)) / 1e6, animation.num_vertices(),
                   animation.num_poses(), rig.num_handles());
    return static_cast<int>(kOk);
  });
}

}  // namespace hyperskin::app
