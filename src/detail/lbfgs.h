#pragma once
/// @file lbfgs.h
/// Step 2's default optimiser: limited-memory BFGS (Nocedal 1980; Nocedal and Wright 2006, algorithm 7.4) on the
/// variable-projection energy E(W) = Σ_i min_z |V̄_i W z − v'_i|² (1ᵀz = 1), in the stacked layout x of
/// TransformSystem.
/// - Gradient: 2(S x − B), with S and B the global step's normal equations at x's optimal coordinates (by the
///   envelope theorem the coordinates' own change does not enter), so it costs one global-step assembly.
/// - Initial inverse Hessian: γ (2S)⁻¹, γ from the newest pair (Nocedal and Wright's scaling, measured against this
///   metric). With no history the direction is exactly the global step: this is the alternation with curvature
///   learned from the last `memory` iterations, which the alternation's block-diagonal S misses wherever z and W
///   are strongly coupled (few poses leave each vertex few spare equations).
/// - Line search: the unit step, halved up to twice, kept on sufficient decrease (Armijo, 10⁻⁴); it is almost always
///   the unit step. Otherwise the history restarts with a plain global step, which never raises the energy.
/// Unweighted energy only (ω = 1): the authors' weights depend on W, so their energy uses the alternation.

#include <vector>

#include "flat_solver.h"

namespace hyperskin::detail {

class Lbfgs {
 public:
  /// @param[in] solver  kept by reference
  /// @param[in] memory  pairs kept (≥ 1)
  Lbfgs(const FlatSolver& solver, int memory) : solver_(solver), memory_(memory) {}

  /// One iteration from s, which must be the state that the previous call returned (or a fresh start); the result
  /// is never worse than s.
  FlatSolver::State iterate(const FlatSolver::State& s);

 private:
  const FlatSolver& solver_;
  int memory_;
  std::vector<Eigen::MatrixXd> s_, y_;  // the last `memory` steps x_{k+1} − x_k and gradient changes
  std::vector<double> rho_;             // 1 / (sᵀy)
  Eigen::MatrixXd last_x_, last_g_;
  bool have_last_ = false;
};

}  // namespace hyperskin::detail
