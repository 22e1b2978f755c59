#pragma once
/// @file rig_newton.h
/// The refinement's last stage on small problems: joint Gauss–Newton steps on every handle's transform in every pose
/// and on every vertex's weights on its support, for
///   E(W, T) = Σ_i Σ_p |Σ_{j ∈ S_i} w_ij T_pj v̄_i − v'_ip|²     (1ᵀw_i = 1, S_i: the weights > 0),
/// T_pj rigid (a rotation and a translation: 6 unknowns) or affine (12). The passes (exact block steps: the
/// transforms, then the weights) crawl where the two are strongly coupled, as with few poses and several pieces: an
/// exact 7-bone rig of 4 pieces and 4 poses stopped at E_RMS 0.0070 after 19 rigid passes and reached 0.0013 after
/// 1000, where these steps reach 5e-7 in 9. Each vertex's weight step is eliminated from the linearised residual (a
/// Schur complement), leaving one dense system in the u·H·P motion unknowns, so they apply to small problems only
/// (rig_newton_work).

#include <Eigen/Core>

namespace hyperskin::detail {

/// The reduced Gauss–Newton system M d = −g in the motion unknowns d, u = 6 (rigid) or 12 (affine) per handle and
/// pose, handle j's pose p at u(pH + j): rigid, ω (3) then τ (3), for R_pj ← exp([ω]×) R_pj and t_pj ← t_pj + τ;
/// affine, the 3 by 4 step of T_pj row by row.
struct RigNewtonSystem {
  Eigen::MatrixXd normal;    ///< uHP square, symmetric positive semidefinite (both triangles)
  Eigen::VectorXd gradient;  ///< uHP: half the gradient of E over the motions, the weight steps eliminated
  RigNewtonSystem& operator+=(const RigNewtonSystem& o) {
    normal += o.normal;
    gradient += o.gradient;
    return *this;
  }
};

/// Motion unknowns per handle and pose.
inline int motion_unknowns(bool rigid) { return rigid ? 6 : 12; }

/// Multiply-adds of one system: Σ_i (u s_i P)² s_i, s_i the number of vertex i's non-zero weights.
/// @param[in] coords  H by N weights (one column per vertex)
double rig_newton_work(const Eigen::MatrixXd& coords, int poses, bool rigid);

/// The system at the current state, each vertex's weights on their support.
/// @param[in] vbar        4 by N homogeneous rest positions
/// @param[in] poses       3P by N deformed positions
/// @param[in] coords      H by N weights (≥ 0, each column summing to 1)
/// @param[in] transforms  12P by H transforms (the Rig layout), rotations and translations where rigid
RigNewtonSystem rig_newton_system(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses,
                                  const Eigen::MatrixXd& coords, const Eigen::MatrixXd& transforms, bool rigid);

/// The transforms moved by d (uHP, the system's layout); rigid: rotations stay rotations.
Eigen::MatrixXd rig_newton_move(const Eigen::MatrixXd& transforms, const Eigen::VectorXd& d, bool rigid);

}  // namespace hyperskin::detail
