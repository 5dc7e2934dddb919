// Allocation-free matrix products: Eigen's GEMM, tiled so that its packing buffers always live on the stack, and
// split over dial::set_threads' pool by output tile (bit-identical to one thread).
// Reference: Eigen 3.4 GeneralMatrixMatrix.h (packing blocks kc*mc and kc*nc, heap-allocated above EIGEN_STACK_ALLOCATION_LIMIT).
#pragma once

#include <Eigen/Core>
#include <algorithm>

#include "dial/core/error.hpp"
#include "dial/core/parallel.hpp"

namespace dial::nn {

namespace detail {
// Eigen packs a kc x mc block of the left factor and a kc x nc block of the right one, with kc <= depth,
// mc <= rows and nc <= cols; each block is put on the stack only when it fits EIGEN_STACK_ALLOCATION_LIMIT
// bytes, and is heap-allocated otherwise. Tiling the product so that depth * max(rows, cols) * sizeof(Scalar)
// stays under that limit keeps every call allocation-free at any batch size. Measured cost of the tiling
// (bench-train's BM_GemmTiling, docs/performance.md "learning engine"): within timing noise at the 64-row
// shapes of a PPO minibatch, 5-8 % at 4096 rows (large constraint batches).
template <class Scalar>
constexpr Eigen::Index stack_elements() {
  return static_cast<Eigen::Index>(EIGEN_STACK_ALLOCATION_LIMIT / sizeof(Scalar));
}
}  // namespace detail

/// Products of at least this many multiply-adds, with at least two output tiles, are split over dial::threads().
/// It leaves a PPO minibatch's 64 x 256 x 256 layers (2^22) on the caller: with them split too, BasicNav's safe
/// IL on 2 threads was no faster (docs/performance.md).
inline constexpr double kParallelGemmWork = 1 << 23;

/// dst (+)= lhs * rhs without heap allocation (dst must already have the product's shape and not alias
/// lhs or rhs; DimensionError naming the three shapes when rhs.rows() != lhs.cols() or dst is not
/// lhs.rows() x rhs.cols()). `accumulate` adds to dst instead of overwriting it.
///
/// The product is computed tile by tile: each output tile of at most bm x bn entries is the sum, in depth order,
/// of its products with depth tiles of at most 256. The tiles do not share output, and each is the same
/// sequence of Eigen calls whichever thread computes it, so with set_threads(n) a large product is split over
/// the pool (parallel_for) and its result is the same bit for bit as on one thread.
template <class Lhs, class Rhs, class Dst>
void gemm(const Eigen::MatrixBase<Lhs>& lhs, const Eigen::MatrixBase<Rhs>& rhs, const Eigen::MatrixBase<Dst>& dst_,
          bool accumulate) {
  using Scalar = typename Dst::Scalar;
  auto& dst = const_cast<Eigen::MatrixBase<Dst>&>(dst_);
  const Eigen::Index m = lhs.rows(), n = rhs.cols(), k = lhs.cols();
  require<DimensionError>(rhs.rows() == k && dst.rows() == m && dst.cols() == n, "nn::gemm: a ", m, " x ", k,
                          " matrix times a ", rhs.rows(), " x ", n, " matrix into a ", dst.rows(), " x ", dst.cols(),
                          " one (the depths must agree and the output must be ", m, " x ", n, ")");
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
  const Eigen::Index row_tiles = (m + bm - 1) / bm, col_tiles = (n + bn - 1) / bn;
  auto tile = [&](Eigen::Index t) {
    const Eigen::Index i = (t / col_tiles) * bm, j = (t % col_tiles) * bn;
    const Eigen::Index mm = std::min(bm, m - i), nn = std::min(bn, n - j);
    auto out = dst.block(i, j, mm, nn);
    for (Eigen::Index p = 0; p < k; p += bk) {
      const Eigen::Index kk = std::min(bk, k - p);
      if (accumulate || p > 0) {
        out.noalias() += lhs.block(i, p, mm, kk) * rhs.block(p, j, kk, nn);
      } else {
        out.noalias() = lhs.block(i, p, mm, kk) * rhs.block(p, j, kk, nn);
      }
    }
  };
  const Eigen::Index tiles = row_tiles * col_tiles;
  const double work = static_cast<double>(m) * static_cast<double>(n) * static_cast<double>(k);
  if (tiles > 1 && work >= kParallelGemmWork && dial::threads() > 1) {
    dial::parallel_for(tiles, tile);
  } else {
    for (Eigen::Index t = 0; t < tiles; ++t) tile(t);
  }
}

}  // namespace dial::nn
