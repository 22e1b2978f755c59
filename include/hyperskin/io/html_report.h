#pragma once
/// @file html_report.h
/// The HTML report: one self-contained page that shows a rig against the animation it reproduces in any current
/// browser, from disk and without network access. It plays the input and the reconstruction side by side or
/// overlaid, colours the per-vertex error (each frame's and the largest over the frames) and each handle's weights,
/// marks the handles, and plots the error per pose, the convergence histories and the distribution of the per-vertex
/// error, with a summary table. The viewer (three.js and tools/report/src/viewer.js) is compiled into the library.
///
/// The data in the page is compact: the input's positions quantised to 16 bits over its bounding box (a step of at
/// most 1/65535 of the box's side), the rest positions, weights and transforms as 32-bit floats (so the page's own
/// skinning reproduces the rig to float precision), the errors quantised to 16 bits; all base64. Horse-gallop (8431
/// vertices, 48 poses, 30 handles) gives about 7 MB (bench/RESULTS.md).

#include <hyperskin/types.h>

#include <string>

namespace hyperskin::io {

struct HtmlReportInfo {
  std::string title;  ///< the page's heading (for example the animation's name); "" = "hyperskin report"
  /// report.json's text for the fit that made the rig (io/report.h), or "": it adds the command line, the options,
  /// the seconds of each step, the convergence histories and the warnings to the summary and the plots.
  std::string fit_report_json;
  /// Anything else to list under the warnings (for example the reader's).
  std::vector<std::string> warnings;
};

/// The page, as a string.
/// @param[in] animation  the input: rest (N by 3), poses (3P by N), faces (F by 3, may be empty: then points),
///                       pose names and frame rate
/// @param[in] rig        N by H weights, 12P by H transforms (and its own rest, if it has one)
/// @throws Error(InvalidInput) if the rig's sizes disagree with the animation's; Error(InvalidInput) naming
///         "fit_report_json" if that text is given and is not JSON; Error(InvalidArgument) if this build has no viewer
///         (configured with HYPERSKIN_REPORT_VIEWER=OFF).
std::string html_report(const Animation& animation, const Rig& rig, const HtmlReportInfo& info = {});

/// Whether this build has the report's viewer (it was configured with HYPERSKIN_REPORT_VIEWER, the default).
bool html_report_available();

/// Writes html_report's page to a file. @throws as html_report, and Error(Io) if the file cannot be written.
void write_html_report(const std::string& path, const Animation& animation, const Rig& rig,
                       const HtmlReportInfo& info = {});

}  // namespace hyperskin::io
