#pragma once
/// @file flat_solver.h
/// Step 2's two exact half-steps on the energy E(W, z) = Σ_i ω_i |V̄_i W z_i − v'_i|² (closest_flat.h): the local
/// step (every vertex's affine coordinates z_i for a flat W, by batched KKT solves) and the global step (W for fixed
/// coordinates, from one 4H by 4H system). FlatSolver precomputes what every iteration reuses.
///
/// Reduced rows: given an orthonormal basis U (3P by R) of the trajectories' principal directions, the solver works
/// with the R rows Uᵀv'_i instead of the 3P rows v'_i, and with flats W̃ = W U (each handle's 4 by 3P block of
/// transform columns times U; 4R by H in the Rig layout). For a flat inside U's span (W = W̃Uᵀ) the local step is
/// the same (Q_i and ℓ_i are), and every error it reports is the full one (|v'_i|² − |Uᵀv'_i|² included); the
/// global step is the full one projected onto the span. So the iterations cost R/3P of the pose-dependent work, and
/// the best flat inside the span is at most the energy that U leaves out worse than the full optimum.

#include <hyperskin/types.h>

#include "skinning_systems.h"

namespace hyperskin::detail {

class FlatSolver {
 public:
  /// @param[in] animation  N vertices, P poses (kept by reference: it must outlive the solver)
  /// @param[in] handles    H ≥ 1
  FlatSolver(const Animation& animation, int handles);
  /// On reduced rows.
  /// @param[in] basis  3P by R, orthonormal columns (R ≤ 3P); empty: the full rows
  FlatSolver(const Animation& animation, int handles, const Eigen::MatrixXd& basis);

  /// Whether the solver works on reduced rows, and a full flat (12P by H) in its rows (4R by H) and back.
  bool reduced() const { return basis_.size() > 0; }
  Eigen::MatrixXd to_rows(const Eigen::MatrixXd& flat) const;
  Eigen::MatrixXd to_poses(const Eigen::MatrixXd& flat) const;
  /// Σ_i |v'_i|² − |Uᵀv'_i|²: the energy that the reduced rows leave out (0 on the full rows).
  double left_out_energy() const;

  /// What one local step yields for a flat.
  struct State {
    Eigen::MatrixXd flat;    ///< 12P by H (4R by H on reduced rows), normalised
    Eigen::MatrixXd coords;  ///< H by N
    Eigen::VectorXd errors;  ///< N unweighted squared errors
    Eigen::VectorXd omega;   ///< N vertex weights of the global step
    double objective = 0;    ///< Σ ω f / Σ ω
    double error = 0;        ///< Σ f
    bool weighted = false;   ///< omega is not all ones
  };

  /// Local step: the optimal z_i of every vertex for `flat` (in the solver's rows), its squared error and (if
  /// weighted) ω_i = λ_min(Q_i).
  State evaluate(const Eigen::MatrixXd& flat, bool weighted) const;

  /// Global step: the W minimising Σ ω_i |V̄_i W z_i − v'_i|² for s's z and ω (not normalised).
  Eigen::MatrixXd global_step(const State& s) const;

  /// The global step's normal equations for s's coordinates (TransformSystem; its gradient is the energy's gradient).
  TransformSystem system(const State& s) const;

  /// Moves every column to unit distance from the columns' centroid (same affine hull, better conditioning).
  static void normalize(Eigen::MatrixXd& flat);

  /// The 4 by N homogeneous rest positions, and the R by N targets the energy compares with (the poses' rows, or
  /// their reduced rows).
  const Eigen::MatrixXd& vbar() const { return vbar_; }
  const Eigen::MatrixXd& rows() const { return reduced() ? reduced_poses_ : poses_; }

  /// Σ_i |v'_i|², the energy of the zero reconstruction (a scale for "exactly zero"; the full rows' also when
  /// reduced).
  double target_energy() const { return target_norms_.sum(); }

 private:
  void local_step(const Eigen::MatrixXd& flat, bool weighted, Eigen::MatrixXd& coords, Eigen::VectorXd& errors,
                  Eigen::VectorXd& omega) const;

  const Eigen::MatrixXd& poses_;  // 3P by N
  Eigen::MatrixXd basis_;         // 3P by R, or empty
  Eigen::MatrixXd reduced_poses_; // R by N: Uᵀv'_i, or empty
  int n_, h_;                     // N, H
  Eigen::MatrixXd vbar_;          // 4 by N homogeneous rest positions
  Eigen::VectorXd target_norms_;  // N: |v'_i|²
};

}  // namespace hyperskin::detail
