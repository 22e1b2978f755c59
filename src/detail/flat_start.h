#pragma once
/// @file flat_start.h
/// Step 2's starts: the flat through the mean of the best-fitted vertices' Step-1 transforms, spanned by their
/// principal directions (PCA, as the authors start); and the coordinates that the trajectories' blend structure gives
/// (exact for an animation that is exactly linear blend skinning, without Step 1).

#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

/// Top `rank` principal directions (12P by rank, orthonormal columns) of the columns of `data` (12P by n, already
/// centred), by randomized subspace iteration (Halko, Martinsson, Tropp 2011) with a fixed seed.
Eigen::MatrixXd principal_directions(const Eigen::MatrixXd& data, int rank);

/// The PCA start: 12P by H, the mean of the transforms of the first `count` vertices of `order` plus each of their
/// H − 1 principal directions.
/// @param[in] transforms  12P by M, Step 1's transforms
/// @param[in] order       vertex indices into transforms' columns, best fitted first
Eigen::MatrixXd pca_start(const Eigen::MatrixXd& transforms, const std::vector<int>& order, int count, int handles);

/// The eigen decomposition of the trajectories' row Gram matrix Σ_i v'_i v'_iᵀ (3P by 3P), over a stratified sample of
/// kMaxTrajectoryVertices vertices beyond that many: what blend_coordinates and Step 2's reduced rows
/// (FlatSolver::reduced) both read, computed once.
struct TrajectoryGram {
  Eigen::MatrixXd matrix;   ///< 3P by 3P
  Eigen::VectorXd values;   ///< 3P eigenvalues, ascending (the squared singular values of the sampled trajectories)
  Eigen::MatrixXd vectors;  ///< 3P by 3P: column k is the eigenvector of values(k); empty until asked for
  int sampled = 0;          ///< the vertices summed (N, or the sample's size)
};

/// Most vertices whose trajectories trajectory_gram sums (a stratified sample beyond).
inline constexpr int kMaxTrajectoryVertices = 16384;

/// The Gram matrix and its eigenvalues (no eigenvectors: the eigenvalues alone cost a third, 0.04 s against 0.12 s
/// at 3P = 612).
/// @param[in] poses     3P by N deformed positions (3P ≤ 1024: beyond, blend_coordinates uses randomized subspace
///                      iteration instead)
/// @param[in] vertices  the vertices whose trajectories are summed (a stratified sample of them beyond
///                      kMaxTrajectoryVertices); empty: all N
TrajectoryGram trajectory_gram(const Eigen::MatrixXd& poses, const std::vector<int>& vertices);
/// Adds the eigenvectors to a trajectory_gram.
void add_eigenvectors(TrajectoryGram& gram);

/// What blend_coordinates finds.
struct BlendCoordinates {
  /// H by N affine coordinates (columns sum to 1), or empty where the trajectories cannot tell the 4H columns apart
  /// (4H > rows, N < 5H, or trajectories that span fewer than 4H dimensions to 1e-10 of the largest singular value:
  /// identical poses, fewer distinct bones than H), for H < 2 or H > 64 (its eigensolve grows as H³), where the
  /// coordinates do not span H − 1 dimensions, or where the solve is not finite.
  Eigen::MatrixXd coords;
  /// Where the trajectories span k < min(4H, rows) dimensions to 1e-6 of the largest singular value (k ≥ 8) across
  /// a clear gap (rank_deficient), fewer than their distinct rows (exactly identical poses leave dimensions out too),
  /// with ⌈k/4⌉ < H and 4⌈k/4⌉ ≤ rows:
  /// B = ⌈k/4⌉, the fewest bones an exact rig with these trajectories can have (B bones span at most 4B
  /// dimensions); else 0. Also where 4H > rows, and beside coordinates (directions between 1e-10 and 1e-6 of the
  /// largest singular value count for those, not for B). Not a proof of an exact rig: near repeats of poses pass.
  int fewer_bones = 0;
  /// Whether the trajectories span fewer than min(4H, rows) dimensions to 1e-6 of the largest singular value, with
  /// the rest at least 1e6 below the smallest one they span (a clear gap, as rounding leaves; not on real data with
  /// near repeats of poses, such as horse-gallop's).
  bool rank_deficient = false;
};

/// Every vertex's affine coordinates on the flat of the linear blend skinning that the trajectories hold, up to an
/// affine map of the coordinates. An exact rig's trajectories are v'_i = G (w_i ⊗ v̄_i), G (3P by 4H) holding every
/// handle's four transform columns. So they span 4H dimensions (U, their top 4H left singular vectors; c_i = Uᵀv'_i
/// = A (w_i ⊗ v̄_i) with A = UᵀG), and every 4 by 4H row block X of A⁻¹ maps c_i to a multiple of v̄_i. That is
/// linear in X: the H eigenvectors of smallest eigenvalue of Σ_i c_i c_iᵀ ⊗ (I − v̂_i v̂_iᵀ) (v̂_i = v̄_i / |v̄_i|)
/// span the true blocks, and u_iq = v̂_iᵀ X_q c_i / |v̄_i| are the weights up to a linear map, which one linear
/// functional (ℓᵀu_i = 1, least squares) turns into affine coordinates. For an animation that is not exactly skinning
/// it is a least-squares guess, one start among the others.
/// The coordinates are centred and whitened (unit covariance of the last H − 1). Above 16384 vertices the sums
/// are taken over a stratified sample of them.
/// @param[in] vbar   4 by N homogeneous rest positions (N ≥ 5H)
/// @param[in] poses  3P by N deformed positions
/// @param[in] homogeneous_row  use the trajectories with one more row, 1 for every vertex (the transforms' fourth
///            row (0, 0, 0, 1), which Σw = 1 reproduces): a bone whose translation is zero in every pose spans 3
///            dimensions of the poses alone, 4 with it. Then rows = 3P + 1 (else 3P) above.
/// @param[in] gram   optional: trajectory_gram(poses), computed once elsewhere (read only without the homogeneous
///            row; its eigenvectors if it has them, else the eigensolve of its matrix)
BlendCoordinates blend_coordinates(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int handles,
                                   bool homogeneous_row = false, const TrajectoryGram* gram = nullptr);

}  // namespace hyperskin::detail
