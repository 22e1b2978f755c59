#include "malloc_tunables.h"

#include <array>
#include <cstdlib>
#include <string_view>

#if defined(__linux__) && defined(__GLIBC__)
#include <unistd.h>
#endif

namespace hyperskin::app {

std::optional<std::string> malloc_tunables(const char* current) {
  constexpr std::array<std::string_view, 4> ours = {"glibc.malloc.hugetlb", "glibc.malloc.mmap_threshold",
                                                    "glibc.malloc.trim_threshold", "glibc.malloc.mmap_max"};
  const std::string value = current ? current : "";
  // Tunables are name=value pairs separated by colons.
  for (size_t begin = 0; begin <= value.size();) {
    size_t end = value.find(':', begin);
    if (end == std::string::npos) end = value.size();
    const std::string_view pair = std::string_view(value).substr(begin, end - begin);
    for (std::string_view name : ours)
      if (pair.size() > name.size() && pair.substr(0, name.size()) == name && pair[name.size()] == '=')
        return std::nullopt;
    begin = end + 1;
  }
  const std::string settings =
      "glibc.malloc.hugetlb=1:glibc.malloc.mmap_threshold=4294967296:glibc.malloc.trim_threshold=4294967296";
  return value.empty() ? settings : value + ":" + settings;
}

void use_malloc_tunables(char** argv) {
#if defined(__linux__) && defined(__GLIBC__)
  const std::optional<std::string> tunables = malloc_tunables(std::getenv("GLIBC_TUNABLES"));
  if (!tunables || setenv("GLIBC_TUNABLES", tunables->c_str(), 1) != 0) return;
  execv("/proc/self/exe", argv);  // returns only on failure: then go on as we are
#else
  (void)argv;
#endif
}

}  // namespace hyperskin::app
