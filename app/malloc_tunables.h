#pragma once
/// @file malloc_tunables.h
/// glibc's malloc, set up for the large matrices of a fit. A tunable is read only when a process starts, so the front
/// end sets GLIBC_TUNABLES and starts itself again, once. Three settings:
/// - glibc.malloc.hugetlb=1: malloc asks for 2 MB pages (transparent huge pages; Debian's kernel grants them in its
///   default `madvise` mode) instead of 4 KB ones, one page fault each on first touch. Measured on the bench's
///   200 000 × 100 × 40 workload, 2 threads, median of 3 with it off and on alternately, 20.4 → 17.4 s, peak memory
///   within 0.3 %.
/// - glibc.malloc.mmap_threshold and glibc.malloc.trim_threshold at 4 GB: every allocation comes from the heap, and
///   memory freed there stays for the next allocation instead of going back to the kernel. By default glibc gives
///   every allocation above 32 MB (and smaller ones at first) a fresh mapping and unmaps it when freed, so each of a
///   fit's large temporaries (Step 1's 12P × N transforms, the PCA starts' copies, ...) was faulted in and zeroed
///   again: 14 % of the samples of a dense pcow fit were the kernel clearing pages. Measured with both on (and
///   hugetlb): pcow H=18 0.90 → 0.68 s, page faults 12 600 → 3 400, peak 180 → 171 MB; the huge workload 13.96 →
///   12.90 s, peak 1186 → 1198 MiB (one run each). (The trim threshold alone is worse than neither: it fixes the
///   mmap threshold at 128 KB.) A process of the CLI is short-lived, so memory it keeps is returned at its exit.

#include <optional>
#include <string>

namespace hyperskin::app {

/// GLIBC_TUNABLES with the three settings above added to `current` (the variable's value, or none), or nothing when
/// `current` already sets any of glibc.malloc.hugetlb, mmap_threshold, trim_threshold or mmap_max (to any value: the
/// user's choice is kept as it is, and a process started by use_malloc_tunables sees its own settings).
std::optional<std::string> malloc_tunables(const char* current);

/// On Linux with glibc: sets GLIBC_TUNABLES as malloc_tunables says and executes this program again with the same
/// arguments (/proc/self/exe), unless it is set already. Returns only if nothing needed doing or the program could not
/// be started again (it then carries on with glibc's defaults). Call it first in main().
void use_malloc_tunables(char** argv);

}  // namespace hyperskin::app
