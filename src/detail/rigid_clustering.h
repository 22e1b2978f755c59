#pragma once
/// @file rigid_clustering.h
/// The rigid refinement's start: vertices clustered by how they move, each cluster's rigid motion per pose (weighted
/// Procrustes), and k-means rounds with rigid motions (as in Le & Deng 2012). Also the weighted Procrustes solve that
/// the rigid transform step shares.

#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

/// The rotation + translation [R | t] minimising Σ_i a_i |R x_i + t − y_i|², from its weighted sums: sw = Σ a_i,
/// sx = Σ a_i x_i, sy = Σ a_i y_i, syx = Σ a_i y_i x_iᵀ (sw > 0).
Eigen::Matrix<double, 3, 4> weighted_procrustes(double sw, const Eigen::Vector3d& sx, const Eigen::Vector3d& sy,
                                                const Eigen::Matrix3d& syx);

/// H clusters of the vertices by their trajectories (rest and deformed positions): seeds by farthest-point sampling,
/// each vertex joining the nearest, then Lloyd iterations.
/// @param[in] vbar   4 by N homogeneous rest positions
/// @param[in] poses  3P by N deformed positions
/// @return N labels in [0, H)
std::vector<int> trajectory_clusters(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int handles);

/// Every handle's transforms in every pose: the rigid motion of the vertices labelled with it. A handle with fewer
/// than 3 vertices cannot fix a rotation: with `fallback` (H by N weights) it uses every vertex weighted by W(i,j)²,
/// otherwise it keeps its transforms.
/// @param[in,out] transforms  12P by H
void fit_cluster_motions(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, const std::vector<int>& label,
                         const Eigen::MatrixXd* fallback, Eigen::MatrixXd& transforms);

/// k-means with rigid motions (Le & Deng 2012): every handle's transforms become the rigid motion of the vertices
/// labelled with it (fit_cluster_motions), then up to `rounds` rounds of relabel_by_motion and fitting again, until no
/// vertex changes cluster.
/// @param[in]     fallback    as for fit_cluster_motions (H by N weights, or null)
/// @param[in,out] label       N labels in [0, H)
/// @param[in,out] transforms  12P by H (a handle that no cluster fits keeps its own)
void rigid_kmeans(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, int rounds, const Eigen::MatrixXd* fallback,
                  std::vector<int>& label, Eigen::MatrixXd& transforms);

/// Elkan's bounds (Elkan 2003) carried from one round of relabel_by_motion to the next: for every vertex an upper
/// bound on the distance |M_j v̄_i − v'_i| of its own handle's motion and a lower bound on every other handle's, and
/// the transforms at which they hold. A round moves them by how much each motion changed; a vertex whose upper bound
/// stays below all its lower ones keeps its handle without computing a distance.
struct MotionBounds {
  std::vector<double> upper, lower;  // N; N by H (vertex-major)
  Eigen::MatrixXd transforms;        // 12P by H; empty: no bounds yet
  int computed = 0;                  // the vertices whose distances the last round computed
};

/// One k-means round with rigid motions: every vertex joins the handle whose transforms explain its trajectory best.
/// With `bounds` (empty at the first round) the vertices that the bounds settle are skipped: the same labels, as
/// every skipped vertex's own handle is provably the nearest.
/// @return the number of vertices that changed cluster
int relabel_by_motion(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses, const Eigen::MatrixXd& transforms,
                      std::vector<int>& label, MotionBounds* bounds = nullptr);

}  // namespace hyperskin::detail
