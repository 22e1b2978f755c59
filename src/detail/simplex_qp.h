#pragma once
/// @file simplex_qp.h
/// The refinement's per-vertex weight problem: min wᵀQw − 2ℓᵀw over the simplex (w ≥ 0, Σw = 1), optionally with at
/// most K non-zeros, where Q = A_iᵀA_i and ℓ = A_iᵀv'_i come from the skinning systems (skinning_systems.h) of one
/// vertex (plus the smoothness terms).

#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

/// Objective wᵀQw − 2ℓᵀw of a weight vector (H), skipping its zeros.
double qp_value(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, const Eigen::VectorXd& w);

/// min wᵀQw − 2ℓᵀw subject to w ≥ 0, Σw = 1 and w_j = 0 for j not in `allowed`, by a primal active-set method.
/// @param[in]     q, l      H by H (symmetric, positive semidefinite) and H
/// @param[in,out] w         H, feasible on entry with its support inside `allowed`; on return the minimiser (never
///                          worse than the start)
/// @param[in]     entering  an allowed index with w = 0 to free in the first iteration (when w is already optimal
///                          on its support and only this one could enter, it saves a solve), or −1
/// @return the objective at w
double simplex_qp(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, const std::vector<int>& allowed,
                  Eigen::VectorXd& w, int entering = -1);

/// The best weights for one vertex with at most `max_influences` non-zeros (0 = any), never worse than `w`.
/// Candidates with a limit K: the current support, the K largest of the unconstrained solution, and a greedy forward
/// selection (add the handle that lowers the objective most, K times) among its 2K largest.
/// @param[in]     all    0..H−1 (the caller's, so that it is not rebuilt per vertex)
/// @param[in,out] w      H, feasible on entry
/// @param[in,out] dense  H: the unconstrained solution of an earlier call, used as its start when feasible, and
///                       replaced by this call's; or empty (size 0) to start from w
/// @return the objective at w
double solve_vertex_weights(const Eigen::MatrixXd& q, const Eigen::VectorXd& l, int max_influences,
                            std::vector<int>& all, Eigen::VectorXd& w, Eigen::Ref<Eigen::VectorXd> dense);

}  // namespace hyperskin::detail
