#pragma once
/// @file parallel.h
/// Deterministic parallel loops. Work is cut into blocks whose boundaries depend only on the problem size, never on
/// the thread count, and partial sums are added in block order: results are bit-identical for any number of threads.

#include <omp.h>

#include <algorithm>
#include <vector>

namespace hyperskin::detail {

/// Number of fixed-size blocks covering [0, n).
inline int block_count(int n, int block) { return (n + block - 1) / block; }

/// Calls body(begin, end) for every block of [0, n), in parallel.
template <class Body>
void parallel_blocks(int n, int block, Body&& body) {
  const int blocks = block_count(n, block);
#pragma omp parallel for schedule(dynamic, 1) if (blocks > 2)
  for (int b = 0; b < blocks; ++b) body(b * block, std::min(n, (b + 1) * block));
}

/// Sum over blocks of [0, n) of partial(begin, end, out): each block writes its own partial result (initialised by
/// zero()), then the partials are added in block order.
template <class T, class Zero, class Partial>
T parallel_block_sum(int n, int block, Zero&& zero, Partial&& partial) {
  const int blocks = block_count(n, block);
  std::vector<T> parts(blocks);
#pragma omp parallel for schedule(dynamic, 1) if (blocks > 2)
  for (int b = 0; b < blocks; ++b) {
    parts[b] = zero();
    partial(b * block, std::min(n, (b + 1) * block), parts[b]);
  }
  T total = zero();
  for (auto& p : parts) total += p;
  return total;
}

}  // namespace hyperskin::detail
