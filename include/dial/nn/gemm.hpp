// Allocation-free matrix products: Eigen's GEMM, tiled so that its packing buffers always live on the stack.
// Reference: Eigen 3.4 GeneralMatrixMatrix.h (packing blocks kc*mc and kc*nc, heap-allocated above EIGEN_STACK_ALLOCATION_LIMIT).
#pragma once

#include <Eigen/Core>
#include <algorithm>

namespace dial::nn {

namespace detail {
// Eigen packs a kc x mc block of the left factor and a kc x nc block of the right one, with kc <= depth,
// mc <= rows and nc <= cols; each block is put on the stack only when it fits EIGEN_STACK_ALLOCATION_LIMIT
// bytes, and is heap-allocated otherwise. Tiling the product so that depth * max(rows, cols) * sizeof(Scalar)
// stays under that limit keeps every call allocation-free at any batch size. Measured cost of the tiling at
// the 64 x 256 x 256 shapes of a PPO minibatch: none beyond timing noise (docs/performance.md).
template <class Scalar>
constexpr Eigen::Index stack_elements() {
  return static_cast<Eigen::Index>(EIGEN_STACK_ALLOCATION_LIMIT / sizeof(Scalar));
}
}  // namespace detail

/// dst (+)= lhs * rhs without heap allocation (dst must already have the product's shape and not alias
/// lhs or rhs). `accumulate` adds to dst instead of overwriting it.
template <class Lhs, class Rhs, class Dst>
void gemm(const Eigen::MatrixBase<Lhs>& lhs, const Eigen::MatrixBase<Rhs>& rhs, const Eigen::MatrixBase<Dst>& dst_,
          bool accumulate) {
  using Scalar = typename Dst::Scalar;
  auto& dst = const_cast<Eigen::MatrixBase<Dst>&>(dst_);
  const Eigen::Index m = lhs.rows(), n = rhs.cols(), k = lhs.cols();
  if (m == 0 || n == 0) return;
  if (k == 0) {
    if (!accumulate) dst.setZero();
    return;
  }
  constexpr Eigen::Index budget = detail::stack_elements<Scalar>();
  // Depth tile first (at most 256), then the largest row and column tiles that keep both packing blocks under
  // the budget.
  const Eigen::Index bk = std::min<Eigen::Index>(k, 256);
  const Eigen::Index bmn = std::max<Eigen::Index>(1, budget / bk);
  const Eigen::Index bm = std::min(m, bmn), bn = std::min(n, bmn);
  for (Eigen::Index p = 0; p < k; p += bk) {
    const Eigen::Index kk = std::min(bk, k - p);
    const bool add = accumulate || p > 0;
    for (Eigen::Index i = 0; i < m; i += bm) {
      const Eigen::Index mm = std::min(bm, m - i);
      for (Eigen::Index j = 0; j < n; j += bn) {
        const Eigen::Index nn = std::min(bn, n - j);
        auto out = dst.block(i, j, mm, nn);
        if (add) {
          out.noalias() += lhs.block(i, p, mm, kk) * rhs.block(p, j, kk, nn);
        } else {
          out.noalias() = lhs.block(i, p, mm, kk) * rhs.block(p, j, kk, nn);
        }
      }
    }
  }
}

}  // namespace dial::nn
