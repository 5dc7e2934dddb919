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

/// One draw from Beta(a, b) as G_a / (G_a + G_b) with G ~ Gamma(shape, 1). The Gamma draws use
/// std::gamma_distribution driven by dial::Generator, so a seed gives the same stream with the same standard
/// library (not across libraries). a, b > 0.
[[nodiscard]] inline double sample_beta(Generator& generator, double a, double b) {
  if (!(a > 0.0) || !std::isfinite(a)) throw InvalidArgument(message("sample_beta: a must be positive and finite, got ", a));
  if (!(b > 0.0) || !std::isfinite(b)) throw InvalidArgument(message("sample_beta: b must be positive and finite, got ", b));
  std::gamma_distribution<double> gamma_a(a, 1.0), gamma_b(b, 1.0);
  for (;;) {
    const double x = gamma_a(generator), y = gamma_b(generator);
    // Shapes far below 1 can underflow both draws to 0 (probability ~ 1e-15 at a = b = 0.05): draw again.
    if (x + y > 0.0) return x / (x + y);
  }
}

/// The peers' estimator of the lower-tail CVaR E[X | X <= VaR_lambda], X ~ Beta(a, b): draw n = workspace.size()
/// samples into `workspace` and average the k = ceil(lambda n) smallest (partial selection, O(n)). Consistent,
/// with O(1/n) bias and O(1/sqrt(n)) noise; dial::math::beta_cvar computes the same quantity exactly.
[[nodiscard]] inline double beta_cvar_monte_carlo(double a, double b, double lambda, Generator& generator,
                                                  std::span<double> workspace) {
  if (!(lambda > 0.0 && lambda <= 1.0)) {
    throw InvalidArgument(message("beta_cvar_monte_carlo: lambda must lie in (0, 1], got ", lambda));
  }
  if (workspace.empty()) throw InvalidArgument("beta_cvar_monte_carlo: workspace must hold at least one sample");
  for (double& x : workspace) x = sample_beta(generator, a, b);
  const std::size_t n = workspace.size();
  std::size_t k = static_cast<std::size_t>(std::ceil(lambda * static_cast<double>(n)));
  k = std::clamp<std::size_t>(k, 1, n);
  if (k < n) std::nth_element(workspace.begin(), workspace.begin() + static_cast<std::ptrdiff_t>(k - 1), workspace.end());
  double sum = 0.0;
  for (std::size_t i = 0; i < k; ++i) sum += workspace[i];
  return sum / static_cast<double>(k);
}

}  // namespace dial::math
