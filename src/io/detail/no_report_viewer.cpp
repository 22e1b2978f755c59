// The viewer of a build configured with HYPERSKIN_REPORT_VIEWER=OFF: none.
#include <hyperskin/types.h>

#include "report_viewer.h"

namespace hyperskin::io::detail {
namespace {
[[noreturn]] void no_viewer() {
  throw Error(ErrorCode::InvalidArgument,
              "this build of hyperskin has no HTML report viewer (it was configured with -DHYPERSKIN_REPORT_VIEWER=OFF; "
              "configure again after scripts/install-deps.sh, which installs tools/report's packages)");
}
}  // namespace
bool report_viewer_built() { return false; }
std::string report_viewer_script() { no_viewer(); }
std::string report_page_template() { no_viewer(); }
}  // namespace hyperskin::io::detail
