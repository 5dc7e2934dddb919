// Eigen aliases used across dial, and Eigen-aware validation helpers.
// Reference: DESIGN.md sections 3 and 5 (row-major matrices, samples as rows).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <string_view>

#include "dial/core/error.hpp"

namespace dial {

using Index = Eigen::Index;

/// Dynamic column vector of doubles (observations, actions, parameters).
using Vector = Eigen::VectorXd;
/// Dynamic row-major matrix of doubles: one sample per row.
using Matrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

template <class T>
using VectorOf = Eigen::Matrix<T, Eigen::Dynamic, 1>;
template <class T>
using MatrixOf = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// Read-only views accepted by functions (no copy for contiguous arguments).
using VectorCRef = Eigen::Ref<const Vector>;
using VectorRef = Eigen::Ref<Vector>;
using MatrixCRef = Eigen::Ref<const Matrix>;
using MatrixRef = Eigen::Ref<Matrix>;

/// Most constraints an environment may report per step (stored inline, no heap allocation).
inline constexpr int kMaxConstraints = 8;
/// Most per-step constraint features an environment may report (stored inline).
inline constexpr int kMaxFeatures = 16;

/// Per-step ground-truth costs, one entry per constraint (size = constraint_count()).
using CostVector = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxConstraints, 1>;
/// Per-step constraint features (size 0 when the environment has none).
using FeatureVector = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxFeatures, 1>;

/// Throws `E` (InvalidArgument unless given: `require_all_finite<NumericalError>(name, v)`) naming the first
/// non-finite entry of an Eigen expression (column by column): "<name> must be finite, got <x> at index <i>"
/// for a vector, "... at (<i>, <j>)" otherwise, followed by `suffix` (e.g. a hint on the cause). One allFinite()
/// pass and no allocation when every entry is finite; the message is built only on failure.
template <class E = InvalidArgument, class Derived>
void require_all_finite(std::string_view name, const Eigen::DenseBase<Derived>& values,
                        std::string_view suffix = {}) {
  const auto& v = values.derived();
  if (v.allFinite()) return;
  for (Index j = 0; j < v.cols(); ++j) {
    for (Index i = 0; i < v.rows(); ++i) {
      const double x = static_cast<double>(v(i, j));
      if (!std::isfinite(x)) {
        if (v.cols() == 1) throw E(message(name, " must be finite, got ", x, " at index ", i, suffix));
        throw E(message(name, " must be finite, got ", x, " at (", i, ", ", j, ")", suffix));
      }
    }
  }
}

}  // namespace dial
