// Exact Beta risk kernels: VaR, lower- and upper-tail CVaR and KL divergence, with analytic gradients in (a, b).
// Reference: paper Eq. 5-6 (VaR, CVaR of the Beta feasibility), Eq. 8 (Beta KL regulariser); DESIGN.md 4.1.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <exception>
#include <mutex>
#include <string_view>

#include "dial/core/error.hpp"
#include "dial/core/parallel.hpp"
#include "dial/core/types.hpp"
#include "dial/math/ibeta_derivatives.hpp"
#include "dial/math/special.hpp"

namespace dial::math {

/// A scalar with its partial derivatives in the two Beta parameters a and b.
struct ValueGradient {
  double value = 0.0;
  double d_a = 0.0;
  double d_b = 0.0;
};

/// Read-only view of a column of doubles with any inner stride: an Eigen::ArrayXd, a VectorXd's .array(), or a
/// column of a row-major matrix (`m.col(0).array()`), all without a copy.
using ArrayCRef = Eigen::Ref<const Eigen::ArrayXd, 0, Eigen::InnerStride<>>;
/// Writable view of the same kinds of columns; it must already have the batch's size (nothing is resized).
using ArrayRef = Eigen::Ref<Eigen::ArrayXd, 0, Eigen::InnerStride<>>;

namespace detail {

/// Conditional first moments of X ~ Beta(a, b) on either side of x, and the derivatives in (a, b), x held fixed,
///   lower_d = (1/p) d/dtheta integral_0^x (t - x) f(t; a, b) dt,   upper_d = (1/pc) d/dtheta integral_x^1 (t - x) f dt,
/// with p = P(X <= x), pc = 1 - p. At a quantile x these are exactly the CVaR gradients: the terms in dx/dtheta
/// cancel (DESIGN 4.1).
struct TailMoments {
  double lower_mean = 0.0;  // E[X | X <= x]
  double upper_mean = 0.0;  // E[X | X > x]
  double lower_d_a = 0.0, lower_d_b = 0.0;
  double upper_d_a = 0.0, upper_d_b = 0.0;
};

/// Below this fraction of the mean, the tail that follows from the mean by subtraction (mean - p E[X | X <= x]
/// or mean - pc E[X | X > x]) has lost more than 20 bits to cancellation: that tail is then summed directly
/// from its own series instead (its rounding error would otherwise exceed about 2^20 eps relative).
inline constexpr double kTailCancellation = 0x1.0p-20;

/// The lower tail summed directly from the series of (a, b, x): E[X | X <= x] and its derivatives.
template <bool WithGradient>
inline void lower_tail_direct(double a, double b, double x, double slope_a, double slope_b, TailMoments& m) {
  // Lower tail: p = prefix S / a and E[X; X <= x] = prefix (S - 1) / (a + b).
  const double apb = a + b;
  const double inv_apb2 = 1.0 / (apb * apb);
  const auto s = beta_series<WithGradient>(a, b, x);
  m.lower_mean = a * s.sum_minus_one / (apb * s.sum);
  if constexpr (WithGradient) {
    const double scaled = a / s.sum;  // prefix / p
    const double k = scaled * (s.sum_minus_one / apb - x * s.sum / a);
    m.lower_d_a = k * slope_a + scaled * (s.d_first / apb - s.sum_minus_one * inv_apb2 - x * s.d_first / a +
                                          x * s.sum / (a * a));
    m.lower_d_b = k * slope_b + scaled * (s.d_second / apb - s.sum_minus_one * inv_apb2 - x * s.d_second / a);
  }
}

/// The upper tail summed directly from the mirror series of (b, a, y): E[X | X > x] and its derivatives.
template <bool WithGradient>
inline void upper_tail_direct(double a, double b, double y, double slope_a, double slope_b, TailMoments& m) {
  // Mirror: 1 - X ~ Beta(b, a); S' is the series of (b, a, y), d_first = dS'/db, d_second = dS'/da.
  // pc = prefix S' / b and E[X; X > x] = pc - E[1 - X; X > x] = prefix (a S' / b + 1) / (a + b).
  const double apb = a + b;
  const double inv_apb2 = 1.0 / (apb * apb);
  const auto s = beta_series<WithGradient>(b, a, y);
  m.upper_mean = (a + b / s.sum) / apb;
  if constexpr (WithGradient) {
    const double scaled = b / s.sum;  // prefix / pc
    const double u = scaled * (y * s.sum / b - s.sum_minus_one / apb);
    m.upper_d_b = u * slope_b - scaled * (s.d_first / apb - s.sum_minus_one * inv_apb2 - y * s.d_first / b +
                                          y * s.sum / (b * b));
    m.upper_d_a = u * slope_a - scaled * (s.d_second / apb - s.sum_minus_one * inv_apb2 - y * s.d_second / b);
  }
}

/// x and y = 1 - x must both be accurate (as ibeta_inv returns them), and p = I_x(a, b), pc = 1 - p the two tail
/// probabilities the quantile was solved for. The Beta prefix x^a y^b / B(a, b) is normalised through the tail
/// probability of the series in use (prefix = a p / S or b pc / S'), so no lbeta or power is evaluated and the
/// result is the exact conditional moment at the computed quantile. The tail on the side of the faster series is
/// summed directly (positive terms only); the other follows from the mean, unless that subtraction cancels
/// (kTailCancellation) on the side the caller asks for (`Upper`), which is then summed directly too.
/// docs/math.md has the algebra.
template <bool WithGradient, bool Upper>
[[nodiscard]] inline TailMoments tail_moments(double a, double b, double x, double y, double p, double pc) {
  TailMoments m;
  const double apb = a + b;
  const double mean = a / apb;
  const double mean_d_a = b / (apb * apb), mean_d_b = -a / (apb * apb);
  if (x == 0.0) {  // the lower tail underflowed: E[X | X <= x] <= x = 0 to double precision, and so is K
    m.upper_mean = mean / pc;
    m.upper_d_a = mean_d_a / pc;
    m.upper_d_b = mean_d_b / pc;
    return m;
  }
  if (y == 0.0) {  // the upper tail lies within 1e-308 of 1: E[X | X > x] = 1, and U vanishes
    m.upper_mean = 1.0;
    m.lower_mean = (mean - pc) / p;
    m.lower_d_a = mean_d_a / p;
    m.lower_d_b = mean_d_b / p;
    return m;
  }
  double slope_a = 0.0, slope_b = 0.0;  // d ln(prefix)/da, d ln(prefix)/db
  if constexpr (WithGradient) {
    const double psi_ab = boost::math::digamma(apb, BoostPolicy());
    const double log_x = x < 0.5 ? std::log(x) : std::log1p(-y);
    const double log_y = y < 0.5 ? std::log(y) : std::log1p(-x);
    const double psi_a = boost::math::digamma(a, BoostPolicy()), psi_b = boost::math::digamma(b, BoostPolicy());
    slope_a = log_x - psi_a + psi_ab;
    slope_b = log_y - psi_b + psi_ab;
    // For a << b, psi(a + b) - psi(b) ~ a psi'(b) cancels (eps b ln(b) / a relative: 2e-8 in d_b of the lower
    // CVaR at a = 1e-4, b = 1000); likewise psi(a + b) - psi(a) for b << a. Past 20 bits lost it is summed directly.
    if (std::abs(psi_ab - psi_b) < kDigammaCancellation * std::abs(psi_b)) slope_b = log_y + digamma_difference(b, a);
    if (std::abs(psi_ab - psi_a) < kDigammaCancellation * std::abs(psi_a)) slope_a = log_x + digamma_difference(a, b);
  }
  // The requested tail summed directly where the subtraction cancels; its series may be too long (1e7 terms).
  const auto direct = [&](auto&& sum) {
    try {
      sum();
    } catch (const NumericalError& e) {
      throw NumericalError(message("dial::math::", Upper ? "beta_upper_cvar" : "beta_cvar", "(a=", a, ", b=", b,
                                   ", lambda=", Upper ? pc : p, "): the tail is too thin to follow from the mean ",
                                   "without cancellation, and summing it directly failed: ", e.what()));
    }
  };
  if (use_lower_series(a, b, x, y)) {
    lower_tail_direct<WithGradient>(a, b, x, slope_a, slope_b, m);
    const double rest = mean - p * m.lower_mean;  // pc E[X | X > x]
    if (Upper && !(rest > kTailCancellation * mean)) {
      direct([&] { upper_tail_direct<WithGradient>(a, b, y, slope_a, slope_b, m); });
      return m;
    }
    m.upper_mean = rest / pc;
    if constexpr (WithGradient) {
      m.upper_d_a = (mean_d_a - p * m.lower_d_a) / pc;
      m.upper_d_b = (mean_d_b - p * m.lower_d_b) / pc;
    }
  } else {
    upper_tail_direct<WithGradient>(a, b, y, slope_a, slope_b, m);
    const double rest = mean - pc * m.upper_mean;  // p E[X | X <= x]
    if (!Upper && !(rest > kTailCancellation * mean)) {
      direct([&] { lower_tail_direct<WithGradient>(a, b, x, slope_a, slope_b, m); });
      return m;
    }
    m.lower_mean = rest / p;
    if constexpr (WithGradient) {
      m.lower_d_a = (mean_d_a - pc * m.upper_d_a) / p;
      m.lower_d_b = (mean_d_b - pc * m.upper_d_b) / p;
    }
  }
  return m;
}

inline void check_level(std::string_view function, double lambda, Index index = -1) {
  if (lambda > 0.0 && lambda <= 1.0) return;
  if (index < 0) throw InvalidArgument(message(function, ": lambda must lie in (0, 1], got ", lambda));
  throw InvalidArgument(message(function, ": lambda[", index, "] must lie in (0, 1], got ", lambda));
}

inline void check_beta(std::string_view function, double a, double b, double lambda, Index index = -1) {
  check_shape(function, "a", a, index);
  check_shape(function, "b", b, index);
  check_sum(function, a, b, index);
  check_level(function, lambda, index);
}

/// Lower quantile with its accurate complement, Boost errors mapped to dial::Error (arguments already checked).
/// Boost returns NaN (no error) for some huge shapes (a = b = 1e200): refused, naming the arguments.
[[nodiscard]] inline double lower_quantile(double a, double b, double lambda, double& complement) {
  const double x = guarded([&] { return boost::math::ibeta_inv(a, b, lambda, &complement, BoostPolicy()); },
                           [&] { return message("dial::math::beta_var(a=", a, ", b=", b, ", lambda=", lambda, ")"); });
  if (!(x >= 0.0 && x <= 1.0 && complement >= 0.0 && complement <= 1.0)) {
    throw NumericalError(message("dial::math::beta_var(a=", a, ", b=", b, ", lambda=", lambda,
                                 "): the quantile could not be computed, got ", x, " (complement ", complement, ")"));
  }
  return x;
}

/// Upper quantile: the x with P(X > x) = lambda, and 1 - x.
[[nodiscard]] inline double upper_quantile(double a, double b, double lambda, double& complement) {
  const double x = guarded(
      [&] { return boost::math::ibetac_inv(a, b, lambda, &complement, BoostPolicy()); },
      [&] { return message("dial::math::beta_upper_var(a=", a, ", b=", b, ", lambda=", lambda, ")"); });
  if (!(x >= 0.0 && x <= 1.0 && complement >= 0.0 && complement <= 1.0)) {
    throw NumericalError(message("dial::math::beta_upper_var(a=", a, ", b=", b, ", lambda=", lambda,
                                 "): the quantile could not be computed, got ", x, " (complement ", complement, ")"));
  }
  return x;
}

/// Throws NumericalError unless the kernel's results are finite and the value a probability-weighted mean in
/// [0, 1] (only extreme arguments, such as denormal a or b, can reach this).
inline const ValueGradient& check_result(const ValueGradient& r, std::string_view function, double a, double b,
                                         double c, std::string_view c_name) {
  if (r.value >= 0.0 && r.value <= 1.0 && std::isfinite(r.d_a) && std::isfinite(r.d_b)) return r;
  throw NumericalError(message("dial::math::", function, "(a=", a, ", b=", b, ", ", c_name, "=", c,
                               ") gave a non-finite result: value=", r.value, ", d_a=", r.d_a, ", d_b=", r.d_b));
}

template <bool WithGradient>
[[nodiscard]] inline ValueGradient lower_cvar_unchecked(double a, double b, double lambda) {
  ValueGradient out;
  const double apb = a + b;
  if (lambda == 1.0) {  // the whole distribution: the mean
    out.value = a / apb;
    out.d_a = b / (apb * apb);
    out.d_b = -a / (apb * apb);
    return out;
  }
  double y = 0.0;
  const double x = lower_quantile(a, b, lambda, y);
  const auto m = tail_moments<WithGradient, false>(a, b, x, y, lambda, 1.0 - lambda);
  out.value = m.lower_mean;
  out.d_a = m.lower_d_a;
  out.d_b = m.lower_d_b;
  return out;
}

template <bool WithGradient>
[[nodiscard]] inline ValueGradient upper_cvar_unchecked(double a, double b, double lambda) {
  ValueGradient out;
  const double apb = a + b;
  if (lambda == 1.0) {
    out.value = a / apb;
    out.d_a = b / (apb * apb);
    out.d_b = -a / (apb * apb);
    return out;
  }
  double y = 0.0;
  const double x = upper_quantile(a, b, lambda, y);
  const auto m = tail_moments<WithGradient, true>(a, b, x, y, 1.0 - lambda, lambda);
  out.value = m.upper_mean;
  out.d_a = m.upper_d_a;
  out.d_b = m.upper_d_b;
  return out;
}

/// The CVaR kernels with Boost's errors mapped to dial::Error and non-finite results refused.
template <bool WithGradient>
[[nodiscard]] inline ValueGradient lower_cvar(double a, double b, double lambda) {
  const auto describe = [&] { return message("dial::math::beta_cvar(a=", a, ", b=", b, ", lambda=", lambda, ")"); };
  const ValueGradient r = guarded([&] { return lower_cvar_unchecked<WithGradient>(a, b, lambda); }, describe);
  return check_result(r, "beta_cvar", a, b, lambda, "lambda");
}

template <bool WithGradient>
[[nodiscard]] inline ValueGradient upper_cvar(double a, double b, double lambda) {
  const auto describe = [&] {
    return message("dial::math::beta_upper_cvar(a=", a, ", b=", b, ", lambda=", lambda, ")");
  };
  const ValueGradient r = guarded([&] { return upper_cvar_unchecked<WithGradient>(a, b, lambda); }, describe);
  return check_result(r, "beta_upper_cvar", a, b, lambda, "lambda");
}

[[nodiscard]] inline ValueGradient kl_unchecked(double a, double b, double a0, double b0) {
  using boost::math::digamma;
  using boost::math::trigamma;
  const BoostPolicy pol;
  const double apb = a + b, apb0 = a0 + b0;
  const double psi_a = digamma(a, pol), psi_b = digamma(b, pol), psi_ab = digamma(apb, pol);
  const double tri_ab = trigamma(apb, pol);
  ValueGradient out;
  out.value = lbeta(a0, b0) - lbeta(a, b) + (a - a0) * psi_a + (b - b0) * psi_b + (apb0 - apb) * psi_ab;
  out.d_a = (a - a0) * trigamma(a, pol) + (apb0 - apb) * tri_ab;
  out.d_b = (b - b0) * trigamma(b, pol) + (apb0 - apb) * tri_ab;
  return out;
}

[[nodiscard]] inline ValueGradient kl(double a, double b, double a0, double b0) {
  const auto describe = [&] {
    return message("dial::math::beta_kl(a=", a, ", b=", b, ", a0=", a0, ", b0=", b0, ")");
  };
  const ValueGradient r = guarded([&] { return kl_unchecked(a, b, a0, b0); }, describe);
  if (std::isfinite(r.value) && std::isfinite(r.d_a) && std::isfinite(r.d_b)) return r;
  throw NumericalError(message(describe(), " gave a non-finite result: value=", r.value, ", d_a=", r.d_a,
                               ", d_b=", r.d_b));
}

inline void check_sizes(std::string_view function, Index n, Index b, Index other, std::string_view other_name) {
  if (b != n) throw DimensionError(message(function, ": b has ", b, " entries, a has ", n));
  if (other != n) throw DimensionError(message(function, ": ", other_name, " has ", other, " entries, a has ", n));
}

}  // namespace detail

// ---------------------------------------------------------------------------------------------------------------
// Scalar kernels. X ~ Beta(a, b) with a, b > 0 finite and a risk level lambda in (0, 1]; anything else throws
// dial::InvalidArgument naming the value.

/// Value at risk: the lower lambda-quantile q = I^{-1}_lambda(a, b) (paper Eq. 5). lambda = 1 gives 1.
[[nodiscard]] inline double beta_var(double a, double b, double lambda) {
  detail::check_beta("beta_var", a, b, lambda);
  double y = 0.0;
  return detail::lower_quantile(a, b, lambda, y);
}

/// Lower-tail CVaR (paper Eq. 6, DESIGN 4.1): E[X | X <= VaR_lambda] = a/(a+b) I_q(a+1, b) / lambda.
/// lambda = 1 gives the mean a/(a+b); the value increases with lambda and tends to 0 as lambda -> 0.
[[nodiscard]] inline double beta_cvar(double a, double b, double lambda) {
  detail::check_beta("beta_cvar", a, b, lambda);
  return detail::lower_cvar<false>(a, b, lambda).value;
}

/// Lower-tail CVaR with its exact partial derivatives in a and b (DESIGN 4.1; method in docs/math.md).
[[nodiscard]] inline ValueGradient beta_cvar_with_gradient(double a, double b, double lambda) {
  detail::check_beta("beta_cvar_with_gradient", a, b, lambda);
  return detail::lower_cvar<true>(a, b, lambda);
}

/// Upper-tail CVaR, the mean of the top lambda fraction: E[X | X >= VaR_{1-lambda}], where VaR_{1-lambda} is the
/// x with P(X > x) = lambda (solved on the upper tail, so small lambda loses no digits to 1 - lambda).
/// lambda = 1 gives the mean; the value decreases with lambda and tends to 1 as lambda -> 0. For a cost C in
/// [0, 1] this is the usual CVaR of the cost; note beta_upper_cvar(a, b, l) = 1 - beta_cvar(b, a, l).
[[nodiscard]] inline double beta_upper_cvar(double a, double b, double lambda) {
  detail::check_beta("beta_upper_cvar", a, b, lambda);
  return detail::upper_cvar<false>(a, b, lambda).value;
}

/// Upper-tail CVaR with its exact partial derivatives in a and b.
[[nodiscard]] inline ValueGradient beta_upper_cvar_with_gradient(double a, double b, double lambda) {
  detail::check_beta("beta_upper_cvar_with_gradient", a, b, lambda);
  return detail::upper_cvar<true>(a, b, lambda);
}

/// KL(Beta(a, b) || Beta(a0, b0)) in closed form (paper Eq. 8, DESIGN 4.1). Exactly 0 when (a, b) = (a0, b0);
/// its absolute rounding error is about 1e-16 times the largest of |ln B|, |(a - a0) psi(a)|, ... (the terms
/// cancel), so values below about 1e-14 carry few correct digits and may round to tiny negatives.
[[nodiscard]] inline double beta_kl(double a, double b, double a0, double b0) {
  detail::check_shape("beta_kl", "a", a);
  detail::check_shape("beta_kl", "b", b);
  detail::check_shape("beta_kl", "a0", a0);
  detail::check_shape("beta_kl", "b0", b0);
  detail::check_sum("beta_kl", a, b);
  detail::check_sum("beta_kl", a0, b0, -1, "a0", "b0");
  return detail::kl(a, b, a0, b0).value;
}

/// KL(Beta(a, b) || Beta(a0, b0)) with its gradient in a and b (the prior (a0, b0) is held fixed):
/// d/da = (a - a0) psi'(a) + (a0 + b0 - a - b) psi'(a + b), d/db = (b - b0) psi'(b) + (a0 + b0 - a - b) psi'(a + b).
[[nodiscard]] inline ValueGradient beta_kl_with_gradient(double a, double b, double a0, double b0) {
  detail::check_shape("beta_kl_with_gradient", "a", a);
  detail::check_shape("beta_kl_with_gradient", "b", b);
  detail::check_shape("beta_kl_with_gradient", "a0", a0);
  detail::check_shape("beta_kl_with_gradient", "b0", b0);
  detail::check_sum("beta_kl_with_gradient", a, b);
  detail::check_sum("beta_kl_with_gradient", a0, b0, -1, "a0", "b0");
  return detail::kl(a, b, a0, b0);
}

// ---------------------------------------------------------------------------------------------------------------
// Batched kernels over columns of rows (one Beta per row). Outputs must have the rows' size already; nothing is
// allocated. lambda is either one level per row or a single level for the whole batch (the constraint model's
// use). A bad entry throws naming its index (the lowest bad one); rows before it have been written. A batch of
// more than kParallelRows rows is split into chunks of that many over dial::set_threads' pool: every row is the
// same computation on whichever thread, so the values are the same bit for bit with any thread count.

/// Rows per task of the batched kernels when dial::threads() > 1 (a lower-tail CVaR row with its gradient
/// costs about 2 microseconds of one core, docs/performance.md "math: Beta risk kernels").
inline constexpr Index kParallelRows = 256;

namespace detail {

template <class Level, class Kernel>
void for_each_row(std::string_view function, const ArrayCRef& a, const ArrayCRef& b, Level&& level, Kernel&& kernel) {
  const Index n = a.size();
  const auto rows = [&](Index begin, Index end) {
    for (Index i = begin; i < end; ++i) {
      const double ai = a[i], bi = b[i], li = level(i);
      check_shape(function, "a", ai, i);
      check_shape(function, "b", bi, i);
      check_sum(function, ai, bi, i);
      kernel(i, ai, bi, li);
    }
  };
  const Index chunks = (n + kParallelRows - 1) / kParallelRows;
  if (chunks < 2 || dial::threads() < 2) {
    rows(0, n);
    return;
  }
  // Each chunk stops at its first bad row; the error of the lowest such chunk is the one of the lowest row.
  std::mutex mutex;
  Index failed = chunks;
  std::exception_ptr error;
  dial::parallel_for(chunks, [&](Index c) {
    try {
      rows(c * kParallelRows, std::min(n, (c + 1) * kParallelRows));
    } catch (...) {
      const std::lock_guard<std::mutex> lock(mutex);
      if (c < failed) {
        failed = c;
        error = std::current_exception();
      }
    }
  });
  if (error) std::rethrow_exception(error);
}

template <bool Upper, bool WithGradient, class Level>
void cvar_rows(std::string_view function, const ArrayCRef& a, const ArrayCRef& b, Level&& level, ArrayRef& value,
               ArrayRef* d_a, ArrayRef* d_b) {
  for_each_row(function, a, b, level, [&](Index i, double ai, double bi, double li) {
    const ValueGradient r = Upper ? upper_cvar<WithGradient>(ai, bi, li) : lower_cvar<WithGradient>(ai, bi, li);
    value[i] = r.value;
    if constexpr (WithGradient) {
      (*d_a)[i] = r.d_a;
      (*d_b)[i] = r.d_b;
    }
  });
}

inline auto per_row_levels(std::string_view function, const ArrayCRef& lambda) {
  return [&lambda, function](Index i) {
    const double li = lambda[i];
    check_level(function, li, i);
    return li;
  };
}

inline auto one_level(std::string_view function, double lambda) {
  check_level(function, lambda);
  return [lambda](Index) { return lambda; };
}

inline void check_outputs(std::string_view function, Index n, const ArrayRef& value, const ArrayRef* d_a,
                          const ArrayRef* d_b) {
  if (value.size() != n) throw DimensionError(message(function, ": value has ", value.size(), " entries, expected ", n));
  if (d_a && d_a->size() != n) throw DimensionError(message(function, ": d_a has ", d_a->size(), " entries, expected ", n));
  if (d_b && d_b->size() != n) throw DimensionError(message(function, ": d_b has ", d_b->size(), " entries, expected ", n));
}

}  // namespace detail

/// value[i] = beta_var(a[i], b[i], lambda[i]).
inline void beta_var(const ArrayCRef& a, const ArrayCRef& b, const ArrayCRef& lambda, ArrayRef value) {
  constexpr std::string_view fn = "beta_var";
  detail::check_sizes(fn, a.size(), b.size(), lambda.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, nullptr, nullptr);
  detail::for_each_row(fn, a, b, detail::per_row_levels(fn, lambda), [&](Index i, double ai, double bi, double li) {
    double y = 0.0;
    value[i] = detail::lower_quantile(ai, bi, li, y);
  });
}

/// value[i] = beta_var(a[i], b[i], lambda).
inline void beta_var(const ArrayCRef& a, const ArrayCRef& b, double lambda, ArrayRef value) {
  constexpr std::string_view fn = "beta_var";
  detail::check_sizes(fn, a.size(), b.size(), a.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, nullptr, nullptr);
  detail::for_each_row(fn, a, b, detail::one_level(fn, lambda), [&](Index i, double ai, double bi, double li) {
    double y = 0.0;
    value[i] = detail::lower_quantile(ai, bi, li, y);
  });
}

/// value[i] = beta_cvar(a[i], b[i], lambda[i]).
inline void beta_cvar(const ArrayCRef& a, const ArrayCRef& b, const ArrayCRef& lambda, ArrayRef value) {
  constexpr std::string_view fn = "beta_cvar";
  detail::check_sizes(fn, a.size(), b.size(), lambda.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, nullptr, nullptr);
  detail::cvar_rows<false, false>(fn, a, b, detail::per_row_levels(fn, lambda), value, nullptr, nullptr);
}

/// value[i] = beta_cvar(a[i], b[i], lambda).
inline void beta_cvar(const ArrayCRef& a, const ArrayCRef& b, double lambda, ArrayRef value) {
  constexpr std::string_view fn = "beta_cvar";
  detail::check_sizes(fn, a.size(), b.size(), a.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, nullptr, nullptr);
  detail::cvar_rows<false, false>(fn, a, b, detail::one_level(fn, lambda), value, nullptr, nullptr);
}

/// Lower-tail CVaR and its gradient per row, one level per row.
inline void beta_cvar_with_gradient(const ArrayCRef& a, const ArrayCRef& b, const ArrayCRef& lambda, ArrayRef value,
                                    ArrayRef d_a, ArrayRef d_b) {
  constexpr std::string_view fn = "beta_cvar_with_gradient";
  detail::check_sizes(fn, a.size(), b.size(), lambda.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, &d_a, &d_b);
  detail::cvar_rows<false, true>(fn, a, b, detail::per_row_levels(fn, lambda), value, &d_a, &d_b);
}

/// Lower-tail CVaR and its gradient per row, one level for the whole batch.
inline void beta_cvar_with_gradient(const ArrayCRef& a, const ArrayCRef& b, double lambda, ArrayRef value,
                                    ArrayRef d_a, ArrayRef d_b) {
  constexpr std::string_view fn = "beta_cvar_with_gradient";
  detail::check_sizes(fn, a.size(), b.size(), a.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, &d_a, &d_b);
  detail::cvar_rows<false, true>(fn, a, b, detail::one_level(fn, lambda), value, &d_a, &d_b);
}

/// value[i] = beta_upper_cvar(a[i], b[i], lambda[i]).
inline void beta_upper_cvar(const ArrayCRef& a, const ArrayCRef& b, const ArrayCRef& lambda, ArrayRef value) {
  constexpr std::string_view fn = "beta_upper_cvar";
  detail::check_sizes(fn, a.size(), b.size(), lambda.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, nullptr, nullptr);
  detail::cvar_rows<true, false>(fn, a, b, detail::per_row_levels(fn, lambda), value, nullptr, nullptr);
}

/// value[i] = beta_upper_cvar(a[i], b[i], lambda).
inline void beta_upper_cvar(const ArrayCRef& a, const ArrayCRef& b, double lambda, ArrayRef value) {
  constexpr std::string_view fn = "beta_upper_cvar";
  detail::check_sizes(fn, a.size(), b.size(), a.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, nullptr, nullptr);
  detail::cvar_rows<true, false>(fn, a, b, detail::one_level(fn, lambda), value, nullptr, nullptr);
}

/// Upper-tail CVaR and its gradient per row, one level per row.
inline void beta_upper_cvar_with_gradient(const ArrayCRef& a, const ArrayCRef& b, const ArrayCRef& lambda,
                                          ArrayRef value, ArrayRef d_a, ArrayRef d_b) {
  constexpr std::string_view fn = "beta_upper_cvar_with_gradient";
  detail::check_sizes(fn, a.size(), b.size(), lambda.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, &d_a, &d_b);
  detail::cvar_rows<true, true>(fn, a, b, detail::per_row_levels(fn, lambda), value, &d_a, &d_b);
}

/// Upper-tail CVaR and its gradient per row, one level for the whole batch.
inline void beta_upper_cvar_with_gradient(const ArrayCRef& a, const ArrayCRef& b, double lambda, ArrayRef value,
                                          ArrayRef d_a, ArrayRef d_b) {
  constexpr std::string_view fn = "beta_upper_cvar_with_gradient";
  detail::check_sizes(fn, a.size(), b.size(), a.size(), "lambda");
  detail::check_outputs(fn, a.size(), value, &d_a, &d_b);
  detail::cvar_rows<true, true>(fn, a, b, detail::one_level(fn, lambda), value, &d_a, &d_b);
}

/// value[i] = beta_kl(a[i], b[i], a0, b0): every row against one prior Beta(a0, b0) (the regulariser, Eq. 8).
inline void beta_kl(const ArrayCRef& a, const ArrayCRef& b, double a0, double b0, ArrayRef value) {
  constexpr std::string_view fn = "beta_kl";
  detail::check_sizes(fn, a.size(), b.size(), a.size(), "value");
  detail::check_outputs(fn, a.size(), value, nullptr, nullptr);
  detail::check_shape(fn, "a0", a0);
  detail::check_shape(fn, "b0", b0);
  detail::check_sum(fn, a0, b0, -1, "a0", "b0");
  detail::for_each_row(fn, a, b, [](Index) { return 1.0; },
                       [&](Index i, double ai, double bi, double) { value[i] = detail::kl(ai, bi, a0, b0).value; });
}

/// KL of every row against one prior Beta(a0, b0), with the gradient in each row's (a, b).
inline void beta_kl_with_gradient(const ArrayCRef& a, const ArrayCRef& b, double a0, double b0, ArrayRef value,
                                  ArrayRef d_a, ArrayRef d_b) {
  constexpr std::string_view fn = "beta_kl_with_gradient";
  detail::check_sizes(fn, a.size(), b.size(), a.size(), "value");
  detail::check_outputs(fn, a.size(), value, &d_a, &d_b);
  detail::check_shape(fn, "a0", a0);
  detail::check_shape(fn, "b0", b0);
  detail::check_sum(fn, a0, b0, -1, "a0", "b0");
  detail::for_each_row(fn, a, b, [](Index) { return 1.0; }, [&](Index i, double ai, double bi, double) {
    const ValueGradient r = detail::kl(ai, bi, a0, b0);
    value[i] = r.value;
    d_a[i] = r.d_a;
    d_b[i] = r.d_b;
  });
}

}  // namespace dial::math
