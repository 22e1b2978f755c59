#include <hyperskin/metrics.h>

#include <cmath>

namespace hyperskin {

Metrics compare_animations(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses,
                           const Eigen::MatrixXd& reconstructed) {
  const int n = static_cast<int>(poses.cols()), P = static_cast<int>(poses.rows() / 3);
  if (reconstructed.rows() != poses.rows() || reconstructed.cols() != n || rest.rows() != n || n == 0 || P == 0)
    throw Error(ErrorCode::InvalidArgument, "compare_animations: the two animations have different sizes");
  Metrics m;
  // Distances are measured in diagonals before they are squared, so that coordinates beyond 1e154 (or below 1e-154)
  // neither overflow nor underflow; stableNorm for the same reason.
  m.diagonal = (rest.colwise().maxCoeff() - rest.colwise().minCoeff()).stableNorm();
  const double d = m.diagonal > 0 ? m.diagonal : 1.0;
  double squared = 0, spread = 0, distance_sum = 0;  // in diagonals
  for (int p = 0; p < P; ++p) {
    const auto a = poses.middleRows(3 * p, 3);
    const auto b = reconstructed.middleRows(3 * p, 3);
    const Eigen::Vector3d centroid = a.rowwise().mean();
    spread += ((a.colwise() - centroid) / d).squaredNorm();
    const Eigen::RowVectorXd dist = ((a - b) / d).colwise().norm();
    squared += dist.squaredNorm();
    distance_sum += dist.sum();
    m.max_distance = std::max(m.max_distance, dist.maxCoeff());
  }
  m.e_rms = 1000.0 * std::sqrt(squared / (3.0 * n * P)) * 2.0;
  m.kg_error = spread > 0 ? 100.0 * std::sqrt(squared / spread) : 0.0;
  m.mean_distance = distance_sum / (static_cast<double>(n) * P);
  return m;
}

WeightStats weight_stats(const Eigen::MatrixXd& weights) {
  WeightStats s;
  if (weights.size() == 0) return s;
  s.min = weights.minCoeff();
  s.max = weights.maxCoeff();
  s.max_row_sum_error = (weights.rowwise().sum().array() - 1.0).abs().maxCoeff();
  const Eigen::VectorXi nonzeros = (weights.array() > 1e-5).cast<int>().rowwise().sum();
  s.mean_nonzeros = nonzeros.cast<double>().mean();
  s.max_nonzeros = nonzeros.maxCoeff();
  s.mean_above_tenth = (weights.array() > 0.1).cast<double>().rowwise().sum().mean();
  return s;
}

double bits_per_vertex_frame(int vertices, int poses, int handles) {
  return 32.0 * 12.0 * handles / vertices + 32.0 * handles / poses;
}

}  // namespace hyperskin
