#pragma once
/// @file refiner.h
/// The refinement's state (transforms, weights, rest positions) and its exact block steps on the objective
///   E(W, T, V) = Σ_i |Σ_j W(i,j) T_j v̄_i − v'_i|²  (+ λ_s Σ_{edges ik} |W(i,:) − W(k,:)|²),
/// which refine_rig (refine.cpp) alternates. A Refiner is copied to try a step and keep the better state.

#include <hyperskin/refine.h>

#include <vector>

#include "mesh_graph.h"
#include "rig_newton.h"

namespace hyperskin::detail {

/// The sums of the rigid steps (Refiner::rigid_transforms, and the skeleton's subtree rotations), from the weights
/// and the animation, the same for any transforms: per handle j, C_kj = Σ_i W(i,k) W(i,j) v̄_i v̄_iᵀ (4 by 4, the same
/// for all poses) for the handles k that share a vertex with it, and B_j = Σ_i W(i,j) v'_i v̄_iᵀ for every pose.
struct PairSums {
  std::vector<std::vector<int>> users;                ///< per handle: the vertices with a non-zero weight on it
  std::vector<std::vector<int>> neighbours;           ///< per handle j: the handles k sharing a vertex (j included)
  std::vector<std::vector<Eigen::Matrix4d>> moments;  ///< per handle j: C_kj, in the order of neighbours[j]
  std::vector<Eigen::MatrixXd> targets;               ///< per handle j: B_j, 3P by 4 (pose p in rows 3p..3p+2)
};
/// @param[in] vbar    4 by N homogeneous rest positions
/// @param[in] poses   3P by N deformed positions
/// @param[in] coords  H by N weights (one column per vertex)
PairSums pair_sums(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& coords);

class Refiner {
 public:
  /// @param[in] animation  N vertices, F faces (for smoothness), P poses (kept by reference)
  /// @param[in] start      N by H weights, 12P by H transforms; start.rest if it has its own rest positions
  Refiner(const Animation& animation, const Rig& start, const RefineOptions& options);

  /// Squared skinning error Σ_i |Σ_j W(i,j) T_j v̄_i − v'_i|².
  double squared_error() const;
  /// The smoothness term λ_s Σ_edges |W(i,:) − W(k,:)|² (each edge once).
  double smoothness_term() const;
  double objective() const { return squared_error() + smoothness_term(); }
  /// E_RMS of the reconstruction (metrics.h), with the animation's rest diagonal.
  double e_rms() const;
  /// Whether an objective is that of an exact fit: an RMS distance per coordinate below kExactDistance of the rest
  /// diagonal (refiner.cpp), where no pass can improve anything a user sees. The pass loops stop there.
  bool exact(double objective) const { return objective <= exact_objective_; }

  /// Transforms given the weights: the exact affine least squares.
  void affine_transforms();
  /// Rigid transforms given the weights: handle by handle, the rotation + translation minimising the error with the
  /// other handles fixed (weighted Procrustes), independently for every pose.
  void rigid_transforms();
  /// Replaces every transform's linear part by its nearest rotation.
  void project_to_rotations();
  /// Every (unlocked) handle's transforms become a rigid point of the affine span of all handles' transforms (in
  /// Step 3's rig: of the flat), the one that a local search started at the handle itself reaches: damped
  /// Gauss–Newton on the H affine coordinates a for Σ_p |L_p(a) − R_p(a)|² (R_p the nearest rotation of the linear
  /// part L_p), at most `iterations` steps; then the linear parts become those rotations. Its translations are the
  /// span point's. Two handles can end at the same rigid point (the caller compares this start with others). When the animation is rigid, the true bones are rigid points of the flat
  /// even where Step 3's corners are not (no vertex moves with one bone alone), and this finds them from the corners.
  void rotations_in_span(int iterations);
  /// Weights given the transforms, colour by colour (one colour without smoothness), with at most max_influences
  /// non-zeros per vertex. keep_supports (with a limit K only): each vertex's weights re-solved on its current
  /// support, without choosing the K handles again (a small QP instead of the selection's dozen; never worse).
  void weights(bool keep_supports = false);
  /// The transforms, 12P by H.
  const Eigen::MatrixXd& transforms() const { return transforms_; }
  /// Every vertex's weights become 1 on its largest weight (the first where several tie) and 0 elsewhere: the start
  /// for a weight step whose optimum is sparse while the current weights are dense. The active set then grows from
  /// one handle instead of dropping handles one by one from all H, each drop a new factorisation. Measured on
  /// horse-gallop H=30, the weight step after the flat's rigid points (rotations_in_span) from Step 3's weights:
  /// 0.26 → 0.016 s, the same objective to 6 digits.
  void harden_weights();
  /// Rest positions given the weights and transforms: per vertex Σ_p |L_p x + t_p − v'_p|², a 3 by 3 solve.
  void rest_positions();

  /// The rigid start: every handle's transforms are the rigid motion of a cluster of vertices, then `rounds` of
  /// k-means with rigid motions (rigid_clustering.h); the weights become hard (each vertex on its cluster's handle).
  /// from_weights: the clusters are every vertex's largest weight (Step 3's corners are extrapolated points of the
  /// flat, far from any rigid motion, but the vertices that a handle dominates move nearly rigidly with it);
  /// otherwise clusters of the trajectories.
  /// `given` (not from_weights): that k-means' outcome instead of running it (refine_rig's `clusters`).
  void rigid_start(int rounds, bool from_weights, const RigidClusters* given = nullptr);

  /// Moves this state (an earlier state of the same problem) past `after`: x ← x + step·(x_after − x), then back onto
  /// the constraints: rotations (rigid), and every vertex's weights ≥ 0 on its support in `after`, rescaled to sum
  /// to 1 (a vertex whose extrapolated weights vanish gets its weights in `after`). In place, so that trying an
  /// extrapolation costs no third copy of the state (each is 8·H·N bytes of weights).
  void extrapolate_past(const Refiner& after, double step);

  /// The reduced Gauss–Newton system of a joint step on the transforms (rigid or affine) and the weights
  /// (rig_newton.h) at the current state.
  RigNewtonSystem rig_newton_system(bool rigid) const;
  /// Its multiply-adds (rig_newton_work).
  double rig_newton_work(bool rigid) const { return detail::rig_newton_work(coords_, P_, rigid); }

  void set_max_influences(int k) { options_.max_influences = k; }
  /// Replaces the transforms (12P by H), for a caller that solves them itself (skeleton.cpp).
  void set_transforms(const Eigen::MatrixXd& transforms) {
    transforms_ = transforms;
    known_error_ = -1;
  }
  /// Handles whose transforms the transform steps keep (H flags; empty = none): affine_transforms solves the others
  /// for what the locked ones leave, rigid_transforms and project_to_rotations skip them.
  void set_locked(std::vector<char> locked) { locked_ = std::move(locked); }

  /// The current rig; with_rest: with the current rest positions.
  Rig rig(bool with_rest) const;

 private:
  const Eigen::MatrixXd& poses_;
  int n_, P_, H_;
  RefineOptions options_;
  Eigen::MatrixXd transforms_;  // 12P by H
  Eigen::MatrixXd coords_;      // H by N: the weights, one column per vertex
  Eigen::MatrixXd vbar_;        // 4 by N homogeneous rest positions
  Eigen::MatrixXd dense_;       // H by N: with a limit K, each vertex's last unconstrained weights (else empty)
  double exact_objective_ = 0;  // see exact()
  Eigen::VectorXd target_norms_;  // N: |v'_i|²
  // squared_error() of the current state where the last weight step found it (else −1): see weights().
  double known_error_ = -1;
  double diagonal_ = 0;  // of the animation's rest pose, for E_RMS
  double smooth_ = 0;    // λ_s in the objective's units
  Graph graph_;
  std::vector<std::vector<int>> colours_;
  std::vector<char> locked_;
};

}  // namespace hyperskin::detail
