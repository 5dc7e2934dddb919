// Derivatives of the regularized incomplete beta I_x(a, b) with respect to a and b at fixed x (Boost has none).
// Reference: DESIGN.md 4.1; series DLMF 8.17.8 differentiated term by term (after Boik & Robinson-Cox 1998).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "dial/core/error.hpp"
#include "dial/math/special.hpp"

namespace dial::math {

/// I_x(a, b) with its partial derivatives in a and b (x held fixed).
struct IbetaDerivatives {
  double value = 0.0;
  double d_a = 0.0;
  double d_b = 0.0;
};

namespace detail {

/// The series S(A, B, x) (DLMF 8.17.8) = sum_{n >= 0} t_n with t_0 = 1, t_{n+1} = t_n x (A+B+n) / (A+1+n), so that
///   B_x(A, B) = integral_0^x t^(A-1) (1-t)^(B-1) dt = x^A (1-x)^B S / A,
/// together with S - 1 (summed without cancellation) and the derivatives dS/dA, dS/dB, summed term by term from
/// d ln t_n / dA = sum_{k<n} [1/(A+B+k) - 1/(A+1+k)] and d ln t_n / dB = sum_{k<n} 1/(A+B+k).
/// All terms are positive (the derivative terms have one sign each), so the sums lose no digits to cancellation.
/// The ratios t_{n+1}/t_n move monotonically from x (A+B)/(A+1) towards x < 1, so the series converges for every
/// x in [0, 1); callers pick it or its mirror by use_lower_series. It stops once the bound on the remaining tail
/// (the terms shrink at least geometrically at the current ratio, once that is below 1) is below 2^-60 of each
/// sum.
struct BetaSeries {
  double sum = 1.0;            // S
  double sum_minus_one = 0.0;  // S - 1
  double d_first = 0.0;        // dS/dA
  double d_second = 0.0;       // dS/dB
};

/// Worst geometric rate of the series of (A, B, x) once its terms shrink: max(x (A+B)/(A+1), x). A rate below 1
/// means x lies below the bulk of Beta(A+1, B), where I_x(A, B) is the smaller tail.
[[nodiscard]] inline double series_rate(double A, double B, double x) noexcept {
  const double first = x * (A + B) / (A + 1.0);
  return first > x ? first : x;
}

/// Estimated number of terms the series of (A, B, x) needs, given y = 1 - x. Its ratios r_n = x (A+B+n)/(A+1+n)
/// are monotone: for B <= 1 they rise towards x and the terms shrink at least like x^n (about 42 / (1 - x) terms
/// for 2^-60); for B > 1 they fall from x (A+B)/(A+1) towards x, so the terms first grow until the peak
/// n* = (x (A+B) - A - 1) / y (where r_n = 1), then shrink ever faster: about sqrt(84 D / y) terms with
/// D = A + 1 + n* while the ratios are still near 1, then the geometric tail.
[[nodiscard]] inline double series_cost(double A, double B, double x, double y) noexcept {
  const double geometric = 42.0 / y;
  if (B <= 1.0) return geometric;
  const double peak = std::max(0.0, (x * (A + B) - A - 1.0) / y);
  return peak + std::sqrt(84.0 * (A + 1.0 + peak) / y) + geometric;
}

/// Whether to sum the series in x (true) or its mirror in y = 1 - x for Beta(a, b). The slower rate picks the
/// side whose tail is the smaller one, which is summed directly and keeps its relative accuracy (the other tail
/// follows by complement); that choice is overruled only where its series would need far more terms than the
/// mirror's (for a = 7e6, b = 4, x = 1 - 7e-7 the series in x needs ~1e8 terms, its mirror ~60).
[[nodiscard]] inline bool use_lower_series(double a, double b, double x, double y) noexcept {
  const double lower_cost = series_cost(a, b, x, y), upper_cost = series_cost(b, a, y, x);
  if (series_rate(a, b, x) <= series_rate(b, a, y)) return !(lower_cost > 8.0 * upper_cost + 1000.0);
  return upper_cost > 8.0 * lower_cost + 1000.0;
}

/// Below this, I = 1 - (upper tail) has lost more than 20 bits to cancellation and is summed directly instead.
inline constexpr double kComplementCancellation = 0x1.0p-20;
/// Below this shape a, psi(a) ~ -1/a cancels against 1/a (10 bits or more lost): psi(a + 1) is used instead.
inline constexpr double kSmallShape = 0x1.0p-10;

template <bool WithDerivatives>
[[nodiscard]] inline BetaSeries beta_series(double A, double B, double x) {
  constexpr double kTolerance = 0x1.0p-60;
  // The worst case the callers meet (x near the mean) needs about 50 + 9 sqrt(a + b) terms: the limit is reached
  // only beyond a + b ~ 1e12.
  constexpr std::int64_t kMaxTerms = 10'000'000;
  BetaSeries s;
  double term = 1.0, grow_first = 0.0, grow_second = 0.0;
  double apb = A + B, ap1 = A + 1.0;
  const double one_minus_b = 1.0 - B;
  for (std::int64_t n = 0;; ++n) {
    // One division per term: inv = 1 / ((A+B+n)(A+1+n)) gives both reciprocals.
    const double inv = 1.0 / (apb * ap1);
    const double ratio = x * apb * apb * inv;
    term *= ratio;
    s.sum_minus_one += term;
    double scale = 1.0;
    if constexpr (WithDerivatives) {
      grow_first += one_minus_b * inv;  // 1/(A+B+n) - 1/(A+1+n)
      grow_second += ap1 * inv;         // 1/(A+B+n)
      s.d_first += term * grow_first;
      s.d_second += term * grow_second;
      scale = 1.0 + grow_second + std::abs(grow_first);
    }
    const double rate = ratio > x ? ratio : x;
    // Remaining terms are bounded by term * rate^k; each derivative term by term * scale (the growth factors
    // increase only logarithmically, which the margin in kTolerance absorbs).
    if (term * scale <= kTolerance * (1.0 - rate) * s.sum_minus_one || term == 0.0) break;
    if (n >= kMaxTerms) {
      throw NumericalError(message("dial::math: incomplete-beta series did not converge for a=", A, ", b=", B,
                                   ", x=", x, " after ", n, " terms"));
    }
    apb += 1.0;
    ap1 += 1.0;
  }
  s.sum = 1.0 + s.sum_minus_one;
  return s;
}

}  // namespace detail

/// I_x(a, b) and its derivatives in a and b at fixed x, for a, b > 0 and x in [0, 1].
/// Method: the positive series of detail::beta_series in x when it converges faster than its mirror, otherwise
/// the mirror series in 1 - x through I_x(a, b) = 1 - I_{1-x}(b, a); the prefix x^a (1-x)^b / B(a, b) is formed
/// in logarithms with lbeta, so its relative error grows like eps (a |ln x| + b |ln(1-x)| + |ln B|). Measured in
/// tests/math/test_special.cpp over a, b in [0.05, 200], x in [1e-6, 1 - 1e-6]: values within 1.4e-13 of Boost's
/// long-double ibeta, derivatives within 2.5e-12 of Richardson-extrapolated differences of it. Cost: one division
/// per term, about 50 + 9 sqrt(a + b) terms in the worst case (x near the mean; 223 at a = b = 200).
[[nodiscard]] inline IbetaDerivatives ibeta_derivatives(double a, double b, double x) {
  detail::check_shape("ibeta_derivatives", "a", a);
  detail::check_shape("ibeta_derivatives", "b", b);
  detail::require_unit("ibeta_derivatives", "x", x);
  detail::check_sum("ibeta_derivatives", a, b);
  IbetaDerivatives out;
  if (x == 0.0) return out;
  if (x == 1.0) {
    out.value = 1.0;
    return out;
  }
  const double y = 1.0 - x;
  const double log_x = std::log(x), log_y = std::log1p(-x);
  const double psi_ab = digamma(a + b), psi_a = digamma(a), psi_b = digamma(b);
  double slope_a = log_x - psi_a + psi_ab;  // d ln prefix / da
  double slope_b = log_y - psi_b + psi_ab;  // d ln prefix / db
  // psi(a + b) - psi(b) cancels for a << b (7e-9 relative in d_b of I_1e-20(1e-4, 1000)), psi(a + b) - psi(a) for
  // b << a: past 20 bits lost they are summed without cancellation (docs/math.md, "The gradient").
  if (std::abs(psi_ab - psi_b) < detail::kDigammaCancellation * std::abs(psi_b)) {
    slope_b = log_y + detail::digamma_difference(b, a);
  }
  if (std::abs(psi_ab - psi_a) < detail::kDigammaCancellation * std::abs(psi_a)) {
    slope_a = log_x + detail::digamma_difference(a, b);
  }
  const double log_prefix = a * log_x + b * log_y - lbeta(a, b);
  const double prefix = std::exp(log_prefix);
  const auto lower = [&] {
    // I = prefix * S / a.
    const auto s = detail::beta_series<true>(a, b, x);
    out.value = prefix * s.sum / a;
    // slope_a - 1/a = ln x - psi(a + 1) + psi(a + b); for small a, -psi(a) ~ 1/a and the difference cancels.
    const double slope = a < detail::kSmallShape ? log_x - digamma(a + 1.0) + psi_ab : slope_a - 1.0 / a;
    out.d_a = out.value * slope + prefix * s.d_first / a;
    out.d_b = out.value * slope_b + prefix * s.d_second / a;
  };
  if (detail::use_lower_series(a, b, x, y)) {
    lower();
  } else {
    // 1 - I = prefix * S' / b with S' the series of (b, a, 1 - x).
    const auto s = detail::beta_series<true>(b, a, y);
    const double upper = prefix * s.sum / b;
    out.value = 1.0 - upper;
    // As in the lower series: slope_b - 1/b = ln(1 - x) - psi(b + 1) + psi(a + b), cancellation-free for small b.
    const double slope = b < detail::kSmallShape ? log_y - digamma(b + 1.0) + psi_ab : slope_b - 1.0 / b;
    out.d_b = -(upper * slope + prefix * s.d_first / b);
    out.d_a = -(upper * slope_a + prefix * s.d_second / b);
    // 1 - upper has lost more than 20 bits (the mirror was chosen for its cost, not as the smaller tail): sum
    // the lower series directly.
    if (!(out.value > detail::kComplementCancellation)) lower();
  }
  return out;
}

}  // namespace dial::math
