// Tests of dial/math/special.hpp (the Boost.Math facade) and dial/math/ibeta_derivatives.hpp (dI/da, dI/db).
// Reference: DESIGN.md 4.1 (promote_double<false> within 1e-10 of long double; Boost errors become dial::Error).
#include <catch2/catch.hpp>

#include <boost/math/special_functions/beta.hpp>
#include <boost/math/special_functions/digamma.hpp>
#include <boost/math/special_functions/gamma.hpp>
#include <boost/math/special_functions/trigamma.hpp>
#include <array>
#include <cmath>
#include <utility>
#include <vector>

#include "dial/math/ibeta_derivatives.hpp"
#include "dial/math/special.hpp"
#include "beta_shapes.hpp"

namespace {

using dial_test::kBetaShapes;
const std::vector<double> kPoints = {1e-6, 1e-3, 0.05, 0.3, 0.5, 0.7, 0.95, 0.999, 1.0 - 1e-6};

double relative_error(long double got, long double expected) {
  if (expected == 0.0L) return static_cast<double>(std::fabs(got));
  return static_cast<double>(std::fabs((got - expected) / expected));
}

}  // namespace

TEST_CASE("special: promote_double<false> stays within 1e-10 of Boost's long-double default", "[math]") {
  // The reference is Boost's default policy evaluated in long double (64-bit mantissa), an independent precision.
  double worst_ibeta = 0.0, worst_inv = 0.0, worst_complement = 0.0, worst_other = 0.0;
  for (const double a : kBetaShapes) {
    for (const double b : kBetaShapes) {
      for (const double x : kPoints) {
        const long double al = a, bl = b, xl = x;
        const long double ibeta_ld = boost::math::ibeta(al, bl, xl);
        const long double ibetac_ld = boost::math::ibetac(al, bl, xl);
        // Results below the double range are not comparable in relative terms.
        if (ibeta_ld > 1e-290L) worst_ibeta = std::max(worst_ibeta, relative_error(dial::math::ibeta(a, b, x), ibeta_ld));
        if (ibetac_ld > 1e-290L) worst_ibeta = std::max(worst_ibeta, relative_error(dial::math::ibetac(a, b, x), ibetac_ld));
        // The quantile at a level x, with its complement.
        double complement = 0.0;
        const double q = dial::math::ibeta_inv(a, b, x, &complement);
        long double complement_ld = 0.0L;
        const long double q_ld = boost::math::ibeta_inv(al, bl, xl, &complement_ld);
        if (q_ld > 1e-290L) worst_inv = std::max(worst_inv, relative_error(q, q_ld));
        if (complement_ld > 1e-290L) worst_complement = std::max(worst_complement, relative_error(complement, complement_ld));
      }
      worst_other = std::max(worst_other, relative_error(dial::math::lbeta(a, b),
                                                         boost::math::lgamma(static_cast<long double>(a)) +
                                                             boost::math::lgamma(static_cast<long double>(b)) -
                                                             boost::math::lgamma(static_cast<long double>(a + b))));
    }
    worst_other = std::max(worst_other, relative_error(dial::math::digamma(a), boost::math::digamma(static_cast<long double>(a))));
    worst_other = std::max(worst_other, relative_error(dial::math::trigamma(a), boost::math::trigamma(static_cast<long double>(a))));
    worst_other = std::max(worst_other, relative_error(dial::math::lgamma(a), boost::math::lgamma(static_cast<long double>(a))));
  }
  WARN("facade vs long double, max relative error: ibeta/ibetac " << worst_ibeta << ", ibeta_inv " << worst_inv
                                                                    << ", its complement " << worst_complement
                                                                    << ", lbeta/digamma/trigamma/lgamma " << worst_other);
  CHECK(worst_ibeta <= 1e-10);
  CHECK(worst_inv <= 1e-10);
  CHECK(worst_complement <= 1e-10);
  CHECK(worst_other <= 1e-10);
}

TEST_CASE("special: bad arguments and Boost errors surface as dial::Error naming the value", "[math]") {
  using Catch::Contains;
  CHECK_THROWS_AS(dial::math::ibeta(-1.0, 2.0, 0.5), dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::math::ibeta(-1.0, 2.0, 0.5), Contains("a must be positive") && Contains("-1"));
  CHECK_THROWS_WITH(dial::math::ibeta(1.0, 2.0, 1.5), Contains("x must lie in [0, 1]") && Contains("1.5"));
  CHECK_THROWS_WITH(dial::math::ibeta_inv(1.0, 2.0, std::nan("")), Contains("p must lie in [0, 1]") && Contains("nan"));
  CHECK_THROWS_WITH(dial::math::ibetac_inv(1.0, INFINITY, 0.5), Contains("b must be positive") && Contains("inf"));
  CHECK_THROWS_AS(dial::math::digamma(0.0), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::math::trigamma(-3.0), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::math::lbeta(2.0, 0.0), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::math::beta_density(2.0, 1.0, -0.1), dial::InvalidArgument);
  // ln Gamma(1e307) ~ 7e309 overflows double: Boost raises std::overflow_error, the facade a NumericalError.
  CHECK_THROWS_AS(dial::math::lgamma(1e307), dial::NumericalError);
  CHECK_THROWS_WITH(dial::math::lgamma(1e307), Contains("lgamma(x=9.9999999999999999e+306)") && Contains("overflow"));
  CHECK_THROWS_AS(dial::math::lgamma(1e307), dial::Error);
}

TEST_CASE("special: the quantile functions refuse an overflowing a + b and Boost's silent NaN", "[math]") {
  using Catch::Contains;
  // The kernels of beta.hpp had these guards; the facade passed the same Boost calls through unguarded: a = b =
  // 1e308 reached an assertion inside Boost, a = b = 1e200 returned NaN with no error.
  CHECK_THROWS_WITH(dial::math::ibeta_inv(1e308, 1e308, 0.3),
                    Contains("ibeta_inv: a + b must be finite") && Contains("1e+308"));
  CHECK_THROWS_AS(dial::math::ibetac_inv(1e308, 1e308, 0.3), dial::InvalidArgument);
  double complement = -1.0;
  CHECK_THROWS_WITH(dial::math::ibeta_inv(1e200, 1e200, 0.3, &complement),
                    Contains("dial::math::ibeta_inv(a=9.9999999999999997e+199") &&
                        Contains("could not be computed, got") && Contains("nan"));
  CHECK_THROWS_AS(dial::math::ibeta_inv(1e200, 1e200, 0.3), dial::NumericalError);
  // The same for I itself and the density: Boost gives I = 0 for a = b = 1e308 at x = 1/2 (it is 1/2 by
  // symmetry) and NaN, without an error, for a = b = 1e200.
  CHECK_THROWS_WITH(dial::math::ibeta(1e308, 1e308, 0.5), Contains("ibeta: a + b must be finite"));
  CHECK_THROWS_AS(dial::math::ibetac(1e308, 1e308, 0.5), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::math::beta_density(1e308, 1e308, 0.5), dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::math::ibeta(1e200, 1e200, 0.5),
                    Contains("dial::math::ibeta(a=9.9999999999999997e+199") && Contains("could not be computed"));
  CHECK_THROWS_AS(dial::math::ibetac(1e200, 1e200, 0.5), dial::NumericalError);
  CHECK(dial::math::ibeta(1e6, 1e6, 0.5) == Approx(0.5).epsilon(1e-12));
  // Large but ordinary shapes still work, with the complement.
  const double x = dial::math::ibeta_inv(1e6, 1e6, 0.5, &complement);
  CHECK(x == Approx(0.5).epsilon(1e-12));
  CHECK(complement == Approx(0.5).epsilon(1e-12));
  CHECK(dial::math::ibetac_inv(2.0, 1e6, 0.5) > 0.0);
}

TEST_CASE("special: the facade agrees with closed forms", "[math]") {
  // Beta(1, 1) is uniform; Beta(a, 1) has CDF x^a; psi(1) = -gamma; psi'(1) = pi^2 / 6; B(2, 3) = 1/12.
  CHECK(dial::math::ibeta(1.0, 1.0, 0.3) == Approx(0.3).epsilon(1e-15));
  CHECK(dial::math::ibeta(2.5, 1.0, 0.3) == Approx(std::pow(0.3, 2.5)).epsilon(1e-14));
  CHECK(dial::math::ibeta_inv(2.5, 1.0, 0.2) == Approx(std::pow(0.2, 1.0 / 2.5)).epsilon(1e-14));
  CHECK(dial::math::digamma(1.0) == Approx(-0.57721566490153286).epsilon(1e-15));
  CHECK(dial::math::trigamma(1.0) == Approx(M_PI * M_PI / 6.0).epsilon(1e-15));
  CHECK(dial::math::lbeta(2.0, 3.0) == Approx(std::log(1.0 / 12.0)).epsilon(1e-15));
  CHECK(dial::math::beta_density(2.0, 3.0, 0.25) == Approx(12.0 * 0.25 * 0.75 * 0.75).epsilon(1e-14));
  // lbeta switches to log-gammas where B(a, b) underflows; both branches agree with the long-double sum.
  const long double big = boost::math::lgamma(1000.0L) + boost::math::lgamma(2000.0L) - boost::math::lgamma(3000.0L);
  CHECK(relative_error(dial::math::lbeta(1000.0, 2000.0), big) < 1e-12);
}

TEST_CASE("ibeta_derivatives: dI/da and dI/db match central differences of Boost's long-double ibeta", "[math]") {
  // Independent check: Boost's ibeta in long double (its own series / continued fractions / asymptotics),
  // differentiated by Richardson-extrapolated central differences with a relative step. Where I is close to 1
  // the complement ibetac is differenced instead (d(1 - I) = -dI), so no digits are lost to 1 - I.
  double worst = 0.0, worst_value = 0.0;
  int compared = 0, underflow = 0, unsettled = 0;
  for (const double a : kBetaShapes) {
    for (const double b : kBetaShapes) {
      for (const double x : kPoints) {
        const auto got = dial::math::ibeta_derivatives(a, b, x);
        const long double value_ld = boost::math::ibeta(static_cast<long double>(a), static_cast<long double>(b),
                                                        static_cast<long double>(x));
        if (value_ld > 1e-280L) worst_value = std::max(worst_value, relative_error(got.value, value_ld));
        // Difference the smaller tail (ibeta, or ibetac where I > 1/2: d(1 - I) = -dI), in logarithms against
        // ln theta with relative steps 1e-3, 5e-4, 2.5e-4, Richardson-extrapolated twice: tails like x^a vary
        // as exp(a ln x), which a linear step would resolve poorly.
        const bool use_complement = value_ld > 0.5L;
        const auto log_tail = [&](long double aa, long double bb) {
          return std::log(use_complement ? boost::math::ibetac(aa, bb, static_cast<long double>(x))
                                         : boost::math::ibeta(aa, bb, static_cast<long double>(x)));
        };
        const long double tail = std::exp(log_tail(a, b));
        for (int which = 0; which < 2; ++which) {
          const long double theta = which == 0 ? a : b;
          const auto f = [&](long double s) { return which == 0 ? log_tail(a * s, b) : log_tail(a, b * s); };
          const auto central = [&](long double d) { return (f(1 + d) - f(1 - d)) / (2 * d); };
          const long double c1 = central(1e-3L), c2 = central(5e-4L), c3 = central(2.5e-4L);
          const long double r1 = (4 * c2 - c1) / 3, r2 = (4 * c3 - c2) / 3;
          const long double fd = (use_complement ? -1 : 1) * r2 * tail / theta;
          const double analytic = which == 0 ? got.d_a : got.d_b;
          // Derivatives below the double range (the tail itself underflows, e.g. I_1e-6(200, b) ~ 1e-1200) and
          // quotients whose extrapolation has not settled are not compared.
          if (std::fabs(fd) < 1e-290L) {
            ++underflow;
            continue;
          }
          if (std::fabs(r1 - r2) > 1e-7L * std::fabs(r2)) {
            ++unsettled;
            continue;
          }
          ++compared;
          INFO("a=" << a << " b=" << b << " x=" << x << " d" << (which == 0 ? "a" : "b") << " analytic=" << analytic
                    << " fd=" << static_cast<double>(fd));
          CHECK(relative_error(analytic, fd) <= 1e-9);
          worst = std::max(worst, relative_error(analytic, fd));
        }
      }
    }
  }
  WARN("ibeta_derivatives vs finite differences of long-double ibeta: " << compared << " compared, " << underflow
                                                                         << " below the double range, " << unsettled
                                                                         << " unsettled quotients skipped; max relative error "
                                                                         << worst << "; value vs Boost max rel. error "
                                                                         << worst_value);
  CHECK(unsettled <= 20);
  // 1350 of the 2 * 9^3 derivatives are compared; the skips depend only on Boost's long-double ibeta, so this
  // floor documents the coverage more than it guards the library.
  CHECK(compared >= 1300);
  CHECK(worst_value <= 1e-12);
}

TEST_CASE("ibeta_derivatives: closed forms and edge values", "[math]") {
  // I_x(a, 1) = x^a: dI/da = x^a ln x. I_x(1, b) = 1 - (1 - x)^b: dI/db = -(1 - x)^b ln(1 - x).
  for (const double a : {0.05, 0.7, 3.0, 150.0}) {
    for (const double x : {1e-3, 0.2, 0.6, 0.97}) {
      const auto d = dial::math::ibeta_derivatives(a, 1.0, x);
      CHECK(d.value == Approx(std::pow(x, a)).epsilon(1e-12));
      CHECK(d.d_a == Approx(std::pow(x, a) * std::log(x)).epsilon(1e-11));
      const auto e = dial::math::ibeta_derivatives(1.0, a, x);
      CHECK(e.d_b == Approx(-std::pow(1.0 - x, a) * std::log1p(-x)).epsilon(1e-11));
    }
  }
  const auto zero = dial::math::ibeta_derivatives(2.0, 3.0, 0.0);
  CHECK(zero.value == 0.0);
  CHECK(zero.d_a == 0.0);
  const auto one = dial::math::ibeta_derivatives(2.0, 3.0, 1.0);
  CHECK(one.value == 1.0);
  CHECK(one.d_b == 0.0);
  CHECK_THROWS_AS(dial::math::ibeta_derivatives(0.0, 3.0, 0.5), dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::math::ibeta_derivatives(1.0, 3.0, 2.0), Catch::Contains("x must lie in [0, 1], got 2"));
}

TEST_CASE("ibeta_derivatives: tiny lower tails and small shapes keep their relative accuracy", "[math]") {
  // Far below the bulk of a concentrated Beta(a, 1) the mirror series is the cheaper one; 1 - (upper tail)
  // gave -2.2e-16 for I_0.996(1e4, 1) = 3.9e-18 before. I_x(a, 1) = x^a, dI/da = x^a ln x.
  for (const auto& [a, x] : {std::pair{1e4, 0.996}, std::pair{1e5, 0.999}, std::pair{3e3, 0.99}}) {
    INFO("a = " << a << ", x = " << x);
    const auto d = dial::math::ibeta_derivatives(a, 1.0, x);
    const double exact = std::exp(a * std::log(x));
    CHECK(d.value > 0.0);
    CHECK(d.value == Approx(exact).epsilon(1e-11));
    CHECK(d.d_a == Approx(exact * std::log(x)).epsilon(1e-10));
  }
  // Small a: slope_a - 1/a cancelled (-psi(a) ~ 1/a); I_0.5(a, 1) = 0.5^a, dI/da = 0.5^a ln 0.5.
  for (const double a : {1e-4, 1e-6, 1e-10, 1e-14, 1e-20}) {
    INFO("a = " << a);
    const auto d = dial::math::ibeta_derivatives(a, 1.0, 0.5);
    CHECK(d.value == Approx(std::pow(0.5, a)).epsilon(1e-13));
    CHECK(d.d_a == Approx(std::pow(0.5, a) * std::log(0.5)).epsilon(1e-13));
  }
  // Small b on the mirror side (I_0.9(1, b) is summed as 1 - I_0.1(b, 1)): dI/db = -(1 - x)^b ln(1 - x).
  for (const double b : {1e-4, 1e-5}) {
    INFO("b = " << b);
    const auto d = dial::math::ibeta_derivatives(1.0, b, 0.9);
    CHECK(d.value == Approx(-std::expm1(b * std::log(0.1))).epsilon(1e-11));
    CHECK(d.d_b == Approx(-std::pow(0.1, b) * std::log(0.1)).epsilon(1e-13));
  }
  // a + b must not overflow.
  CHECK_THROWS_WITH(dial::math::ibeta_derivatives(1e308, 1e308, 0.5), Catch::Contains("a + b must be finite"));
}

TEST_CASE("special: digamma_difference gives psi(x + h) - psi(x) without cancellation", "[math]") {
  // References: mpmath 1.3, 40 digits, digamma(mpf(x) + mpf(h)) - digamma(mpf(x)) with x, h the doubles below.
  // The subtraction of two doubles loses |psi(x)| / (h psi'(x)) (2e9 eps for x = 50, h = 1e-4).
  const std::vector<std::array<double, 3>> cases = {{50.0, 1e-4, 2.0201312822725137184e-6},
                                                    {0.5, 1e-6, 4.9347937861625917853e-6},
                                                    {1000.0, 1e-4, 1.0005001166166117196e-7},
                                                    {1e-3, 1e-9, 0.0010000006425341946898},
                                                    {7.25, 0.03, 0.0044265828194326425847}};
  for (const auto& [x, h, expected] : cases) {
    INFO("x=" << x << " h=" << h);
    CHECK(dial::math::detail::digamma_difference(x, h) == Approx(expected).epsilon(1e-15));
  }
  // The subtraction it replaces is off by far more at the first case (so the check above is not vacuous).
  CHECK(std::abs(dial::math::digamma(50.0 + 1e-4) - dial::math::digamma(50.0) - 2.0201312822725137184e-6) >
        1e-13 * 2.0201312822725137184e-6);
}

TEST_CASE("ibeta_derivatives: the b derivative keeps its accuracy for a << b (and the a one for b << a)", "[math]") {
  // References: mpmath 1.3 at 60 digits, betainc(a, b, 0, x, regularized=True) and mp.diff of it in a and b,
  // with a, b, x the doubles below. The subtraction psi(a + b) - psi(b) cost about 2e-10 and 7e-9 relative in d_b.
  struct Point {
    double a, b, x, value, d_a, d_b;
  };
  for (const Point& p : {Point{1e-4, 50.0, 0x1.0p-33, 0.99816221750825391522, -18.361008419839684823,
                               2.0164187087519490765e-6},
                         Point{1e-4, 1000.0, 0x1.0p-66, 0.99618097855753770456, -38.11727866427681919,
                               9.9667918521806683885e-8}}) {
    const auto r = dial::math::ibeta_derivatives(p.a, p.b, p.x);
    INFO("a=" << p.a << " b=" << p.b << " x=" << p.x);
    CHECK(r.value == Approx(p.value).epsilon(1e-14));
    CHECK(r.d_a == Approx(p.d_a).epsilon(1e-13));
    CHECK(r.d_b == Approx(p.d_b).epsilon(1e-13));
    // The mirror, where 1 - x is exact (not 1 - 2^-66, which rounds to 1): I_{1-x}(b, a) = 1 - I_x(a, b), so its
    // d_a is -d_b above (psi(a + b) - psi(a) for b << a, on the mirror series).
    if (p.x < 0x1.0p-53) continue;
    const auto m = dial::math::ibeta_derivatives(p.b, p.a, 1.0 - p.x);
    CHECK(m.d_b == Approx(-p.d_a).epsilon(1e-12));
    CHECK(m.d_a == Approx(-p.d_b).epsilon(1e-12));
  }
}

TEST_CASE("special: lbeta of a denormal shape, where B(a, 1) = 1/a overflows, follows from the log-gammas", "[math]") {
  // B(a, 1) = Gamma(a) Gamma(1) / Gamma(a + 1) = 1 / a exactly, and B(a, 2) = 1 / (a (a + 1)): ln B = -ln a to
  // double precision for these a (713.8 for a = 1e-310, past ln DBL_MAX = 709.8).
  for (const double a : {1e-310, 4e-320}) {
    INFO("a = " << a);
    CHECK(dial::math::lbeta(a, 1.0) == Approx(-std::log(a)).epsilon(1e-15));
    CHECK(dial::math::lbeta(1.0, a) == Approx(-std::log(a)).epsilon(1e-15));
    CHECK(dial::math::lbeta(a, 2.0) == Approx(-std::log(a)).epsilon(1e-15));
  }
}
