#pragma once
/// @file metrics.h
/// Error measures of a reconstruction (as ../shared/data/README.md defines them) and rig statistics.

#include <hyperskin/types.h>

#include <vector>

namespace hyperskin {

struct Metrics {
  /// E_RMS = 1000 · |A − A'|_F / sqrt(3·N·P) / (d/2), d = the rest pose's bounding-box diagonal.
  double e_rms = 0;
  /// Karni–Gotsman error 100 · |A − A'|_F / |A − Ā|_F, Ā = every vertex replaced by its pose's centroid.
  double kg_error = 0;
  double max_distance = 0;   ///< the largest per-vertex, per-pose distance |a − a'|, divided by d
  double mean_distance = 0;  ///< the mean per-vertex, per-pose distance, divided by d
  double rms_distance = 0;   ///< the root mean square of the per-vertex, per-pose distances, divided by d
  double diagonal = 0;       ///< d
  /// P: each pose's E_RMS (the same measure over that pose's N vertices).
  std::vector<double> pose_e_rms;
  /// N: each vertex's RMS distance over the poses, divided by d.
  Eigen::VectorXd vertex_rms;
};

/// Summary statistics of Metrics::vertex_rms (in diagonals): mean, median, 90th and 99th percentiles, maximum.
struct VertexErrorStats {
  double mean = 0, median = 0, p90 = 0, p99 = 0, max = 0;
};
VertexErrorStats vertex_error_stats(const Eigen::VectorXd& vertex_rms);

/// d, the length of the bounding-box diagonal of the positions (N by 3); stableNorm, so that coordinates beyond
/// 1e154 do not overflow.
double bounding_box_diagonal(const Eigen::MatrixXd& positions);

/// E_RMS from the squared error Σ |a − a'|² over N vertices and P poses, for a rest diagonal d (metrics.h's formula).
double e_rms_from_squared_error(double squared_error, int vertices, int poses, double diagonal);

/// @param[in] rest           N by 3 rest positions (for the diagonal)
/// @param[in] poses          3P by N input positions
/// @param[in] reconstructed  3P by N reconstructed positions
Metrics compare_animations(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses,
                           const Eigen::MatrixXd& reconstructed);

/// The same metrics for the rig's skin (skin.h) of the rest pose (or of the rig's own rest, Rig::rest_or), without
/// forming the 3P by N reconstruction: a block of vertices at a time, so a huge animation needs no second copy.
/// @param[in] rest   N by 3 rest positions (the diagonal, and the skin's rest unless the rig has its own)
/// @param[in] poses  3P by N input positions
/// @param[in] rig    N by H weights, 12P by H transforms
Metrics compare_to_rig(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses, const Rig& rig);

struct WeightStats {
  double min = 0, max = 0;       ///< smallest and largest weight
  double max_row_sum_error = 0;  ///< max_i |Σ_j W(i,j) − 1|
  double mean_nonzeros = 0;      ///< mean count per vertex of weights > 1e-5
  int max_nonzeros = 0;          ///< largest count per vertex of weights > 1e-5
  double mean_above_tenth = 0;   ///< mean count per vertex of weights > 0.1
};

/// @param[in] weights  N by H
WeightStats weight_stats(const Eigen::MatrixXd& weights);

/// Bits per vertex per frame of a dense rig stored as 32-bit floats: 32·12·H/N + 32·H/P (the authors' amortised bpvf).
double bits_per_vertex_frame(int vertices, int poses, int handles);

}  // namespace hyperskin
