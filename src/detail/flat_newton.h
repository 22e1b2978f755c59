#pragma once
/// @file flat_newton.h
/// Step 2's last stage on small problems: Gauss–Newton steps on the variable-projection energy
///   E(x) = Σ_i min_{1ᵀz = 1} |xᵀ(v̄_i ⊗ z) − v'_i|²      (x: the flat, 4H by R in TransformSystem's stacked layout),
/// with Levenberg–Marquardt damping. Eliminating each vertex's coordinates from the linearised residual
/// r_i + Dᵀk_i + M_i dz_i (k_i = v̄_i ⊗ z_i, M_i the R by H matrix of the flat's points at v̄_i, 1ᵀdz_i = 0) leaves
/// |P_i(r_i + Dᵀk_i)|², P_i the projection onto the complement of M_i's affine directions. The alternation and L-BFGS
/// miss exactly that coupling of W and z, which is strong where each vertex has few spare equations (3P − H + 1: few
/// poses): there they crawl (an exact rig of 4 pieces, 9 bones and 4 poses: E_RMS 0.013 after 300 iterations, 4.4e-4
/// after 3500), while these steps reach 1e-5 in a few dozen.
/// Each step solves the damped normal equations (JᵀJ + μ diag JᵀJ) d = −g with JᵀJ formed densely (4H·R unknowns), so
/// it applies to small problems only (newton_work).

#include <functional>

#include "flat_solver.h"

namespace hyperskin::detail {

/// The multiply-adds of one step's normal matrix: N·min(H − 1, R − H + 1)·(4H·R)², every vertex's affine directions
/// or its spare equations, whichever are fewer, times the unknowns squared. Real animations are far above any budget
/// for it (cat-poses H=25: 1.6e11; horse-gallop H=30: 7.3e13), small exact rigs with few poses below (4 pieces,
/// 9 bones, 4 poses, 864 vertices: 6.4e8).
double newton_work(int vertices, int handles, int rows);

/// Steps from s (an unweighted state of `solver`), at most `max_steps`, until one lowers the energy by less than a
/// fraction `min_gain` or it is at most `floor`; report(step, state) after each, false to stop. Returns the last
/// state, never worse than s. Deterministic for any thread count.
FlatSolver::State newton_steps(const FlatSolver& solver, FlatSolver::State s, int max_steps, double min_gain,
                               double floor, const std::function<bool(int, const FlatSolver::State&)>& report);

}  // namespace hyperskin::detail
