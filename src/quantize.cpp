// Quantisation of a rig's weights and transforms (quantize.h).
#include <hyperskin/quantize.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "detail/parallel.h"

namespace hyperskin {
namespace {

void check_weight_bits(int bits) {
  if (bits < 1 || bits > 20) throw Error(ErrorCode::InvalidArgument, "quantize_weights: bits must be in [1, 20]");
}

QuantizedWeights empty_weights(int n, int H, int bits) {
  QuantizedWeights out;
  out.bits = bits, out.vertices = n, out.handles = H;
  out.values.assign(static_cast<size_t>(H - 1) * n, 0);
  return out;
}

/// Integers summing to Q from values that sum to Q: each rounded down, and the units left over given to the largest
/// remainders (ties: the earlier value).
std::vector<int64_t> round_largest_remainders(const std::vector<double>& scaled, int64_t Q) {
  const int m = static_cast<int>(scaled.size());
  std::vector<int64_t> q(m);
  std::vector<double> remainder(m);
  int64_t left = Q;
  for (int k = 0; k < m; ++k) {
    const double base = std::floor(scaled[k]);
    q[k] = static_cast<int64_t>(base);
    remainder[k] = scaled[k] - base;
    left -= q[k];
  }
  std::vector<int> order(m);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return remainder[a] > remainder[b]; });
  for (int k = 0; left > 0; ++k, --left) ++q[order[k % m]];
  return q;
}

/// Stores vertex i's integers (H of them, summing to Q): all but the last handle's.
void store(QuantizedWeights& out, int i, const std::vector<int64_t>& q) {
  for (int j = 0; j + 1 < out.handles; ++j) out.values[static_cast<size_t>(j) * out.vertices + i] = static_cast<int32_t>(q[j]);
}

}  // namespace

Eigen::MatrixXd QuantizedWeights::decoded() const {
  const double Q = static_cast<double>((int64_t(1) << bits) - 1);
  Eigen::MatrixXd w(vertices, handles);
  for (int i = 0; i < vertices; ++i) {
    int64_t rest = (int64_t(1) << bits) - 1;
    for (int j = 0; j + 1 < handles; ++j) {
      const int64_t q = values[static_cast<size_t>(j) * vertices + i];
      w(i, j) = q / Q;
      rest -= q;
    }
    w(i, handles - 1) = rest / Q;
  }
  return w;
}

int QuantizedWeights::max_influences() const {
  const Eigen::MatrixXd w = decoded();
  int most = 0;
  for (Eigen::Index i = 0; i < w.rows(); ++i) most = std::max(most, static_cast<int>((w.row(i).array() != 0).count()));
  return most;
}

QuantizedWeights quantize_weights(const Eigen::MatrixXd& weights, int bits) {
  check_weight_bits(bits);
  const int n = static_cast<int>(weights.rows()), H = static_cast<int>(weights.cols());
  const int64_t Q = (int64_t(1) << bits) - 1;
  QuantizedWeights out = empty_weights(n, H, bits);
  std::vector<double> scaled(H);
  for (int i = 0; i < n; ++i) {
    const double sum = std::max(weights.row(i).sum(), 1e-300);
    for (int j = 0; j < H; ++j) scaled[j] = std::max(0.0, weights(i, j)) / sum * static_cast<double>(Q);
    store(out, i, round_largest_remainders(scaled, Q));
  }
  return out;
}

QuantizedWeights quantize_weights(const Eigen::MatrixXd& weights, int bits, const Eigen::MatrixXd& rest,
                                  const Eigen::MatrixXd& transforms) {
  check_weight_bits(bits);
  const int n = static_cast<int>(weights.rows()), H = static_cast<int>(weights.cols());
  const int P = static_cast<int>(transforms.rows() / 12);
  if (rest.rows() != n || rest.cols() != 3 || transforms.cols() != H || transforms.rows() != 12 * P)
    throw Error(ErrorCode::InvalidArgument, "quantize_weights: the sizes of weights, rest and transforms disagree");
  const int64_t Q = (int64_t(1) << bits) - 1, limit = 8 * (Q + 1);
  QuantizedWeights out = empty_weights(n, H, bits);
  detail::parallel_blocks(n, 256, [&](int b, int e) {
    std::vector<int> support;
    std::vector<int64_t> q(H);
    Eigen::MatrixXd moved;  // 3P by |S|: T_{p,j} v̄_i for the vertex's support
    Eigen::MatrixXd A;
    for (int i = b; i < e; ++i) {
      support.clear();
      for (int j = 0; j < H; ++j)
        if (weights(i, j) > 0) support.push_back(j);
      std::fill(q.begin(), q.end(), 0);
      if (support.empty()) support.push_back(H - 1);
      // The reference handle takes what the others leave: the last handle if the vertex uses it (it is implied in
      // the file), else the vertex's largest weight.
      int reference = support.back() == H - 1
                          ? H - 1
                          : *std::max_element(support.begin(), support.end(),
                                              [&](int x, int y) { return weights(i, x) < weights(i, y); });
      std::erase(support, reference);
      const int m = static_cast<int>(support.size());
      if (m > 0) {
        const Eigen::Vector4d v(rest(i, 0), rest(i, 1), rest(i, 2), 1.0);
        moved.resize(3 * P, m + 1);
        for (int p = 0; p < P; ++p)
          for (int r = 0; r < 3; ++r) {
            for (int k = 0; k < m; ++k) moved(3 * p + r, k) = transforms.col(support[k]).segment<4>(12 * p + 4 * r).dot(v);
            moved(3 * p + r, m) = transforms.col(reference).segment<4>(12 * p + 4 * r).dot(v);
          }
        A = moved.leftCols(m).colwise() - moved.col(m);
        Eigen::MatrixXd gram = A.transpose() * A;
        gram.diagonal().array() += 1e-12 * gram.trace() / m + 1e-300;
        const Eigen::LLT<Eigen::MatrixXd> llt(gram);
        const Eigen::MatrixXd R = llt.matrixU();
        Eigen::VectorXd x(m);
        for (int k = 0; k < m; ++k) x[k] = weights(i, support[k]) * static_cast<double>(Q);
        const Eigen::VectorXd z = R * x;
        Eigen::VectorXd y(m);
        for (int k = m - 1; k >= 0; --k) {
          double s = z[k];
          for (int l = k + 1; l < m; ++l) s -= R(k, l) * y[l];
          y[k] = std::clamp(std::round(s / R(k, k)), double(-limit), double(limit));
        }
        // Plain rounding with the largest remainders (as the other quantize_weights) can still be closer: keep the
        // better of the two for this vertex, in its own metric.
        Eigen::VectorXd plain(m);
        {
          const double total = std::max(weights.row(i).sum(), 1e-300);
          std::vector<double> scaled(m + 1);
          for (int k = 0; k <= m; ++k)
            scaled[k] = std::max(0.0, weights(i, k < m ? support[k] : reference)) / total * static_cast<double>(Q);
          const std::vector<int64_t> rounded = round_largest_remainders(scaled, Q);
          for (int k = 0; k < m; ++k) plain[k] = static_cast<double>(rounded[k]);
        }
        if ((R * (plain - x)).squaredNorm() < (R * (y - x)).squaredNorm()) y = plain;
        for (int k = 0; k < m; ++k) q[support[k]] = static_cast<int64_t>(y[k]);
      }
      int64_t sum = 0;
      for (const int j : support) sum += q[j];
      q[reference] = Q - sum;
      store(out, i, q);
    }
  });
  return out;
}

Eigen::MatrixXd QuantizedTransforms::decoded() const {
  Eigen::MatrixXd t(12 * poses, handles);
  for (int j = 0; j < handles; ++j)
    for (int r = 0; r < 12; ++r) {
      const double low_value = low[12 * j + r], step_value = step[12 * j + r];
      for (int p = 0; p < poses; ++p)
        t(12 * p + r, j) = low_value + values[(static_cast<size_t>(12) * j + r) * poses + p] * step_value;
    }
  return t;
}

QuantizedTransforms quantize_transforms(const Eigen::MatrixXd& transforms, int bits) {
  if (bits < 1 || bits > 24) throw Error(ErrorCode::InvalidArgument, "quantize_transforms: bits must be in [1, 24]");
  if (!transforms.allFinite()) throw Error(ErrorCode::InvalidArgument, "quantize_transforms: non-finite transforms");
  const int P = static_cast<int>(transforms.rows() / 12), H = static_cast<int>(transforms.cols());
  const uint32_t top = (1u << bits) - 1;
  QuantizedTransforms out;
  out.bits = bits, out.poses = P, out.handles = H;
  out.low.resize(12 * H);
  out.step.resize(12 * H);
  out.values.resize(static_cast<size_t>(12) * H * P);
  for (int j = 0; j < H; ++j)
    for (int r = 0; r < 12; ++r) {
      double lo = std::numeric_limits<double>::infinity(), hi = -lo;
      for (int p = 0; p < P; ++p) lo = std::min(lo, transforms(12 * p + r, j)), hi = std::max(hi, transforms(12 * p + r, j));
      const float low = static_cast<float>(lo), step = static_cast<float>((hi - lo) / top);
      out.low[12 * j + r] = low;
      out.step[12 * j + r] = step;
      for (int p = 0; p < P; ++p) {
        const double q = step > 0 ? std::round((transforms(12 * p + r, j) - low) / step) : 0.0;
        out.values[(static_cast<size_t>(12) * j + r) * P + p] = static_cast<uint32_t>(std::clamp(q, 0.0, double(top)));
      }
    }
  return out;
}

}  // namespace hyperskin
