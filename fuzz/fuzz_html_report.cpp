/// libFuzzer target: the HTML report (hyperskin::io::html_report) given arbitrary text as the fit's report.json (what
/// `hyperskin report` reads from a rig directory), for a small synthetic animation. The page must come out whole: it
/// starts as a page, ends as one, and the data element is not cut short by anything in the text.
#include <hyperskin/io/html_report.h>
#include <hyperskin/synthetic.h>

#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace hyperskin;
  static const SyntheticAnimation tube = [] {
    SyntheticOptions o;
    o.handles = 2, o.poses = 2, o.rings = 3, o.segments = 3;
    return make_synthetic_animation(o);
  }();
  fuzz::expect_only_hyperskin_errors([&] {
    io::HtmlReportInfo info;
    info.fit_report_json = std::string(fuzz::as_text(data, size));
    if (info.fit_report_json.empty()) return;
    const std::string page = io::html_report(tube.animation, tube.truth, info);
    fuzz::require(page.rfind("<!doctype html>", 0) == 0, "the page does not start as a page");
    fuzz::require(page.size() > 10 && page.compare(page.size() - 8, 7, "</html>") == 0, "the page does not end");
    const std::size_t data_start = page.find("id=\"hyperskin-data\">");
    fuzz::require(data_start != std::string::npos, "no data element");
    fuzz::require(page.find("</script>", data_start) > page.find("\"warnings\"", data_start),
                  "something in the report cut the data element short");
  });
  return 0;
}
