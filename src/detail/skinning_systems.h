#pragma once
/// @file skinning_systems.h
/// The two least-squares systems that Step 2 and the refinement share. Both come from the skinning energy
///   E = Σ_i ω_i |Σ_j c_ji T_j v̄_i − v'_i|²     (T: 12P by H, c_i: H coefficients of vertex i, v'_i ∈ R^{3P}).
/// For fixed transforms it is a quadratic in each c_i:  c_iᵀ Q_i c_i − 2 ℓ_iᵀ c_i + |v'_i|²  (VertexSystems).
/// For fixed coefficients it is one linear least-squares problem in T (solve_transforms).

#include <Eigen/Core>
#include <array>
#include <utility>
#include <vector>

#include "lane_cholesky.h"
#include "parallel.h"

namespace hyperskin::detail {

/// Q_i = A_iᵀA_i and ℓ_i = A_iᵀv'_i for A_i = [T_{p,j} v̄_i] (3P by H), for many vertices at once.
/// A_i = Σ_a v̄_ia T^(a) with T^(a) the rows 4r + a of T (3P by H), so Q_i = Σ_ab v̄_ia v̄_ib T^(a)ᵀT^(b) comes from
/// 10 precomputed H by H matrices: one product per block of vertices instead of 3P outer products per vertex.
class VertexSystems {
 public:
  /// @param[in] transforms  12P by H (the Rig layout; in Step 2, the flat's points)
  explicit VertexSystems(const Eigen::MatrixXd& transforms);

  int handles() const { return h_; }

  /// The systems of vertices b..e−1.
  /// @param[in]  vbar    4 by N homogeneous rest positions
  /// @param[in]  poses   3P by N deformed positions
  /// @param[out] q_all   H² by (e−b): column i−b is Q_i, column-major
  /// @param[out] l_all   H by (e−b): column i−b is ℓ_i
  void compute(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int b, int e, Eigen::MatrixXd& q_all,
               Eigen::MatrixXd& l_all) const;

  /// The same systems with the vertex index innermost (the layout of lane_cholesky.h), in two parts: per-vertex
  /// inputs for vertices b..e−1, then Q for one group of lanes at a time (so that each group's matrices are
  /// contiguous).
  /// @param[in]  rows      ≥ e − b: rows past e − b repeat vertex b (padding to whole groups of lanes)
  /// @param[out] products  rows by 10: v̄_ia v̄_ib for the 10 pairs a ≤ b
  /// @param[out] l_lanes   rows by H: row i−b is ℓ_iᵀ
  void lane_inputs(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int b, int e, int rows,
                   Eigen::MatrixXd& products, Eigen::MatrixXd& l_lanes) const;
  /// @param[in]  products  from lane_inputs
  /// @param[in]  first     the group's first row of products
  /// @param[out] q         kLanes·H² values: Q of rows first..first+kLanes−1, lane_cholesky.h's layout, stride kLanes
  void lane_matrices(const Eigen::MatrixXd& products, int first, double* q) const;

  /// Rows of kLanes vertices (one per lane), and one value per lane.
  using LaneRows = Eigen::Matrix<double, kLanes, Eigen::Dynamic>;
  using LaneValues = Eigen::Array<double, kLanes, 1>;
  /// For the kLanes vertices of rows first..first+kLanes−1 of lane_inputs' outputs: each one's minimiser of
  /// zᵀQz − 2ℓᵀz subject to 1ᵀz = 1, z = Q⁻¹(ℓ − λ1), with a tiny ridge ε = 1e-12·trace(Q)/H on Q (it keeps a
  /// singular Q solvable: 3P < H, or a vertex that the transforms cannot tell apart; there it picks the
  /// minimum-norm-like answer). Step 2's local step, and the refinement's weights wherever this minimiser has no
  /// negative weight.
  /// @param[out] q       kLanes·H²: the factor L of every lane's Q + εI (lane_cholesky.h's layout), for more solves
  /// @param[out] z       kLanes by H: row l is lane l's minimiser
  /// @param[out] lambda  λ of every lane (Q z = ℓ − λ1 − εz)
  /// @param[out] ridge   ε of every lane
  void lane_affine_minimisers(const Eigen::MatrixXd& products, const Eigen::MatrixXd& l_lanes, int first, double* q,
                              LaneRows& z, LaneValues& lambda, LaneValues& ridge) const;

  /// One vertex's Q and ℓ on some of the handles only: the entries (j, k) of q and j of l for j, k in `handles`
  /// (the others are left as they are). For weights that keep their support (K of H handles: K²/H² of Q's work).
  /// @param[in]     vbar_i   4: the vertex's homogeneous rest position
  /// @param[in]     pose_i   3P: its deformed positions
  /// @param[in,out] q        H by H
  /// @param[in,out] l        H
  void vertex_on(const Eigen::Vector4d& vbar_i, const Eigen::Ref<const Eigen::VectorXd>& pose_i,
                 const std::vector<int>& handles, Eigen::MatrixXd& q, Eigen::VectorXd& l) const;

  /// One vertex's Q (H by H) from its row of lane_inputs' products.
  void vertex_matrix(const Eigen::MatrixXd& products, int row, Eigen::MatrixXd& q) const;

 private:
  int h_;
  Eigen::MatrixXd gram_;    // H² by 10: column t is the symmetrised T^(a)ᵀT^(b) of pair t = (a ≤ b)
  Eigen::MatrixXd gram_t_;  // 10 by H²: gram_ transposed (each entry's 10 terms contiguous)
  Eigen::MatrixXd wcat_;    // 3P by 4H: [T^(0) T^(1) T^(2) T^(3)]
  std::array<std::pair<int, int>, 10> pairs_;
};

/// The normal equations of the transforms for fixed coefficients, in the stacked layout x (4H by 3P: entry (a·H + j,
/// r) is T(4r + a, j)): E(x) = Σ_r x_rᵀ lhs x_r − 2 x_rᵀ rhs_r + const, one 4H by 4H matrix shared by all 3P rows
/// (ridge included, see solve_transforms). Its gradient is 2(lhs·x − rhs).
struct TransformSystem {
  Eigen::MatrixXd lhs;  ///< 4H by 4H: Σ_i ω_i k_i k_iᵀ with k_i = v̄_i ⊗ c_i
  Eigen::MatrixXd rhs;  ///< 4H by 3P: Σ_i ω_i k_i v'_iᵀ
};
/// @param vbar, poses, coords, omega  as for solve_transforms (omega: N weights ≥ 0, or empty for all ones)
TransformSystem transform_system(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses,
                                 const Eigen::MatrixXd& coords, const Eigen::VectorXd& omega);

/// 12P by H transforms (the Rig layout) ↔ the stacked 4H by 3P layout of TransformSystem.
Eigen::MatrixXd stacked_transforms(const Eigen::MatrixXd& transforms);
Eigen::MatrixXd unstacked_transforms(const Eigen::MatrixXd& x);

/// The transforms minimising Σ_i ω_i |Σ_j c_ji T_j v̄_i − v'_i|²: the normal equations of all 3P rows share one 4H by
/// 4H matrix, so this is one Cholesky solve with 3P right-hand sides (a tiny ridge keeps a rank-deficient system,
/// e.g. a handle no vertex uses, solvable).
/// @param[in] vbar    4 by N homogeneous rest positions
/// @param[in] poses   3P by N deformed positions
/// @param[in] coords  H by N coefficients (Step 2's affine coordinates, or the weights transposed)
/// @param[in] omega   N vertex weights, or empty for all ones
/// @return 12P by H transforms in the Rig layout
Eigen::MatrixXd solve_transforms(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses,
                                 const Eigen::MatrixXd& coords, const Eigen::VectorXd& omega);

}  // namespace hyperskin::detail
