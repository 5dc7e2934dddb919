// Special-function facade over Boost.Math: one policy for the whole library, Boost's errors mapped to dial::Error.
// Reference: DESIGN.md 4.1 (promote_double<false>) and 6; Boost.Math policies (errors, promotion).
#pragma once

#include <boost/math/policies/policy.hpp>
#include <boost/math/special_functions/beta.hpp>
#include <boost/math/special_functions/digamma.hpp>
#include <boost/math/special_functions/gamma.hpp>
#include <boost/math/special_functions/trigamma.hpp>
#include <cmath>
#include <cstddef>
#include <exception>
#include <stdexcept>
#include <string_view>

#include "dial/core/error.hpp"

namespace dial::math {

/// The Boost.Math policy of dial. `promote_double<false>` keeps the arithmetic in double: Boost's default
/// promotes to long double on x86-64, about 10x slower for ibeta_inv, for relative differences below 1e-13
/// (measured in tests/math/test_special.cpp). Every error Boost can raise is thrown, and the facade below turns
/// it into a dial::Error; underflow to zero and denormal results are accepted silently, as IEEE arithmetic does.
using BoostPolicy = boost::math::policies::policy<
    boost::math::policies::promote_float<false>, boost::math::policies::promote_double<false>,
    boost::math::policies::domain_error<boost::math::policies::throw_on_error>,
    boost::math::policies::pole_error<boost::math::policies::throw_on_error>,
    boost::math::policies::overflow_error<boost::math::policies::throw_on_error>,
    boost::math::policies::evaluation_error<boost::math::policies::throw_on_error>,
    boost::math::policies::rounding_error<boost::math::policies::throw_on_error>,
    boost::math::policies::indeterminate_result_error<boost::math::policies::throw_on_error>,
    boost::math::policies::underflow_error<boost::math::policies::ignore_error>,
    boost::math::policies::denorm_error<boost::math::policies::ignore_error>>;

namespace detail {

/// Runs a Boost call and rethrows anything it raises as dial::Error: std::domain_error (an argument outside the
/// function's domain; Boost raises pole and indeterminate-result errors as std::domain_error too) as
/// InvalidArgument, everything else (overflow, evaluation or rounding error) as NumericalError; a dial::Error
/// passes through unchanged. `describe` builds the message (function name and
/// arguments) only on that cold path.
template <class Call, class Describe>
auto guarded(Call&& call, Describe&& describe) -> decltype(call()) {
  try {
    return call();
  } catch (const Error&) {
    throw;
  } catch (const std::domain_error& e) {
    throw InvalidArgument(message(describe(), ": ", e.what()));
  } catch (const std::exception& e) {
    throw NumericalError(message(describe(), ": ", e.what()));
  }
}

/// a, b and their sum are checked by the facade below and by the kernels of beta.hpp with the same messages;
/// `index` >= 0 names an entry of a batch ("a[3]").
inline void check_shape(std::string_view function, std::string_view name, double value, std::ptrdiff_t index = -1) {
  if (value > 0.0 && std::isfinite(value)) return;
  if (index < 0) throw InvalidArgument(message(function, ": ", name, " must be positive and finite, got ", value));
  throw InvalidArgument(
      message(function, ": ", name, "[", index, "] must be positive and finite, got ", value));
}

inline void require_unit(std::string_view function, std::string_view name, double value) {
  if (!(value >= 0.0 && value <= 1.0)) {
    throw InvalidArgument(message(function, ": ", name, " must lie in [0, 1], got ", value));
  }
}

/// a + b must not overflow: Boost's incomplete-beta inverse aborts on an assertion for a = b = 1e308.
inline void check_sum(std::string_view function, double a, double b, std::ptrdiff_t index = -1,
                      std::string_view a_name = "a", std::string_view b_name = "b") {
  if (std::isfinite(a + b)) return;
  if (index < 0) {
    throw InvalidArgument(message(function, ": ", a_name, " + ", b_name, " must be finite, got ", a_name, "=", a, ", ",
                                  b_name, "=", b));
  }
  throw InvalidArgument(message(function, ": ", a_name, "[", index, "] + ", b_name, "[", index,
                                "] must be finite, got ", a, " and ", b));
}

/// A probability or quantile Boost returned without raising an error must lie in [0, 1]: for some huge shapes
/// (a = b = 1e200) the inverse returns NaN silently. Refused as NumericalError, `describe` naming the call.
template <class Describe>
double require_unit_result(double x, Describe&& describe) {
  if (!(x >= 0.0 && x <= 1.0)) throw NumericalError(message(describe(), " could not be computed, got ", x));
  return x;
}

}  // namespace detail

/// Regularized incomplete beta I_x(a, b) = P(X <= x) for X ~ Beta(a, b); a, b > 0, x in [0, 1].
/// InvalidArgument unless a + b is finite (Boost returns 0 for a = b = 1e308 at x = 1/2, where I is 1/2);
/// NumericalError where Boost's answer is not in [0, 1] (NaN, silently, for a = b = 1e200).
[[nodiscard]] inline double ibeta(double a, double b, double x) {
  detail::check_shape("ibeta", "a", a);
  detail::check_shape("ibeta", "b", b);
  detail::check_sum("ibeta", a, b);
  detail::require_unit("ibeta", "x", x);
  const auto describe = [&] { return message("dial::math::ibeta(a=", a, ", b=", b, ", x=", x, ")"); };
  return detail::require_unit_result(
      detail::guarded([&] { return boost::math::ibeta(a, b, x, BoostPolicy()); }, describe), describe);
}

/// Complement 1 - I_x(a, b) = P(X > x), accurate where it is small. Errors as ibeta.
[[nodiscard]] inline double ibetac(double a, double b, double x) {
  detail::check_shape("ibetac", "a", a);
  detail::check_shape("ibetac", "b", b);
  detail::check_sum("ibetac", a, b);
  detail::require_unit("ibetac", "x", x);
  const auto describe = [&] { return message("dial::math::ibetac(a=", a, ", b=", b, ", x=", x, ")"); };
  return detail::require_unit_result(
      detail::guarded([&] { return boost::math::ibetac(a, b, x, BoostPolicy()); }, describe), describe);
}

/// The x in [0, 1] with I_x(a, b) = p (the p-quantile of Beta(a, b)). When `complement` is not null it receives
/// 1 - x, computed accurately even when x is within rounding of 1. InvalidArgument unless a + b is finite;
/// NumericalError where Boost's answer is not in [0, 1] (NaN for some huge shapes, e.g. a = b = 1e200).
[[nodiscard]] inline double ibeta_inv(double a, double b, double p, double* complement = nullptr) {
  detail::check_shape("ibeta_inv", "a", a);
  detail::check_shape("ibeta_inv", "b", b);
  detail::check_sum("ibeta_inv", a, b);
  detail::require_unit("ibeta_inv", "p", p);
  const auto describe = [&] { return message("dial::math::ibeta_inv(a=", a, ", b=", b, ", p=", p, ")"); };
  const double x =
      detail::guarded([&] { return boost::math::ibeta_inv(a, b, p, complement, BoostPolicy()); }, describe);
  if (complement != nullptr) detail::require_unit_result(*complement, describe);
  return detail::require_unit_result(x, describe);
}

/// The x in [0, 1] with 1 - I_x(a, b) = q (the upper q-quantile); `complement` receives 1 - x. Errors as
/// ibeta_inv.
[[nodiscard]] inline double ibetac_inv(double a, double b, double q, double* complement = nullptr) {
  detail::check_shape("ibetac_inv", "a", a);
  detail::check_shape("ibetac_inv", "b", b);
  detail::check_sum("ibetac_inv", a, b);
  detail::require_unit("ibetac_inv", "q", q);
  const auto describe = [&] { return message("dial::math::ibetac_inv(a=", a, ", b=", b, ", q=", q, ")"); };
  const double x =
      detail::guarded([&] { return boost::math::ibetac_inv(a, b, q, complement, BoostPolicy()); }, describe);
  if (complement != nullptr) detail::require_unit_result(*complement, describe);
  return detail::require_unit_result(x, describe);
}

/// Density of Beta(a, b) at x: x^(a-1) (1-x)^(b-1) / B(a, b) (Boost's ibeta_derivative). InvalidArgument
/// unless a + b is finite; NumericalError for a NaN or negative answer.
[[nodiscard]] inline double beta_density(double a, double b, double x) {
  detail::check_shape("beta_density", "a", a);
  detail::check_shape("beta_density", "b", b);
  detail::check_sum("beta_density", a, b);
  detail::require_unit("beta_density", "x", x);
  const auto describe = [&] { return message("dial::math::beta_density(a=", a, ", b=", b, ", x=", x, ")"); };
  const double density =
      detail::guarded([&] { return boost::math::ibeta_derivative(a, b, x, BoostPolicy()); }, describe);
  if (!(density >= 0.0)) throw NumericalError(message(describe(), " could not be computed, got ", density));
  return density;
}

/// ln Gamma(x) for x > 0.
[[nodiscard]] inline double lgamma(double x) {
  detail::check_shape("lgamma", "x", x);
  return detail::guarded([&] { return boost::math::lgamma(x, BoostPolicy()); },
                         [&] { return message("dial::math::lgamma(x=", x, ")"); });
}

/// ln B(a, b) = ln Gamma(a) + ln Gamma(b) - ln Gamma(a + b) for a, b > 0. Where a, b > 1e-300 and
/// 1e-290 < B(a, b) < 1e290 it is taken from Boost's beta (Lanczos, a few ulp); otherwise from the three
/// log-gammas, whose absolute error then grows like eps * ln Gamma(a + b).
[[nodiscard]] inline double lbeta(double a, double b) {
  detail::check_shape("lbeta", "a", a);
  detail::check_shape("lbeta", "b", b);
  return detail::guarded(
      [&] {
        // B(a, b) <= 1/a + 1/b, so it overflows only for denormal arguments; it underflows for large a + b.
        if (a > 1e-300 && b > 1e-300) {
          const double beta = boost::math::beta(a, b, BoostPolicy());
          if (beta > 1e-290 && beta < 1e290) return std::log(beta);
        }
        return boost::math::lgamma(a, BoostPolicy()) + boost::math::lgamma(b, BoostPolicy()) -
               boost::math::lgamma(a + b, BoostPolicy());
      },
      [&] { return message("dial::math::lbeta(a=", a, ", b=", b, ")"); });
}

/// Digamma psi(x) = d ln Gamma(x) / dx for x > 0.
[[nodiscard]] inline double digamma(double x) {
  detail::check_shape("digamma", "x", x);
  return detail::guarded([&] { return boost::math::digamma(x, BoostPolicy()); },
                         [&] { return message("dial::math::digamma(x=", x, ")"); });
}

/// Trigamma psi'(x) for x > 0.
[[nodiscard]] inline double trigamma(double x) {
  detail::check_shape("trigamma", "x", x);
  return detail::guarded([&] { return boost::math::trigamma(x, BoostPolicy()); },
                         [&] { return message("dial::math::trigamma(x=", x, ")"); });
}

namespace detail {

/// Below this fraction of |psi(b)|, psi(a + b) - psi(b) has lost more than 20 bits to cancellation (a << b; its
/// rounding error, about eps |psi(b)| / (a psi'(b)) relative, then exceeds 2^20 eps ~ 2e-10), and the gradient
/// kernels (tail_moments, ibeta_derivatives) take digamma_difference(b, a) instead (likewise with a and b
/// swapped). Above it they use the subtraction, as before, to the bit.
inline constexpr double kDigammaCancellation = 0x1.0p-20;

/// psi(x + h) - psi(x) for x, h > 0 without the cancellation of the subtraction (which loses about
/// |psi(x)| / (h psi'(x)) relative, e.g. 2^22 eps for x = 50, h = 1e-4): the recurrence
/// psi(x + 1) = psi(x) + 1/x moves x to X = x + N >= 20 through N positive terms h / ((x + j)(x + h + j)), and
/// the difference of the asymptotic series at X, ln(1 + h/X) + h / (2 X (X + h)) - sum_k B_2k / (2k) X^-2k
/// expm1(-2k ln(1 + h/X)) (k <= 6: the first omitted term is below 1e-16 of the result), has no cancellation
/// either. Relative error a few eps; at most 20 divisions.
[[nodiscard]] inline double digamma_difference(double x, double h) noexcept {
  constexpr double kShift = 20.0;
  double sum = 0.0;
  for (; x < kShift; x += 1.0) sum += 1.0 / (x * (x + h));
  const double inv_x2 = 1.0 / (x * x), log_ratio = std::log1p(h / x);
  // B_2k / (2k) for k = 1..6: 1/12, -1/120, 1/252, -1/240, 1/132, -691/32760.
  constexpr double kCoefficients[] = {1.0 / 12.0, -1.0 / 120.0, 1.0 / 252.0, -1.0 / 240.0, 1.0 / 132.0,
                                      -691.0 / 32760.0};
  double series = 0.0, power = 1.0;
  for (int k = 1; k <= 6; ++k) {
    power *= inv_x2;
    series -= kCoefficients[k - 1] * power * std::expm1(-2.0 * k * log_ratio);
  }
  return h * sum + (log_ratio + h / (2.0 * x * (x + h)) + series);
}

}  // namespace detail

}  // namespace dial::math
