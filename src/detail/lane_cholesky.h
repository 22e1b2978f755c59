#pragma once
/// @file lane_cholesky.h
/// Many small symmetric positive definite solves at once, one per "lane" (a vertex), with the lane index innermost in
/// memory: every arithmetic step is one loop over kLanes lanes, which the compiler turns into vector instructions and
/// keeps in registers. For the H by H systems of Step 2 (H ≈ 10–60) this is several times faster than one Eigen LLT
/// per vertex, whose dynamic-size kernels spend most of their time on loop and call overhead at these sizes.
///
/// Layout (`stride` ≥ kLanes): element (r, c) of lane l's matrix at a[(c·H + r)·stride + l] (only r ≥ c is used);
/// element r of lane l's vector at x[r·stride + l]. Each lane's arithmetic is independent of the other lanes, so the
/// results do not depend on how vertices are grouped into lanes. Both kernels are left-looking (dot-product form):
/// each result is accumulated in registers and stored once.

#include <algorithm>
#include <cmath>

namespace hyperskin::detail {

/// Lanes per call: two AVX-512 registers of doubles (or four AVX2 ones).
constexpr int kLanes = 16;

/// In place: the lower triangle of every lane's matrix becomes its Cholesky factor L (Q = L Lᵀ). A pivot below
/// `floor[l]` (Q singular to rounding) is raised to it, as if the ridge were larger in that one direction.
inline void lane_cholesky(int h, int stride, double* a, const double* floor) {
  auto at = [&](int r, int c) { return a + (static_cast<long>(c) * h + r) * stride; };
  for (int j = 0; j < h; ++j) {
    double acc[kLanes], inv[kLanes];
    double* d = at(j, j);
    for (int l = 0; l < kLanes; ++l) acc[l] = d[l];
    for (int k = 0; k < j; ++k) {
      const double* x = at(j, k);
      for (int l = 0; l < kLanes; ++l) acc[l] -= x[l] * x[l];
    }
    for (int l = 0; l < kLanes; ++l) {
      d[l] = std::sqrt(std::max(acc[l], floor[l]));
      inv[l] = 1.0 / d[l];
    }
    // L(r, j) = (Q(r, j) − Σ_k L(r, k) L(j, k)) / L(j, j), four rows at a time (each L(j, k) load serves four).
    int r = j + 1;
    for (; r + 4 <= h; r += 4) {
      double s0[kLanes], s1[kLanes], s2[kLanes], s3[kLanes];
      double *x0 = at(r, j), *x1 = at(r + 1, j), *x2 = at(r + 2, j), *x3 = at(r + 3, j);
      for (int l = 0; l < kLanes; ++l) s0[l] = x0[l], s1[l] = x1[l], s2[l] = x2[l], s3[l] = x3[l];
      for (int k = 0; k < j; ++k) {
        const double *y = at(j, k), *y0 = at(r, k), *y1 = at(r + 1, k), *y2 = at(r + 2, k), *y3 = at(r + 3, k);
        for (int l = 0; l < kLanes; ++l) {
          s0[l] -= y0[l] * y[l];
          s1[l] -= y1[l] * y[l];
          s2[l] -= y2[l] * y[l];
          s3[l] -= y3[l] * y[l];
        }
      }
      for (int l = 0; l < kLanes; ++l)
        x0[l] = s0[l] * inv[l], x1[l] = s1[l] * inv[l], x2[l] = s2[l] * inv[l], x3[l] = s3[l] * inv[l];
    }
    for (; r < h; ++r) {
      double s[kLanes];
      double* x = at(r, j);
      for (int l = 0; l < kLanes; ++l) s[l] = x[l];
      for (int k = 0; k < j; ++k) {
        const double *y = at(j, k), *yr = at(r, k);
        for (int l = 0; l < kLanes; ++l) s[l] -= yr[l] * y[l];
      }
      for (int l = 0; l < kLanes; ++l) x[l] = s[l] * inv[l];
    }
  }
}

/// x ← Q⁻¹ x and y ← Q⁻¹ y for every lane, with L from lane_cholesky (same layout and stride).
inline void lane_solve2(int h, int stride, const double* a, double* x, double* y) {
  auto at = [&](int r, int c) { return a + (static_cast<long>(c) * h + r) * stride; };
  auto row = [&](double* v, int r) { return v + static_cast<long>(r) * stride; };
  for (int r = 0; r < h; ++r) {  // forward: L z = b
    double sx[kLanes], sy[kLanes];
    double *xr = row(x, r), *yr = row(y, r);
    for (int l = 0; l < kLanes; ++l) sx[l] = xr[l], sy[l] = yr[l];
    for (int k = 0; k < r; ++k) {
      const double *lrk = at(r, k), *xk = row(x, k), *yk = row(y, k);
      for (int l = 0; l < kLanes; ++l) sx[l] -= lrk[l] * xk[l], sy[l] -= lrk[l] * yk[l];
    }
    const double* d = at(r, r);
    for (int l = 0; l < kLanes; ++l) xr[l] = sx[l] / d[l], yr[l] = sy[l] / d[l];
  }
  for (int r = h - 1; r >= 0; --r) {  // backward: Lᵀ b = z
    double sx[kLanes], sy[kLanes];
    double *xr = row(x, r), *yr = row(y, r);
    for (int l = 0; l < kLanes; ++l) sx[l] = xr[l], sy[l] = yr[l];
    for (int k = r + 1; k < h; ++k) {
      const double *lkr = at(k, r), *xk = row(x, k), *yk = row(y, k);
      for (int l = 0; l < kLanes; ++l) sx[l] -= lkr[l] * xk[l], sy[l] -= lkr[l] * yk[l];
    }
    const double* d = at(r, r);
    for (int l = 0; l < kLanes; ++l) xr[l] = sx[l] / d[l], yr[l] = sy[l] / d[l];
  }
}

}  // namespace hyperskin::detail
