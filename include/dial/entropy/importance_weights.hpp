// Per-particle importance weights from per-step log-probability ratios, and the chain rule back to the steps.
// Reference: paper Eq. 10 (w_j of the IW k-NN estimator), DESIGN.md section 4.3 (prefix products, c_t).
#pragma once

#include <algorithm>
#include <cmath>
#include <concepts>
#include <limits>
#include <ranges>
#include <string_view>

#include "dial/core/error.hpp"
#include "dial/core/tiling.hpp"
#include "dial/core/types.hpp"

namespace dial::entropy {

/// A range of trajectory boundaries {begin, length} over the rows of a batch, e.g.
/// `std::vector<dial::RolloutBuffer::View>` from `RolloutBuffer::trajectories()`.
template <class R>
concept TrajectoryRange = std::ranges::forward_range<R> && requires(std::ranges::range_reference_t<R> view) {
  { view.begin } -> std::convertible_to<Index>;
  { view.length } -> std::convertible_to<Index>;
};

/// Normalised importance weights of the particles s_1..s_T of every trajectory (row j of the batch is the
/// state reached by the action of row j): w_j is proportional to exp(sum of `log_ratios` over the rows of
/// j's trajectory up to and including j), where log_ratios(t) = log pi(a_t|s_t) - log pi_old(a_t|s_t).
/// Normalised to sum 1 by log-sum-exp, so 400-step products neither overflow nor underflow to all zeros.
/// Returns log of the normaliser sum_j exp(prefix_j). Writes into `weights_out` only (no allocation).
template <TrajectoryRange Views>
double importance_weights(VectorCRef log_ratios, const Views& views, VectorRef weights_out) {
  const Index n = log_ratios.size();
  require(n > 0, "importance_weights: the batch is empty");
  require_dimension("importance_weights weights_out", weights_out.size(), n);
  require_all_finite("importance_weights log_ratios", log_ratios);
  check_tiling(views, n, Tiling::empty_allowed, "importance_weights");
  double peak = -std::numeric_limits<double>::infinity();
  for (const auto& view : views) {
    double prefix = 0.0;
    const auto begin = static_cast<Index>(view.begin);
    const auto end = begin + static_cast<Index>(view.length);
    for (Index j = begin; j < end; ++j) {
      prefix += log_ratios(j);
      weights_out(j) = prefix;
      peak = std::max(peak, prefix);
    }
  }
  require<NumericalError>(std::isfinite(peak), "importance_weights: cumulative log ratio overflowed, got ", peak);
  double sum = 0.0;
  for (Index j = 0; j < n; ++j) {
    weights_out(j) = std::exp(weights_out(j) - peak);
    sum += weights_out(j);
  }
  weights_out /= sum;
  return peak + std::log(sum);
}

/// Chain rule from dH/dlog w_j (the partials of Eq. 10 with every w_j free, as `KnnEntropy::gradient` gives
/// them) to c_t = dH / dlog pi(a_t|s_t) for every row t, through the normalised prefix weights above:
///   dH/dl_j = g_j - w_j G   with l_j the unnormalised log weight and G = sum_n g_n (the normalisation),
///   c_t     = sum over rows j >= t of t's trajectory of (g_j - w_j G).
/// The policy gradient of H is then sum_t c_t grad_theta log pi_theta(a_t|s_t). No allocation.
template <TrajectoryRange Views>
void log_prob_coefficients(VectorCRef weights, VectorCRef entropy_gradient, const Views& views,
                           VectorRef coefficients_out) {
  const Index n = weights.size();
  require(n > 0, "log_prob_coefficients: the batch is empty");
  require_dimension("log_prob_coefficients entropy_gradient", entropy_gradient.size(), n);
  require_dimension("log_prob_coefficients coefficients_out", coefficients_out.size(), n);
  require_all_finite("log_prob_coefficients weights", weights);
  require_all_finite("log_prob_coefficients entropy_gradient", entropy_gradient);
  check_tiling(views, n, Tiling::empty_allowed, "log_prob_coefficients");
  const double total = entropy_gradient.sum();
  for (const auto& view : views) {
    const auto begin = static_cast<Index>(view.begin);
    double gradient_tail = 0.0;
    double weight_tail = 0.0;
    for (Index t = begin + static_cast<Index>(view.length) - 1; t >= begin; --t) {
      gradient_tail += entropy_gradient(t);
      weight_tail += weights(t);
      coefficients_out(t) = gradient_tail - total * weight_tail;
    }
  }
}

}  // namespace dial::entropy
