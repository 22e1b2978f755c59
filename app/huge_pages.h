#pragma once
/// @file huge_pages.h
/// Transparent huge pages for the matrices of a large fit. glibc serves every allocation above 32 MB (at 200 000
/// vertices and 100 poses: the poses, their normalised copy, Step 2's coordinates, Step 3's points) with a fresh
/// mapping, and the kernel then maps it in 4 KB pages, one page fault each on first touch. With the glibc tunable
/// glibc.malloc.hugetlb=1, malloc asks for 2 MB pages instead (madvise MADV_HUGEPAGE; Debian's kernel grants them in
/// its default `madvise` mode): measured on the bench's 200 000 × 100 × 40 workload, 2 threads, median of 3 with the
/// tunable off and on alternately, 20.4 → 17.4 s, peak memory within 0.3 %. A tunable is read only when a process starts, so the front end sets it and starts itself
/// again, once.

#include <optional>
#include <string>

namespace hyperskin::app {

/// GLIBC_TUNABLES with glibc.malloc.hugetlb=1 added to `current` (the variable's value, or none), or nothing when
/// `current` already sets glibc.malloc.hugetlb (to any value: the user's choice is kept, and a process started by
/// use_huge_pages sees its own setting).
std::optional<std::string> tunables_with_huge_pages(const char* current);

/// On Linux with glibc: sets GLIBC_TUNABLES as tunables_with_huge_pages says and executes this program again with
/// the same arguments (/proc/self/exe), unless it is set already. Returns only if nothing needed doing or the
/// program could not be started again (it then carries on without huge pages). Call it first in main().
void use_huge_pages(char** argv);

}  // namespace hyperskin::app
