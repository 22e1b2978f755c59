#include "huge_pages.h"

#include <cstdlib>

#if defined(__linux__) && defined(__GLIBC__)
#include <unistd.h>
#endif

namespace hyperskin::app {

std::optional<std::string> tunables_with_huge_pages(const char* current) {
  const std::string setting = "glibc.malloc.hugetlb";
  const std::string value = current ? current : "";
  // Tunables are name=value pairs separated by colons.
  for (size_t begin = 0; begin <= value.size();) {
    size_t end = value.find(':', begin);
    if (end == std::string::npos) end = value.size();
    if (value.compare(begin, setting.size() + 1, setting + "=") == 0) return std::nullopt;
    begin = end + 1;
  }
  return value.empty() ? setting + "=1" : value + ":" + setting + "=1";
}

void use_huge_pages(char** argv) {
#if defined(__linux__) && defined(__GLIBC__)
  const std::optional<std::string> tunables = tunables_with_huge_pages(std::getenv("GLIBC_TUNABLES"));
  if (!tunables || setenv("GLIBC_TUNABLES", tunables->c_str(), 1) != 0) return;
  execv("/proc/self/exe", argv);  // returns only on failure: then go on as we are
#else
  (void)argv;
#endif
}

}  // namespace hyperskin::app
