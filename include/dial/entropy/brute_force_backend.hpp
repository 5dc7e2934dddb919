// Exact k-nearest-neighbour search by blocked brute force: float GEMM screening, exact double re-check.
// Reference: DESIGN.md sections 4.3 and 6 (GEMM squared distances ||x||^2 + ||y||^2 - 2 x.y for high dimension).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"
#include "dial/entropy/neighbours.hpp"

namespace dial::entropy {

/// Tuning of the brute-force search. docs/performance.md ("entropy") times the defaults; no sweep of them is
/// recorded there.
struct BruteForceConfig {
  Index row_block = 128;     ///< rows of one GEMM block
  Index column_block = 1024; ///< columns of one GEMM block (row_block x column_block floats stay in L2)
  int extra_candidates = 3;  ///< candidates kept per point beyond k+1 for the exact re-check
};

/// What one brute-force search did (the exact fallback is rare; ties and duplicates cause it).
struct BruteForceStats {
  Index exact_fallback_rows = 0;  ///< rows whose screening could not be certified, searched exactly in double
};

/// Buffers of the brute-force search, kept between calls so a new batch of the same size does not allocate.
struct BruteForceWorkspace {
  MatrixOf<float> lhs;    ///< [x, |x|^2, 1] per point (centred and scaled to [-1, 1])
  MatrixOf<float> rhs;    ///< [-2 x, 1, |x|^2] per point
  MatrixOf<float> block;  ///< row_block x column_block approximate squared distances
  Vector norms;           ///< |x|^2 of the scaled, centred points in double
  Eigen::RowVectorXd mean;  ///< the points' column means (the centre)
  std::vector<float> candidate_distance;
  std::vector<NeighbourIndex> candidate_index;
  std::vector<int> candidate_count;
  std::vector<float> threshold;  ///< worst kept approximate distance per point (+inf until the list is full)
  std::vector<NeighbourIndex> exact_index;
  std::vector<double> exact_distance;
};

namespace detail {

/// Rigorous bound on |approximate - exact| of the float squared distance, per unit of (|x_i|^2 + |x_j|^2):
/// input rounding of x and |x|^2 (about 3u) plus the GEMM sum of d + 2 products (2 gamma_{d+2}), doubled
/// for safety. u = 2^-24 is float's unit round-off.
inline double brute_force_error_factor(Index d) noexcept {
  const double u = std::ldexp(1.0, -24);
  return 2.0 * (2.0 * static_cast<double>(d + 2) + 6.0) * u;
}

inline void keep_candidate(BruteForceWorkspace& ws, int capacity, Index i, float d2, NeighbourIndex j) noexcept {
  const std::size_t base = static_cast<std::size_t>(i) * static_cast<std::size_t>(capacity);
  int& count = ws.candidate_count[static_cast<std::size_t>(i)];
  insert_sorted(ws.candidate_distance.data() + base, ws.candidate_index.data() + base, count, capacity, d2, j);
  if (count == capacity) ws.threshold[static_cast<std::size_t>(i)] = ws.candidate_distance[base + capacity - 1];
}

/// Screens one block of approximate distances: rows [i0, i0+rows) against columns [j0, j0+cols). Off the
/// diagonal (i0 != j0) every entry also updates the column point's candidates (the matrix is symmetric).
inline void screen_block(BruteForceWorkspace& ws, int capacity, Index i0, Index rows, Index j0, Index cols,
                         bool symmetric_update) {
  constexpr Index kChunk = 16;
  const Index ld = ws.block.cols();
  float* thr = ws.threshold.data();
  for (Index r = 0; r < rows; ++r) {
    const Index i = i0 + r;
    const float* g = ws.block.data() + r * ld;
    Index c = 0;
    for (; c + kChunk <= cols; c += kChunk) {
      const float ti = thr[i];
      const float* tj = thr + j0 + c;
      // Fixed-size Eigen reductions vectorise; g < t_j exactly when g - t_j < 0 (also for t_j = +inf).
      const Eigen::Map<const Eigen::Array<float, kChunk, 1>> gv(g + c);
      bool hit = gv.minCoeff() < ti;
      if (symmetric_update && !hit) hit = (gv - Eigen::Map<const Eigen::Array<float, kChunk, 1>>(tj)).minCoeff() < 0.0f;
      if (!hit) continue;
      for (Index u = 0; u < kChunk; ++u) {
        const float v = g[c + u];
        const Index j = j0 + c + u;
        if (v < thr[i]) keep_candidate(ws, capacity, i, v, static_cast<NeighbourIndex>(j));
        if (symmetric_update && v < thr[j]) keep_candidate(ws, capacity, j, v, static_cast<NeighbourIndex>(i));
      }
    }
    for (; c < cols; ++c) {
      const float v = g[c];
      const Index j = j0 + c;
      if (v < thr[i]) keep_candidate(ws, capacity, i, v, static_cast<NeighbourIndex>(j));
      if (symmetric_update && v < thr[j]) keep_candidate(ws, capacity, j, v, static_cast<NeighbourIndex>(i));
    }
  }
}

}  // namespace detail

/// Finds, for every row of `points`, itself and its k nearest other rows (exact, Euclidean) by brute force:
/// squared distances ||x||^2 + ||y||^2 - 2 x.y of the centred, scaled points are screened block by block
/// with a float GEMM (upper triangle only, the matrix is symmetric), keeping k+1+extra candidates per point;
/// the candidates are then re-measured exactly in double. A rigorous bound on the float error certifies each
/// row; a row that cannot be certified (near-ties within the bound) is searched again exactly in double, so
/// the result equals an exact search up to ties. Distances in `out` are exact double sums.
inline BruteForceStats brute_force_neighbours(MatrixCRef points, int k, NeighbourTable& out,
                                              BruteForceWorkspace& ws, const BruteForceConfig& config = {}) {
  detail::validate_neighbour_query(points, k, "brute_force_neighbours");
  require(config.row_block >= 1 && config.column_block >= 1, "brute_force_neighbours: block sizes must be positive, got ",
          config.row_block, " x ", config.column_block);
  require(config.extra_candidates >= 0, "brute_force_neighbours: extra_candidates must be non-negative, got ",
          config.extra_candidates);
  const Index m = points.rows();
  const Index d = points.cols();
  const int kk = k + 1;
  // In Index: kk + extra_candidates overflows int for extra_candidates near INT_MAX.
  const int capacity = static_cast<int>(std::min<Index>(m, static_cast<Index>(kk) + config.extra_candidates));
  BruteForceStats stats;
  out.resize(m, k);

  // Centre (less cancellation in |x|^2 + |y|^2 - 2 x.y) and scale by a power of two to [-1, 1] (no float
  // overflow or underflow trouble; power-of-two scaling is exact in both precisions).
  ws.mean = points.colwise().mean();
  const Eigen::RowVectorXd& mean = ws.mean;
  for (Index c = 0; c < d; ++c) {
    if (!std::isfinite(mean(c))) {
      throw NumericalError(message("brute_force_neighbours: the mean of column ", c, " overflows (got ", mean(c),
                                   "): coordinates too large; rescale the points"));
    }
  }
  double max_abs = 0.0;
  for (Index i = 0; i < m; ++i) max_abs = std::max(max_abs, (points.row(i) - mean).cwiseAbs().maxCoeff());
  if (!std::isfinite(max_abs)) {
    throw NumericalError(message("brute_force_neighbours: coordinates minus their column mean overflow (got ",
                                 max_abs, "); rescale the points"));
  }
  int exponent = 0;
  if (max_abs > 0.0) std::frexp(max_abs, &exponent);  // max_abs < 2^exponent
  const double scale = std::ldexp(1.0, -exponent);

  ws.lhs.resize(m, d + 2);
  ws.rhs.resize(m, d + 2);
  ws.norms.resize(m);
  for (Index i = 0; i < m; ++i) {
    double norm = 0.0;
    for (Index c = 0; c < d; ++c) {
      const double x = (points(i, c) - mean(c)) * scale;
      norm += x * x;
      ws.lhs(i, c) = static_cast<float>(x);
      ws.rhs(i, c) = static_cast<float>(-2.0 * x);
    }
    ws.norms(i) = norm;
    ws.lhs(i, d) = static_cast<float>(norm);
    ws.lhs(i, d + 1) = 1.0f;
    ws.rhs(i, d) = 1.0f;
    ws.rhs(i, d + 1) = static_cast<float>(norm);
  }
  const double max_norm = ws.norms.maxCoeff();

  const std::size_t slots = static_cast<std::size_t>(m) * static_cast<std::size_t>(capacity);
  ws.candidate_distance.assign(slots, std::numeric_limits<float>::infinity());
  ws.candidate_index.assign(slots, 0);
  ws.candidate_count.assign(static_cast<std::size_t>(m), 0);
  ws.threshold.assign(static_cast<std::size_t>(m), std::numeric_limits<float>::infinity());

  const Index row_block = std::min(config.row_block, m);
  const Index column_block = std::max(std::min(config.column_block, m), row_block);
  ws.block.resize(row_block, column_block);
  for (Index i0 = 0; i0 < m; i0 += row_block) {
    const Index rows = std::min(row_block, m - i0);
    // Diagonal block: rows against themselves, each row updates only itself (both orders are visited).
    ws.block.topLeftCorner(rows, rows).noalias() = ws.lhs.middleRows(i0, rows) * ws.rhs.middleRows(i0, rows).transpose();
    detail::screen_block(ws, capacity, i0, rows, i0, rows, false);
    for (Index j0 = i0 + rows; j0 < m; j0 += column_block) {
      const Index cols = std::min(column_block, m - j0);
      ws.block.topLeftCorner(rows, cols).noalias() =
          ws.lhs.middleRows(i0, rows) * ws.rhs.middleRows(j0, cols).transpose();
      detail::screen_block(ws, capacity, i0, rows, j0, cols, true);
    }
  }

  // Exact re-check of the candidates in double, certified against the float error bound.
  const double factor = detail::brute_force_error_factor(d);
  const double inv_scale2 = 1.0 / (scale * scale);
  ws.exact_index.resize(static_cast<std::size_t>(capacity));
  ws.exact_distance.resize(static_cast<std::size_t>(capacity));
  const Index stride = points.outerStride();
  const double* base = points.data();
  for (Index i = 0; i < m; ++i) {
    const std::size_t offset = static_cast<std::size_t>(i) * static_cast<std::size_t>(capacity);
    const int count = ws.candidate_count[static_cast<std::size_t>(i)];
    int kept = 0;
    for (int c = 0; c < count; ++c) {
      const NeighbourIndex j = ws.candidate_index[offset + static_cast<std::size_t>(c)];
      const double d2 = detail::squared_distance(base + i * stride, base + static_cast<Index>(j) * stride, d);
      detail::insert_sorted(ws.exact_distance.data(), ws.exact_index.data(), kept, capacity, d2, j);
    }
    bool certified = count < capacity || capacity == m;  // every point was a candidate
    if (!certified) {
      const double kth = ws.exact_distance[static_cast<std::size_t>(kk - 1)];
      // Every non-candidate j has approximate distance >= threshold, so exact >= threshold - margin.
      const double margin = factor * (ws.norms(i) + max_norm);
      const double bound = (static_cast<double>(ws.threshold[static_cast<std::size_t>(i)]) - margin) * inv_scale2;
      certified = kth <= bound || kth == 0.0;
    }
    NeighbourIndex* idx = out.indices.row(i).data();
    double* dist = out.squared_distances.row(i).data();
    if (certified) {
      for (int c = 0; c < kk; ++c) {
        idx[c] = ws.exact_index[static_cast<std::size_t>(c)];
        dist[c] = ws.exact_distance[static_cast<std::size_t>(c)];
      }
    } else {
      ++stats.exact_fallback_rows;
      kept = 0;
      for (Index j = 0; j < m; ++j) {
        const double d2 = detail::squared_distance(base + i * stride, base + j * stride, d);
        detail::insert_sorted(dist, idx, kept, kk, d2, static_cast<NeighbourIndex>(j));
      }
    }
    detail::put_self_first(i, idx, dist, kk);
    if (!std::isfinite(dist[kk - 1])) {
      throw NumericalError(message("brute_force_neighbours: squared distance from point ", i, " to its neighbour ",
                                   idx[kk - 1], " overflows (got ", dist[kk - 1], "); rescale the points"));
    }
  }
  return stats;
}

}  // namespace dial::entropy
