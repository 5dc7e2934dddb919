// k-nearest-neighbour search with a nanoflann KD-tree over the caller's rows (no copy), for low dimension.
// Reference: DESIGN.md sections 4.3 and 6 (nanoflann 1.4.3 on Debian, also >= 1.5 through a small shim).
#pragma once

#include <cstddef>
#include <cstdint>

#include <nanoflann.hpp>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"
#include "dial/entropy/neighbours.hpp"

namespace dial::entropy {

namespace detail {

// nanoflann 1.5 renamed SearchParams (checks, eps, sorted) to SearchParameters (eps, sorted) and made the
// argument of findNeighbors optional. Debian ships 1.4.3, whose header says 0x142. A default-constructed
// object means "exact search" in both.
// The tree's permutation of the points (leaf order) was renamed from vAcc to vAcc_ at the same time.
#if NANOFLANN_VERSION >= 0x150
using NanoflannSearchParameters = nanoflann::SearchParameters;
template <class Tree>
const auto& tree_order(const Tree& tree) noexcept {
  return tree.vAcc_;
}
#else
using NanoflannSearchParameters = nanoflann::SearchParams;
template <class Tree>
const auto& tree_order(const Tree& tree) noexcept {
  return tree.vAcc;
}
#endif

/// nanoflann dataset adaptor over a row-major view: row i is point i. The view must outlive the tree.
struct RowMajorPoints {
  const double* data = nullptr;
  Index rows = 0;
  Index cols = 0;
  Index stride = 0;  ///< distance between consecutive rows, in doubles

  [[nodiscard]] std::size_t kdtree_get_point_count() const noexcept { return static_cast<std::size_t>(rows); }
  [[nodiscard]] double kdtree_get_pt(std::size_t idx, std::size_t dim) const noexcept {
    return data[static_cast<Index>(idx) * stride + static_cast<Index>(dim)];
  }
  template <class BoundingBox>
  bool kdtree_get_bbox(BoundingBox&) const noexcept {
    return false;  // let nanoflann compute it
  }
  [[nodiscard]] const double* row(Index i) const noexcept { return data + i * stride; }
};

template <int Dim>
void kd_tree_search(const RowMajorPoints& points, int k, NeighbourTable& out, std::size_t leaf_size) {
  using Metric = nanoflann::L2_Simple_Adaptor<double, RowMajorPoints, double, std::uint32_t>;
  using Tree = nanoflann::KDTreeSingleIndexAdaptor<Metric, RowMajorPoints, Dim, std::uint32_t>;
  // Both nanoflann lines build the index in the constructor; 1.5.1+ builds on one thread by default.
  const Tree tree(static_cast<int>(points.cols), points, nanoflann::KDTreeSingleIndexAdaptorParams(leaf_size));
  const int kk = k + 1;
  const NanoflannSearchParameters parameters{};
  std::uint32_t found_index[64];
  double found_d2[64];
  // Querying in the tree's leaf order keeps consecutive queries on the same branches (cache-friendly).
  for (const auto leaf_point : tree_order(tree)) {
    const auto i = static_cast<Index>(leaf_point);
    nanoflann::KNNResultSet<double, std::uint32_t, std::size_t> result(static_cast<std::size_t>(kk));
    result.init(found_index, found_d2);
    tree.findNeighbors(result, points.row(i), parameters);
    // nanoflann keeps only neighbours closer than +inf: where squared distances overflow (coordinates ~1e154
    // apart) it finds fewer than k + 1, and the rest of the buffers would be uninitialised.
    if (result.size() < static_cast<std::size_t>(kk)) {
      throw NumericalError(message("kd_tree_neighbours: found only ", result.size(), " of ", kk,
                                   " neighbours (itself included) for point ", i,
                                   ": squared distances overflow to infinity; rescale the points"));
    }
    NeighbourIndex* idx = out.indices.row(i).data();
    double* d2 = out.squared_distances.row(i).data();
    for (int m = 0; m < kk; ++m) {
      idx[m] = static_cast<NeighbourIndex>(found_index[m]);
      d2[m] = found_d2[m];
    }
    put_self_first(i, idx, d2, kk);
  }
}

}  // namespace detail

/// Most neighbours per point the KD-tree backend accepts (k + 1 <= 64 keeps the result buffer on the stack).
inline constexpr int kKdTreeMaxK = 63;

/// Finds, for every row of `points`, itself and its k nearest other rows (exact, Euclidean) with a nanoflann
/// KD-tree built over the caller's data. Allocates the tree (set-up work, once per batch).
inline void kd_tree_neighbours(MatrixCRef points, int k, NeighbourTable& out, std::size_t leaf_size = 16) {
  detail::validate_neighbour_query(points, k, "kd_tree_neighbours");
  require(k <= kKdTreeMaxK, "kd_tree_neighbours: k must be at most ", kKdTreeMaxK, ", got ", k);
  require(leaf_size >= 1, "kd_tree_neighbours: leaf_size must be positive, got ", leaf_size);
  out.resize(points.rows(), k);
  const detail::RowMajorPoints view{points.data(), points.rows(), points.cols(), points.outerStride()};
  // A compile-time dimension lets nanoflann unroll the distance loop; the common low dimensions get one.
  switch (points.cols()) {
    case 1: detail::kd_tree_search<1>(view, k, out, leaf_size); break;
    case 2: detail::kd_tree_search<2>(view, k, out, leaf_size); break;
    case 3: detail::kd_tree_search<3>(view, k, out, leaf_size); break;
    case 4: detail::kd_tree_search<4>(view, k, out, leaf_size); break;
    default: detail::kd_tree_search<-1>(view, k, out, leaf_size); break;
  }
}

}  // namespace dial::entropy
