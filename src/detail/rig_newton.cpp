#include "rig_newton.h"

#include <hyperskin/types.h>

#include <Eigen/Dense>
#include <algorithm>
#include <vector>

#include "parallel.h"

namespace hyperskin::detail {
namespace {

Eigen::Matrix3d skew(const Eigen::Vector3d& a) {
  Eigen::Matrix3d s;
  s << 0, -a(2), a(1), a(2), 0, -a(0), -a(1), a(0), 0;
  return s;
}

}  // namespace

double rig_newton_work(const Eigen::MatrixXd& coords, int poses, bool rigid) {
  const double u = motion_unknowns(rigid);
  double work = 0;
  for (Eigen::Index i = 0; i < coords.cols(); ++i) {
    const double s = static_cast<double>((coords.col(i).array() > 0).count());
    work += u * u * s * s * poses * poses * std::max(s, 1.0);
  }
  return work;
}

RigNewtonSystem rig_newton_system(const Eigen::MatrixXd& vbar, const Eigen::MatrixXd& poses,
                                  const Eigen::MatrixXd& coords, const Eigen::MatrixXd& transforms, bool rigid) {
  const int n = static_cast<int>(coords.cols()), H = static_cast<int>(coords.rows());
  const int P = static_cast<int>(poses.rows() / 3), u = motion_unknowns(rigid), m = u * H * P;
  std::vector<Eigen::Matrix<double, 3, 4>> motion(static_cast<size_t>(P) * H);
  for (int p = 0; p < P; ++p)
    for (int j = 0; j < H; ++j) motion[p * H + j] = transform_at(transforms, p, j);
  // At most 8 partial sums (each is 8m² bytes), in a fixed order: the same result for any thread count.
  RigNewtonSystem sums = parallel_block_sum<RigNewtonSystem>(
      n, std::max(kVertexBlock, (n + 7) / 8),
      [&] {
        return RigNewtonSystem{Eigen::MatrixXd::Zero(m, m), Eigen::VectorXd::Zero(m)};
      },
      [&](int b, int e, RigNewtonSystem& out) {
        std::vector<int> support, index;
        // Per vertex: jt (3P by us) the residual's derivatives by the motions of its s handles, pose p in rows
        // 3p..3p+2 (only pose p's motions act there); dw (3P by s − 1) by its weight steps with 1ᵀδw = 0 (δw_k for
        // k < s − 1, the last weight taking −Σδw_k); r the residual. Only the lower triangle of `normal` is summed.
        Eigen::MatrixXd jt, dw, points, c, z, local;
        Eigen::VectorXd r, y;
        // Where a vertex's unknowns are a fair share of all (dense weights), its elimination term goes into columns of
        // the full height, applied kChunk at a time as one symmetric rank update; elsewhere it is added entry by entry.
        constexpr int kChunk = 64;
        Eigen::MatrixXd columns;
        int used = 0;
        auto flush = [&] {
          if (used > 0) out.normal.selfadjointView<Eigen::Lower>().rankUpdate(columns.leftCols(used), -1.0);
          used = 0;
        };
        // Adds a symmetric block at the unknowns `at` (the lower triangle's entries).
        auto add = [&](const Eigen::MatrixXd& block, const int* at, double sign) {
          const int size = static_cast<int>(block.rows());
          for (int a = 0; a < size; ++a)
            for (int q = 0; q < size; ++q)
              if (at[q] >= at[a]) out.normal(at[q], at[a]) += sign * block(q, a);
        };
        for (int i = b; i < e; ++i) {
          support.clear();
          for (int j = 0; j < H; ++j)
            if (coords(j, i) > 0) support.push_back(j);
          const int s = static_cast<int>(support.size());
          if (s == 0) continue;
          const Eigen::Vector4d v = vbar.col(i);
          jt.setZero(3 * P, u * s);
          dw.resize(3 * P, s - 1);
          points.resize(3, s);
          r = -poses.col(i);
          index.resize(u * s * P);
          for (int p = 0; p < P; ++p) {
            for (int k = 0; k < s; ++k) {
              const int j = support[k];
              const double w = coords(j, i);
              const Eigen::Matrix<double, 3, 4>& t = motion[p * H + j];
              Eigen::Vector3d a;  // R x (as plain sums: GCC's AVX-512 code for the 3-vector products warns)
              for (int row = 0; row < 3; ++row) {
                a(row) = t(row, 0) * v(0) + t(row, 1) * v(1) + t(row, 2) * v(2);
                points(row, k) = a(row) + t(row, 3);
              }
              r.segment<3>(3 * p) += w * points.col(k);
              if (rigid) {  // δ(R x) = ω × (R x) = −[R x]× ω
                jt.block<3, 3>(3 * p, 6 * k) = -w * skew(a);
                jt.block<3, 3>(3 * p, 6 * k + 3) = w * Eigen::Matrix3d::Identity();
              } else {  // δ(T v̄) row by row: the step's row `row` times v̄
                for (int row = 0; row < 3; ++row)
                  for (int c = 0; c < 4; ++c) jt(3 * p + row, 12 * k + 4 * row + c) = w * v(c);
              }
              for (int t = 0; t < u; ++t) index[u * (s * p + k) + t] = u * (p * H + j) + t;
            }
            for (int k = 0; k + 1 < s; ++k) dw.block<3, 1>(3 * p, k) = points.col(k) - points.col(s - 1);
          }
          // The motions' own terms: pose p's block JᵀJ and Jᵀr. (For affine motions JᵀJ is w_jw_k v̄v̄ᵀ per row,
          // which these general products repeat 3 times over: these are small problems.)
          for (int p = 0; p < P; ++p) {
            const auto jp = jt.middleRows(3 * p, 3);
            local.noalias() = jp.transpose() * jp;
            const Eigen::VectorXd g = jp.transpose() * r.segment<3>(3 * p);
            for (int a = 0; a < u * s; ++a) out.gradient(index[u * s * p + a]) += g(a);
            add(local, index.data() + u * s * p, 1.0);
          }
          if (s < 2) continue;
          // Eliminating the weight steps: with G = dwᵀdw = LLᵀ and C (usP by s − 1) the coupling Jᵀdw, the motions'
          // system loses (C L⁻ᵀ)(C L⁻ᵀ)ᵀ and its gradient (C L⁻ᵀ)(L⁻¹ dwᵀr).
          Eigen::MatrixXd g = dw.transpose() * dw;
          g.diagonal().array() += 1e-12 * g.trace() / (s - 1) + 1e-300;
          const Eigen::LLT<Eigen::MatrixXd> llt(g);
          if (llt.info() != Eigen::Success) continue;
          const int size = u * s * P;
          c.resize(size, s - 1);
          for (int p = 0; p < P; ++p)
            c.middleRows(u * s * p, u * s).noalias() = jt.middleRows(3 * p, 3).transpose() * dw.middleRows(3 * p, 3);
          z = llt.matrixL().solve(c.transpose());  // (C L⁻ᵀ)ᵀ
          y = llt.matrixL().solve(dw.transpose() * r);
          const Eigen::VectorXd zy = z.transpose() * y;
          for (int a = 0; a < size; ++a) out.gradient(index[a]) -= zy(a);
          if (4 * size < m) {
            local.noalias() = z.transpose() * z;
            add(local, index.data(), -1.0);
            continue;
          }
          if (columns.cols() != kChunk) columns.setZero(m, kChunk);
          if (used + (s - 1) > kChunk) flush();
          for (int t = 0; t < s - 1; ++t, ++used) {
            auto column = columns.col(used);
            column.setZero();
            for (int a = 0; a < size; ++a) column(index[a]) = z(t, a);
          }
        }
        flush();
      });
  // The upper triangle from the lower.
  sums.normal.triangularView<Eigen::StrictlyUpper>() = sums.normal.transpose();
  return sums;
}

Eigen::MatrixXd rig_newton_move(const Eigen::MatrixXd& transforms, const Eigen::VectorXd& d, bool rigid) {
  const int H = static_cast<int>(transforms.cols()), P = static_cast<int>(transforms.rows() / 12);
  Eigen::MatrixXd moved = transforms;
  for (int p = 0; p < P; ++p)
    for (int j = 0; j < H; ++j) {
      Eigen::Matrix<double, 3, 4> t = transform_at(transforms, p, j);
      if (!rigid) {
        for (int row = 0; row < 3; ++row)
          for (int c = 0; c < 4; ++c) t(row, c) += d(12 * (p * H + j) + 4 * row + c);
        set_transform_at(moved, p, j, t);
        continue;
      }
      const Eigen::Vector3d omega = d.segment<3>(6 * (p * H + j)), tau = d.segment<3>(6 * (p * H + j) + 3);
      const double angle = omega.norm();
      if (angle > 0) t.leftCols<3>() = Eigen::AngleAxisd(angle, omega / angle).toRotationMatrix() * t.leftCols<3>();
      t.col(3) += tau;
      set_transform_at(moved, p, j, t);
    }
  return moved;
}

}  // namespace hyperskin::detail
