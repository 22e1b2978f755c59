#pragma once
/// @file report_viewer.h
/// The HTML report's viewer, compiled in: tools/report/build.mjs generates their definitions (or, in a build
/// configured with HYPERSKIN_REPORT_VIEWER=OFF, no_report_viewer.cpp defines them to throw).

#include <string>

namespace hyperskin::io::detail {

/// Whether the build has the viewer (false: the functions below throw).
bool report_viewer_built();
/// The viewer's script: three.js and tools/report/src/viewer.js, bundled and minified ("</script" escaped).
std::string report_viewer_script();
/// tools/report/src/page.html, with the placeholders @TITLE@, @DATA@ (JSON) and @SCRIPT@.
std::string report_page_template();

}  // namespace hyperskin::io::detail
