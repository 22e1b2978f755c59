#pragma once
/// @file levenberg_marquardt.h
/// The damping of the Gauss–Newton steps of Step 2 (flat_newton) and of the refinement (rig_newton): each step
/// solves (JᵀJ + μ·D) d = −g, D the diagonal of JᵀJ plus 1e-12 of its largest entry (which also damps null
/// directions, such as a flat's gauge), and grows μ until the caller finds that d lowers its objective.

#include <Eigen/Core>
#include <functional>

namespace hyperskin::detail {

class LevenbergMarquardt {
 public:
  /// One step: solves the damped system for μ, 4μ, 16μ, … (at most 8 tries, a solve that fails or is not finite
  /// counts as a try) until accept(d) returns true (the caller keeps d where it lowered the objective); then μ falls
  /// by a factor 3 for the next step. Returns whether a d was accepted.
  /// @param[in] normal    JᵀJ, m by m, symmetric positive semi-definite (its lower triangle is read)
  /// @param[in] gradient  g = Jᵀr, length m
  bool step(const Eigen::MatrixXd& normal, const Eigen::VectorXd& gradient,
            const std::function<bool(const Eigen::VectorXd& d)>& accept);

 private:
  double mu_ = 1e-3;  // relative to the normal matrix's diagonal; carried from step to step
};

}  // namespace hyperskin::detail
