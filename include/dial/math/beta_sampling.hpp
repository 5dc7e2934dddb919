// Beta sampling and the Monte-Carlo CVaR estimator of the Python peers (the baseline the closed form replaces).
// Reference: Beta as a ratio of Gamma draws (Devroye 1986, ch. IX.4); empirical CVaR (Rockafellar & Uryasev 2000).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <random>
#include <span>

#include "dial/core/error.hpp"
#include "dial/core/random.hpp"

namespace dial::math {

namespace detail {

inline void check_sample_shape(const char* function, const char* name, double value) {
  if (!(value > 0.0) || !std::isfinite(value)) {
    throw InvalidArgument(message(function, ": ", name, " must be positive and finite, got ", value));
  }
}

/// ln G for G ~ Gamma(shape, 1) without underflow: for shape < 1, G = G' U^(1/shape) with G' ~ Gamma(shape + 1)
/// and U uniform on (0, 1] (Marsaglia and Tsang 2000, section 6), taken in logarithms.
[[nodiscard]] inline double log_gamma_draw(Generator& generator, double shape) {
  if (shape >= 1.0) return std::log(std::gamma_distribution<double>(shape, 1.0)(generator));
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double u = 1.0 - uniform(generator);  // in (0, 1]
  return std::log(std::gamma_distribution<double>(shape + 1.0, 1.0)(generator)) + std::log(u) / shape;
}

/// Draws the first `kDirectTries` pairs directly; shapes that far below 1 underflow both Gamma draws to 0 every
/// time (a = b = 1e-20 always does), so the draw is then completed in logarithms:
/// X = 1 / (1 + exp(ln G_b - ln G_a)).
[[nodiscard]] inline double sample_beta_unchecked(Generator& generator, double a, double b) {
  constexpr int kDirectTries = 64;
  std::gamma_distribution<double> gamma_a(a, 1.0), gamma_b(b, 1.0);
  for (int attempt = 0; attempt < kDirectTries; ++attempt) {
    const double x = gamma_a(generator), y = gamma_b(generator);
    // Shapes far below 1 can underflow both draws to 0 (probability ~ 1e-15 at a = b = 0.05): draw again.
    if (x + y > 0.0) return x / (x + y);
  }
  for (int attempt = 0; attempt < kDirectTries; ++attempt) {
    const double difference = log_gamma_draw(generator, b) - log_gamma_draw(generator, a);
    if (!std::isnan(difference)) return 1.0 / (1.0 + std::exp(difference));  // exp(+inf) = inf gives 0
  }
  throw NumericalError(message("sample_beta: no finite draw for a=", a, ", b=", b, " after ", 2 * kDirectTries,
                               " tries"));
}

}  // namespace detail

/// One draw from Beta(a, b) as G_a / (G_a + G_b) with G ~ Gamma(shape, 1). The Gamma draws use
/// std::gamma_distribution driven by dial::Generator, so a seed gives the same stream with the same standard
/// library (not across libraries). a, b > 0. For shapes so small that both Gamma draws underflow to 0 64 times in a
/// row (a = b = 1e-20), the draw is completed in logarithms (detail::sample_beta_unchecked), so it always ends.
[[nodiscard]] inline double sample_beta(Generator& generator, double a, double b) {
  detail::check_sample_shape("sample_beta", "a", a);
  detail::check_sample_shape("sample_beta", "b", b);
  return detail::sample_beta_unchecked(generator, a, b);
}

/// The peers' estimator of the lower-tail CVaR E[X | X <= VaR_lambda], X ~ Beta(a, b): draw n = workspace.size()
/// samples into `workspace` and average the k = ceil(lambda n) smallest (partial selection, O(n)). Consistent,
/// with O(1/n) bias and O(1/sqrt(n)) noise; dial::math::beta_cvar computes the same quantity exactly.
[[nodiscard]] inline double beta_cvar_monte_carlo(double a, double b, double lambda, Generator& generator,
                                                  std::span<double> workspace) {
  if (!(lambda > 0.0 && lambda <= 1.0)) {
    throw InvalidArgument(message("beta_cvar_monte_carlo: lambda must lie in (0, 1], got ", lambda));
  }
  detail::check_sample_shape("beta_cvar_monte_carlo", "a", a);
  detail::check_sample_shape("beta_cvar_monte_carlo", "b", b);
  if (workspace.empty()) throw InvalidArgument("beta_cvar_monte_carlo: workspace must hold at least one sample");
  for (double& x : workspace) x = detail::sample_beta_unchecked(generator, a, b);
  const std::size_t n = workspace.size();
  std::size_t k = static_cast<std::size_t>(std::ceil(lambda * static_cast<double>(n)));
  k = std::clamp<std::size_t>(k, 1, n);
  if (k < n) std::nth_element(workspace.begin(), workspace.begin() + static_cast<std::ptrdiff_t>(k - 1), workspace.end());
  double sum = 0.0;
  for (std::size_t i = 0; i < k; ++i) sum += workspace[i];
  return sum / static_cast<double>(k);
}

}  // namespace dial::math
