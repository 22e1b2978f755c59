#include <hyperskin/metrics.h>

#include <algorithm>
#include <cmath>

#include "detail/parallel.h"
#include "detail/skinning_kernel.h"

namespace hyperskin {

namespace {

/// The metrics of `poses` against a reconstruction that reconstruct(b, e) returns one block of vertices at a time
/// (3P by e − b), so that the whole reconstruction never has to exist at once. Blocks and the order of their partial
/// sums are fixed (detail/parallel.h): the result does not depend on the thread count.
template <class Reconstruct>
Metrics block_metrics(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses, Reconstruct&& reconstruct) {
  const int n = static_cast<int>(poses.cols()), P = static_cast<int>(poses.rows() / 3);
  Metrics m;
  // Distances are measured in diagonals before they are squared, so that coordinates beyond 1e154 (or below 1e-154)
  // neither overflow nor underflow.
  m.diagonal = bounding_box_diagonal(rest);
  const double d = m.diagonal > 0 ? m.diagonal : 1.0;
  const Eigen::VectorXd centroids = poses.rowwise().mean();  // 3P: every pose's centroid
  struct Sums {
    double squared = 0, spread = 0, distance_sum = 0, max_distance = 0;  // in diagonals
    std::vector<double> pose_squared;                                     // P
    Sums& operator+=(const Sums& o) {
      squared += o.squared, spread += o.spread, distance_sum += o.distance_sum;
      max_distance = std::max(max_distance, o.max_distance);
      for (size_t p = 0; p < pose_squared.size(); ++p) pose_squared[p] += o.pose_squared[p];
      return *this;
    }
  };
  m.vertex_rms = Eigen::VectorXd::Zero(n);  // the squared distances first, each vertex in its own block
  const Sums sums = detail::parallel_block_sum<Sums>(
      n, detail::kVertexBlock, [&] { return Sums{0, 0, 0, 0, std::vector<double>(static_cast<size_t>(P), 0.0)}; },
      [&](int b, int e, Sums& out) {
        const Eigen::MatrixXd rebuilt = reconstruct(b, e);
        for (int p = 0; p < P; ++p) {
          const auto a = poses.block(3 * p, b, 3, e - b);
          out.spread += ((a.colwise() - centroids.segment<3>(3 * p)) / d).squaredNorm();
          const Eigen::RowVectorXd dist = ((a - rebuilt.middleRows(3 * p, 3)) / d).colwise().norm();
          out.squared += dist.squaredNorm();
          out.pose_squared[p] += dist.squaredNorm();
          out.distance_sum += dist.sum();
          out.max_distance = std::max(out.max_distance, dist.maxCoeff());
          m.vertex_rms.segment(b, e - b) += dist.transpose().cwiseAbs2();
        }
      });
  m.vertex_rms = (m.vertex_rms / P).cwiseSqrt();
  for (int p = 0; p < P; ++p) m.pose_e_rms.push_back(e_rms_from_squared_error(sums.pose_squared[p], n, 1, 1.0));
  m.e_rms = e_rms_from_squared_error(sums.squared, n, P, 1.0);  // the sums are in diagonals already
  m.kg_error = sums.spread > 0 ? 100.0 * std::sqrt(sums.squared / sums.spread) : 0.0;
  m.mean_distance = sums.distance_sum / (static_cast<double>(n) * P);
  m.rms_distance = std::sqrt(sums.squared / (static_cast<double>(n) * P));
  m.max_distance = sums.max_distance;
  return m;
}

}  // namespace

double bounding_box_diagonal(const Eigen::MatrixXd& positions) {
  if (positions.rows() == 0) return 0;
  return (positions.colwise().maxCoeff() - positions.colwise().minCoeff()).stableNorm();
}

double e_rms_from_squared_error(double squared_error, int vertices, int poses, double diagonal) {
  return 1000.0 * std::sqrt(squared_error / (3.0 * vertices * poses)) * 2.0 / diagonal;
}

Metrics compare_animations(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses,
                           const Eigen::MatrixXd& reconstructed) {
  const int n = static_cast<int>(poses.cols()), P = static_cast<int>(poses.rows() / 3);
  if (reconstructed.rows() != poses.rows() || reconstructed.cols() != n || rest.rows() != n || n == 0 || P == 0)
    throw Error(ErrorCode::InvalidArgument, "compare_animations: the two animations have different sizes");
  return block_metrics(rest, poses, [&](int b, int e) { return Eigen::MatrixXd(reconstructed.middleCols(b, e - b)); });
}

Metrics compare_to_rig(const Eigen::MatrixXd& rest, const Eigen::MatrixXd& poses, const Rig& rig) {
  const int n = static_cast<int>(poses.cols()), P = static_cast<int>(poses.rows() / 3);
  const Eigen::MatrixXd& skin_rest = rig.rest_or(rest);
  if (rest.rows() != n || n == 0 || P == 0 || rig.num_poses() != P || rig.weights.rows() != n ||
      skin_rest.rows() != n || skin_rest.cols() != 3 || rig.transforms.cols() != rig.weights.cols())
    throw Error(ErrorCode::InvalidArgument, "compare_to_rig: the animation and the rig have different sizes");
  return block_metrics(rest, poses, [&](int b, int e) {
    return detail::skin_block(rig.transforms, rig.weights.middleRows(b, e - b).transpose(),
                              [&](Eigen::Index k) { return skin_rest.row(b + k).transpose(); });
  });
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

VertexErrorStats vertex_error_stats(const Eigen::VectorXd& vertex_rms) {
  VertexErrorStats s;
  if (vertex_rms.size() == 0) return s;
  std::vector<double> v(vertex_rms.data(), vertex_rms.data() + vertex_rms.size());
  std::sort(v.begin(), v.end());
  auto quantile = [&](double q) { return v[static_cast<size_t>(std::min<double>(v.size() - 1, std::floor(q * (v.size() - 1) + 0.5)))]; };
  s.mean = vertex_rms.mean();
  s.median = quantile(0.5);
  s.p90 = quantile(0.9);
  s.p99 = quantile(0.99);
  s.max = v.back();
  return s;
}

double bits_per_vertex_frame(int vertices, int poses, int handles) {
  return 32.0 * 12.0 * handles / vertices + 32.0 * handles / poses;
}

}  // namespace hyperskin
