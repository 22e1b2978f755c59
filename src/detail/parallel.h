#pragma once
/// @file parallel.h
/// Deterministic parallel loops. Work is cut into blocks whose boundaries depend only on the problem size, never on
/// the thread count, and partial sums are added in block order: results are bit-identical for any number of threads.

#include <omp.h>

#include <algorithm>
#include <vector>

namespace hyperskin::detail {

/// Vertices per parallel block in every per-vertex loop (fixed, so results do not depend on the thread count).
constexpr int kVertexBlock = 256;

/// Sets OpenMP's thread count for the calling thread while it lives (threads > 0; 0 leaves it), then restores it.
class ScopedThreads {
 public:
  explicit ScopedThreads(int threads) : before_(omp_get_max_threads()) {
    if (threads > 0) omp_set_num_threads(threads);
  }
  ~ScopedThreads() { omp_set_num_threads(before_); }
  ScopedThreads(const ScopedThreads&) = delete;
  ScopedThreads& operator=(const ScopedThreads&) = delete;

 private:
  int before_;
};

/// Number of fixed-size blocks covering [0, n).
inline int block_count(int n, int block) { return (n + block - 1) / block; }

/// Calls body(begin, end) for every block of [0, n), in parallel.
template <class Body>
void parallel_blocks(int n, int block, Body&& body) {
  const int blocks = block_count(n, block);
#pragma omp parallel for schedule(dynamic, 1) if (blocks > 2)
  for (int b = 0; b < blocks; ++b) body(b * block, std::min(n, (b + 1) * block));
}

/// Sum over blocks of [0, n) of partial(begin, end, out), added in block order. Consecutive blocks are grouped
/// into at most 64 groups (the grouping depends only on n): each group adds its blocks' partials into one result
/// (initialised by zero()) in order, then the groups' results are added in order. So at most 64 partial results
/// exist at once (a sum of 4H by 3P matrices over 200 000 vertices would otherwise hold one per block: 400 MB).
template <class T, class Zero, class Partial>
T parallel_block_sum(int n, int block, Zero&& zero, Partial&& partial) {
  const int blocks = block_count(n, block);
  const int per_group = std::max(1, (blocks + 63) / 64), groups = block_count(blocks, per_group);
  std::vector<T> parts(groups);
#pragma omp parallel for schedule(dynamic, 1) if (groups > 2)
  for (int g = 0; g < groups; ++g) {
    parts[g] = zero();
    for (int b = g * per_group; b < std::min(blocks, (g + 1) * per_group); ++b) {
      if (b == g * per_group) {
        partial(b * block, std::min(n, (b + 1) * block), parts[g]);
      } else {
        T part = zero();
        partial(b * block, std::min(n, (b + 1) * block), part);
        parts[g] += part;
      }
    }
  }
  T total = zero();
  for (auto& p : parts) total += p;
  return total;
}

}  // namespace hyperskin::detail
