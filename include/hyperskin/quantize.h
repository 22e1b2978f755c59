#pragma once
/// @file quantize.h
/// A rig's weights and transforms as integers, for compact storage (io/hsk.h). What decoded() returns is exactly what
/// a decoder rebuilds, so the error of a quantised rig can be measured before it is stored.

#include <hyperskin/types.h>

#include <cstdint>
#include <vector>

namespace hyperskin {

/// Weights as integers in units of 1/Q, Q = 2^bits − 1: weight (i, j) is q(j, i)/Q for the first H − 1 handles, and
/// the last handle's is whatever makes the row sum to one, (Q − Σ_j q(j, i))/Q. The integers may be negative or
/// above Q (quantisation with error feedback can overshoot a little); decoded rows always sum to one.
struct QuantizedWeights {
  int bits = 0;                  ///< 1..20
  int vertices = 0, handles = 0;
  std::vector<int32_t> values;   ///< (H − 1)·N, handle-major: entry j·N + i is q(j, i)
  /// N by H weights.
  Eigen::MatrixXd decoded() const;
  /// The most non-zero weights of any vertex.
  int max_influences() const;
};

/// Each weight rounded to the nearest 1/Q, the rounding's leftover units going to the largest remainders (so rows
/// stay non-negative and sum to one). Weights below half a step become 0.
/// @param[in] weights  N by H, rows ≥ 0 summing to 1
/// @throws Error(InvalidArgument) for bits outside [1, 20].
QuantizedWeights quantize_weights(const Eigen::MatrixXd& weights, int bits);

/// The same, with error feedback: each vertex's weights are rounded one at a time, the ones still to round moving to
/// make up for the rounding so far in the vertex's positions over all poses (Babai's nearest-plane rounding in the
/// metric of the vertex's skinning matrix [T_{p,j} v̄_i]). Zero weights stay zero. On horse-gallop H=64 this lowers
/// the error of the decoded rig 3 to 4 times below plain rounding at 12 to 18 bits (README, "Compression").
/// @param[in] rest        N by 3 rest positions
/// @param[in] transforms  12P by H, the transforms the weights will be used with
QuantizedWeights quantize_weights(const Eigen::MatrixXd& weights, int bits, const Eigen::MatrixXd& rest,
                                  const Eigen::MatrixXd& transforms);

/// Transforms as integers: entry r (row-major in the 3×4) of handle j in pose p is low + q · step, with one (low, step)
/// pair of 32-bit floats per handle and entry, covering that entry's range over the poses.
struct QuantizedTransforms {
  int bits = 0;                  ///< 1..24
  int poses = 0, handles = 0;
  std::vector<float> low, step;  ///< 12·H: entry 12·j + r
  std::vector<uint32_t> values;  ///< 12·H·P: entry (12·j + r)·P + p, each below 2^bits
  /// 12P by H transforms (the Rig layout).
  Eigen::MatrixXd decoded() const;
};

/// @param[in] transforms  12P by H (the Rig layout)
/// @throws Error(InvalidArgument) for bits outside [1, 24] or non-finite transforms.
QuantizedTransforms quantize_transforms(const Eigen::MatrixXd& transforms, int bits);

}  // namespace hyperskin
