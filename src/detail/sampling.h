#pragma once
/// @file sampling.h
/// Deterministic subsets of vertices (or points) for the coarse levels of Steps 2 and 3.

#include <cmath>
#include <vector>

namespace hyperskin::detail {

/// `count` of the indices 0..n−1 (count ≤ n), increasing: one from each of `count` equal strata of the index range,
/// at an offset within its stratum that varies from stratum to stratum (the golden-ratio sequence). A plain stride
/// (every n/count-th index) can alias with a mesh's own regular numbering: on a tube of 2000 rings of 100 vertices,
/// every 100th vertex is one straight line along the tube, and a flat fitted to it fits nothing else.
inline std::vector<int> stratified_sample(int n, int count) {
  std::vector<int> picked(count);
  const double golden = 0.6180339887498949;
  for (int k = 0; k < count; ++k) {
    const long long begin = static_cast<long long>(k) * n / count, end = static_cast<long long>(k + 1) * n / count;
    const double offset = std::fmod(golden * k, 1.0);  // in [0, 1)
    picked[k] = static_cast<int>(begin + static_cast<long long>(offset * static_cast<double>(end - begin)));
  }
  return picked;
}

}  // namespace hyperskin::detail
