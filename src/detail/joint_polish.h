#pragma once
/// @file joint_polish.h
/// Step 3's last stage for small H: sequential linear programming over the whole barycentric map X at once. It
/// maximises the linearisation of log|det X|, tr(X⁻¹ Δ), over steps Δ inside a box trust region that keep every point
/// inside the simplex (an LP with (d+1)² unknowns, solved by Clp with cutting planes), then line-searches on
/// log|det X| itself. The row LPs (row_lp.h) move two facets at a time and can stall where only a joint move of
/// several facets helps; this step moves all of them.

#include <Eigen/Core>
#include <functional>

namespace hyperskin::detail {

/// @param[in,out] x          (d+1) by (d+1) barycentric map (rows sum to e_lastᵀ), enclosing every point
/// @param[in]     hom        (d+1) by N homogeneous points
/// @param[in]     max_steps  most steps
/// @param[in]     tolerance  stop when a step gains less than this in log|det X|
/// @param[in]     working    points per facet in each LP's first working set
/// @param[in]     report     optional, called with (step, gain) after each accepted step; false stops
/// @return the number of accepted steps
int polish_jointly(Eigen::MatrixXd& x, const Eigen::MatrixXd& hom, int max_steps, double tolerance, int working,
                   const std::function<bool(int, double)>& report);

}  // namespace hyperskin::detail
