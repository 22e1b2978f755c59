#include <hyperskin/skinning.h>
#include <hyperskin/synthetic.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <random>

namespace hyperskin {

SyntheticAnimation make_synthetic_animation(const SyntheticOptions& o) {
  if (o.handles < 1 || o.poses < 1 || o.rings < 2 || o.segments < 3)
    throw Error(ErrorCode::InvalidArgument, "synthetic animation: handles, poses ≥ 1, rings ≥ 2, segments ≥ 3");
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::normal_distribution<double> gauss;
  const int n = o.rings * o.segments, H = o.handles, P = o.poses;
  const double length = 4.0, radius = 0.5, pi = std::acos(-1.0);

  SyntheticAnimation out;
  Animation& anim = out.animation;
  anim.rest.resize(n, 3);
  for (int r = 0; r < o.rings; ++r)
    for (int s = 0; s < o.segments; ++s) {
      const double x = length * r / (o.rings - 1), a = 2 * pi * s / o.segments;
      // A slightly wavy radius, so that no one-ring is exactly planar along the whole tube.
      const double rad = radius * (1.0 + 0.15 * std::sin(3.0 * x) * std::cos(2.0 * a));
      anim.rest.row(r * o.segments + s) << x - length / 2, rad * std::cos(a), rad * std::sin(a);
    }
  anim.faces.resize(2 * (o.rings - 1) * o.segments, 3);
  for (int r = 0, f = 0; r + 1 < o.rings; ++r)
    for (int s = 0; s < o.segments; ++s) {
      const int a = r * o.segments + s, b = r * o.segments + (s + 1) % o.segments;
      anim.faces.row(f++) << a, b, a + o.segments;
      anim.faces.row(f++) << b, b + o.segments, a + o.segments;
    }

  // Weights: Gaussian falloff from each bone's centre along the axis, modulated around the tube, normalised.
  Eigen::MatrixXd centres(H, 3);
  for (int j = 0; j < H; ++j) centres.row(j) << length * ((j + 0.5) / H - 0.5), 0, 0;
  const double sigma = 0.6 * length / H;
  Eigen::VectorXd phase(H), swirl(H);
  for (int j = 0; j < H; ++j) phase(j) = pi * uniform(rng), swirl(j) = 0.3 * std::abs(uniform(rng));
  out.truth.weights.resize(n, H);
  for (int i = 0; i < n; ++i) {
    const double angle = std::atan2(anim.rest(i, 2), anim.rest(i, 1));
    for (int j = 0; j < H; ++j) {
      const double t = (anim.rest(i, 0) - centres(j, 0)) / sigma;
      const double falloff = std::exp(-t * t) * (1.0 + swirl(j) * std::sin(angle + phase(j)));
      out.truth.weights(i, j) = o.weight_cutoff > 0 ? std::max(falloff - o.weight_cutoff, 0.0) : falloff + 1e-12;
    }
    if (out.truth.weights.row(i).sum() == 0) {  // past the cutoff of every bone: the nearest bone alone
      Eigen::Index j;
      (centres.col(0).array() - anim.rest(i, 0)).abs().minCoeff(&j);
      out.truth.weights(i, j) = 1.0;
    }
    out.truth.weights.row(i) /= out.truth.weights.row(i).sum();
  }

  // Transforms: a rotation about the bone's centre, a translation, and a small random linear distortion.
  out.truth.transforms.resize(12 * P, H);
  for (int p = 0; p < P; ++p)
    for (int j = 0; j < H; ++j) {
      const Eigen::Vector3d axis = Eigen::Vector3d(uniform(rng), uniform(rng), uniform(rng)).normalized();
      Eigen::Matrix3d linear = Eigen::AngleAxisd(o.max_angle * uniform(rng), axis).toRotationMatrix();
      Eigen::Matrix3d distortion = Eigen::Matrix3d::Identity();
      for (int k = 0; k < 9; ++k) distortion.data()[k] += o.affine * uniform(rng);
      linear = linear * distortion;
      const Eigen::Vector3d c = centres.row(j).transpose();
      const Eigen::Vector3d shift(0.2 * uniform(rng), 0.2 * uniform(rng), 0.2 * uniform(rng));
      const Eigen::Vector3d translation = c - linear * c + shift;
      Eigen::Matrix<double, 3, 4> t;
      t << linear, translation;
      out.truth.set_transform(p, j, t);
    }

  anim.poses = skin(anim.rest, out.truth);
  if (o.noise > 0)
    for (int k = 0; k < anim.poses.size(); ++k) anim.poses.data()[k] += o.noise * length * gauss(rng);
  for (int p = 0; p < P; ++p) {
    char name[32];
    std::snprintf(name, sizeof name, "%04d", p + 1);
    anim.pose_names.emplace_back(name);
  }
  return out;
}

}  // namespace hyperskin
