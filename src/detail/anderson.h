#pragma once
/// @file anderson.h
/// Anderson acceleration (type II, Walker and Ni 2011; as for local–global solvers in Peng et al. 2018, "Anderson
/// acceleration for geometry optimization and physics simulation") of a fixed-point iteration x ← G(x): from the last
/// m + 1 images g_k = G(x_k) and residuals f_k = g_k − x_k, the next point is
///   x_{k+1} = g_k − ΔG γ,  γ = argmin |f_k − ΔF γ|²,
/// with ΔF, ΔG the differences of successive residuals and images. On a linear map it is GMRES-like; on the
/// refinement's passes it learns the slow, coupled direction that alternating weights and transforms crawl along.
/// The caller keeps the result only where its objective is lower (Peng et al.'s safeguard), else G(x_k).

#include <Eigen/Core>
#include <vector>

namespace hyperskin::detail {

class Anderson {
 public:
  /// @param[in] memory  m ≥ 1: the differences kept
  explicit Anderson(int memory) : memory_(memory) {}

  /// Records x_k and its image g_k = G(x_k) (vectors of one length d, the same on every call) and returns the
  /// accelerated point x_{k+1}, or an empty vector where there is no history yet (the first call) or the least
  /// squares is not finite: then the plain image g_k is the next point.
  Eigen::VectorXd next(const Eigen::VectorXd& x, const Eigen::VectorXd& g);

 private:
  int memory_;
  std::vector<Eigen::VectorXd> images_, residuals_;  // the last m + 1 g_k and f_k, oldest first
};

}  // namespace hyperskin::detail
