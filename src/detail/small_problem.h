#pragma once
/// @file small_problem.h
/// The small problems: N·3P·H at most 2·10⁶, where a rigid refinement pass takes a few milliseconds. On them Step 2
/// tries extra starts (closest_flat.cpp) and the refinement ends with Gauss–Newton steps (refine.cpp), which
/// few-pose exact rigs of several pieces need (`hyperskin_bench --exact-rigs`). Real animations are far larger
/// (cat-poses with H = 25: 4.9·10⁶; pcow with H = 18: 3.2·10⁷).

namespace hyperskin::detail {

inline bool small_problem(int vertices, int poses, int handles) {
  return static_cast<double>(vertices) * 3 * poses * handles <= 2e6;
}

}  // namespace hyperskin::detail
