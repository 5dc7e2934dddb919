// The k-nearest-neighbour table shared by the k-NN entropy backends (point itself first, then k others).
// Reference: DESIGN.md section 4.3 (k+1 neighbours with the point itself first; squared distances).
#pragma once

#include <algorithm>
#include <cstdint>
#include <limits>
#include <string_view>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"

namespace dial::entropy {

/// Which neighbour search `KnnEntropy::prepare` runs.
enum class KnnBackend {
  /// KD-tree below `KnnEntropyConfig::brute_force_min_dimension` when k <= kKdTreeMaxK (63), brute force otherwise
  automatic,
  kd_tree,      ///< nanoflann KD-tree (exact; fast in low dimension)
  brute_force,  ///< blocked GEMM screening in float + exact double re-check (exact; fast in high dimension)
};

[[nodiscard]] inline constexpr std::string_view to_string(KnnBackend backend) noexcept {
  switch (backend) {
    case KnnBackend::automatic: return "automatic";
    case KnnBackend::kd_tree: return "kd_tree";
    case KnnBackend::brute_force: return "brute_force";
  }
  return "unknown";
}

/// Neighbour index type: 32 bits halve the table and the gathers of every re-evaluation.
using NeighbourIndex = std::int32_t;

/// For every point i (row), the indices of itself and of its k nearest other points, sorted by squared
/// distance (column 0 is i itself at distance 0), and those squared distances. Distances are exact double
/// sums of squared coordinate differences for both backends.
struct NeighbourTable {
  MatrixOf<NeighbourIndex> indices;  ///< points x (k+1)
  Matrix squared_distances;          ///< points x (k+1), non-decreasing along each row

  [[nodiscard]] Index points() const noexcept { return indices.rows(); }
  /// k, the number of neighbours besides the point itself.
  [[nodiscard]] int k() const noexcept { return indices.cols() > 0 ? static_cast<int>(indices.cols() - 1) : 0; }

  void resize(Index points, int k) {
    indices.resize(points, k + 1);
    squared_distances.resize(points, k + 1);
  }
};

namespace detail {

/// Checks what every backend needs: at least k+1 points, k >= 1, finite coordinates, 32-bit indices suffice.
inline void validate_neighbour_query(MatrixCRef points, int k, std::string_view who) {
  require(k >= 1, who, ": k must be at least 1, got ", k);
  require(points.cols() >= 1, who, ": points must have at least one column, got ", points.cols());
  require(points.rows() > k, who, ": needs more points than k = ", k, ", got M = ", points.rows());
  require(points.rows() <= static_cast<Index>(std::numeric_limits<NeighbourIndex>::max()), who, ": at most ",
          std::numeric_limits<NeighbourIndex>::max(), " points are supported, got ", points.rows());
  require_all_finite("k-NN points", points);
}

/// Puts the point itself in column 0 at distance 0. A search may list an exact duplicate of i before i
/// itself, or (with more than k+1 duplicates) not list i at all; either way the k others that remain are
/// still k nearest others, so the table stays exact up to ties.
inline void put_self_first(Index i, NeighbourIndex* idx, double* d2, int kk) {
  const auto self = static_cast<NeighbourIndex>(i);
  int pos = kk - 1;  // when i is absent, the farthest entry is dropped
  for (int m = 0; m < kk; ++m) {
    if (idx[m] == self) {
      pos = m;
      break;
    }
  }
  for (int m = pos; m > 0; --m) {
    idx[m] = idx[m - 1];
    d2[m] = d2[m - 1];
  }
  idx[0] = self;
  d2[0] = 0.0;
}

/// Exact squared Euclidean distance, summed in coordinate order (the order nanoflann's L2 metric uses).
inline double squared_distance(const double* a, const double* b, Index d) noexcept {
  double s = 0.0;
  for (Index c = 0; c < d; ++c) {
    const double diff = a[c] - b[c];
    s += diff * diff;
  }
  return s;
}

/// Inserts (d2, j) into a list sorted ascending with `size` of `capacity` entries used; keeps the smallest.
template <class D, class I>
inline void insert_sorted(D* dist, I* index, int& size, int capacity, D d2, I j) noexcept {
  int pos = size < capacity ? size : capacity - 1;
  if (size == capacity && !(d2 < dist[capacity - 1])) return;
  while (pos > 0 && d2 < dist[pos - 1]) {
    dist[pos] = dist[pos - 1];
    index[pos] = index[pos - 1];
    --pos;
  }
  dist[pos] = d2;
  index[pos] = j;
  if (size < capacity) ++size;
}

}  // namespace detail

}  // namespace dial::entropy
