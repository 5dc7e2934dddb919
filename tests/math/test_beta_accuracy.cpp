// Accuracy of the Beta CVaR kernels over a, b in [0.05, 200], lambda in [1e-4, 1]: values vs long-double quadrature,
// gradients vs central differences and vs quadrature of the integral form. Reference: DESIGN.md 4.1.
#include <catch2/catch.hpp>

#include <boost/math/quadrature/tanh_sinh.hpp>
#include <boost/math/special_functions/beta.hpp>
#include <boost/math/special_functions/digamma.hpp>
#include <boost/math/special_functions/gamma.hpp>
#include <cmath>
#include <vector>

#include "dial/math/beta.hpp"
#include "beta_shapes.hpp"

namespace {

using Real = long double;

using dial_test::kBetaShapes;
const std::vector<double> kLevels = {1e-4, 1e-3, 0.01, 0.05, 0.2, 0.5, 0.8, 0.95, 0.999, 1.0};

/// Long-double reference for the tail moments of Beta(a, b), by tanh-sinh quadrature. Every integral runs over
/// [0, w] with w <= 1/2 in the variable measured from the endpoint it starts at (x from 0, or s = 1 - x from 1),
/// so the endpoint singularity of x^(a-1) or (1-x)^(b-1) sits at 0 where the abscissae carry full precision.
class Reference {
 public:
  Reference(double a, double b)
      : a_(a), b_(b), log_norm_(boost::math::lgamma(a_) + boost::math::lgamma(b_) - boost::math::lgamma(a_ + b_)) {}

  struct Moments {
    Real mass = 0;   // P(X in the tail)
    Real first = 0;  // E[X; X in the tail]
  };

  /// Tail below x (x = VaR) when `lower`, above it otherwise; `x` and `y` = 1 - x both accurate.
  Moments tail(Real x, Real y, bool lower) const {
    const Real mean = a_ / (a_ + b_);
    if (lower == (x <= 0.5L)) {
      // Integrate the requested tail directly: from 0 to x (lower) or, in s = 1 - t, from 0 to y (upper).
      return lower ? integrate_from_zero(x) : integrate_from_one(y);
    }
    // The requested tail is the larger side: its complement is integrated and subtracted from the totals.
    const Moments other = lower ? integrate_from_one(y) : integrate_from_zero(x);
    return {1.0L - other.mass, mean - other.first};
  }

  struct Gradient {
    Real d_a = 0, d_b = 0;
  };

  /// The integral form of DESIGN 4.1 over the same tail: integral (t - x) df/dtheta dt with
  /// df/da = f (ln t - psi(a) + psi(a+b)), df/db = f (ln(1-t) - psi(b) + psi(a+b)); over the whole of [0, 1] these
  /// are d(mean)/da = b/(a+b)^2 and d(mean)/db = -a/(a+b)^2, which give the larger side by complement.
  Gradient tail_gradient(Real x, Real y, bool lower) const {
    using boost::math::digamma;
    const Real shift_a = digamma(a_ + b_) - digamma(a_), shift_b = digamma(a_ + b_) - digamma(b_);
    const auto direct_low = [&] {  // integral_0^x, in t
      return Gradient{run([&](Real t) { return (t - x) * std::exp(log_density(t, 1 - t)) * (std::log(t) + shift_a); }, x),
                      run([&](Real t) { return (t - x) * std::exp(log_density(t, 1 - t)) * (std::log1p(-t) + shift_b); }, x)};
    };
    const auto direct_high = [&] {  // integral_x^1, in s = 1 - t, with t - x = y - s
      return Gradient{run([&](Real s) { return (y - s) * std::exp(log_density(1 - s, s)) * (std::log1p(-s) + shift_a); }, y),
                      run([&](Real s) { return (y - s) * std::exp(log_density(1 - s, s)) * (std::log(s) + shift_b); }, y)};
    };
    if (lower == (x <= 0.5L)) return lower ? direct_low() : direct_high();
    const Gradient other = lower ? direct_high() : direct_low();
    const Real apb = a_ + b_;
    return {b_ / (apb * apb) - other.d_a, -a_ / (apb * apb) - other.d_b};
  }

 private:
  Real log_density(Real t, Real one_minus_t) const {
    return (a_ - 1) * std::log(t) + (b_ - 1) * std::log(one_minus_t) - log_norm_;
  }

  // integral_0^w [1, t] f(t) dt.
  Moments integrate_from_zero(Real w) const {
    Moments m;
    m.mass = run([&](Real t) { return std::exp(log_density(t, 1 - t)); }, w);
    m.first = run([&](Real t) { return t * std::exp(log_density(t, 1 - t)); }, w);
    return m;
  }

  // integral_0^w [1, 1 - s] f(1 - s) ds.
  Moments integrate_from_one(Real w) const {
    Moments m;
    m.mass = run([&](Real s) { return std::exp(log_density(1 - s, s)); }, w);
    m.first = run([&](Real s) { return (1 - s) * std::exp(log_density(1 - s, s)); }, w);
    return m;
  }

  template <class F>
  Real run(F f, Real w) const {
    static boost::math::quadrature::tanh_sinh<Real> integrator(18);
    return integrator.integrate(f, Real(0), w, Real(1e-17));
  }

  Real a_, b_, log_norm_;
};

double relative(double got, Real expected) { return static_cast<double>(std::fabs((got - expected) / expected)); }

}  // namespace

TEST_CASE("beta_cvar and beta_upper_cvar match a long-double quadrature to 1e-9 over the grid", "[math]") {
  // Reference: q from Boost's ibeta_inv in long double (default policy, 64-bit mantissa), then
  // CVaR = E[X; X <= q] / lambda by tanh-sinh in long double. The quadrature's own tail mass must reproduce lambda
  // to 1e-12, which checks both q and the quadrature independently of the kernel under test.
  double worst_lower = 0.0, worst_upper = 0.0, worst_mass = 0.0;
  int points = 0;
  for (const double a : kBetaShapes) {
    for (const double b : kBetaShapes) {
      Reference reference(a, b);
      for (const double lambda : kLevels) {
        ++points;
        const Real l = lambda;
        Real y_lower = 0, y_upper = 0;
        const Real x_lower = boost::math::ibeta_inv(Real(a), Real(b), l, &y_lower);
        const Real x_upper = boost::math::ibetac_inv(Real(a), Real(b), l, &y_upper);
        const auto lower = reference.tail(x_lower, y_lower, true);
        const auto upper = reference.tail(x_upper, y_upper, false);
        const Real mean = Real(a) / (Real(a) + Real(b));
        const Real lower_ref = lambda == 1.0 ? mean : lower.first / l;
        const Real upper_ref = lambda == 1.0 ? mean : upper.first / l;
        if (lambda < 1.0) {
          worst_mass = std::max({worst_mass, static_cast<double>(std::fabs(lower.mass / l - 1)),
                                 static_cast<double>(std::fabs(upper.mass / l - 1))});
        }
        const double got_lower = dial::math::beta_cvar(a, b, lambda);
        const double got_upper = dial::math::beta_upper_cvar(a, b, lambda);
        const double e_lower = relative(got_lower, lower_ref), e_upper = relative(got_upper, upper_ref);
        INFO("a=" << a << " b=" << b << " lambda=" << lambda << " cvar=" << got_lower << " ref="
                  << static_cast<double>(lower_ref) << " upper=" << got_upper << " ref=" << static_cast<double>(upper_ref));
        CHECK(e_lower <= 1e-9);
        CHECK(e_upper <= 1e-9);
        // The gradient kernel returns the same value.
        CHECK(dial::math::beta_cvar_with_gradient(a, b, lambda).value == got_lower);
        CHECK(dial::math::beta_upper_cvar_with_gradient(a, b, lambda).value == got_upper);
        worst_lower = std::max(worst_lower, e_lower);
        worst_upper = std::max(worst_upper, e_upper);
      }
    }
  }
  WARN("CVaR vs long-double quadrature over " << points << " grid points: max relative error lower " << worst_lower
                                              << ", upper " << worst_upper << "; reference tail mass vs lambda "
                                              << worst_mass);
  CHECK(worst_mass <= 1e-12);
}

namespace {

struct Difference {
  double derivative = 0.0;
  bool well_conditioned = false;
};

/// d f / d theta from central differences of ln f in ln theta with relative steps delta, delta/2, delta/4,
/// Richardson-extrapolated twice. f is positive here; differencing ln f in ln theta keeps the quotient well scaled
/// where f varies like theta^k with large k (tiny quantiles). The quotient is ill-conditioned when the two
/// extrapolations disagree beyond 1e-7, or when rounding noise in f (16 ulp assumed) divided by the finest step
/// would exceed 1e-7 of the elasticity d ln f / d ln theta (i.e. |elasticity| < 1.4e-4).
template <class F>
Difference log_difference(F f, double theta) {
  constexpr double delta = 1e-3;
  const auto lf = [&](double s) { return std::log(f(theta * s)); };
  const auto central = [&](double d) { return (lf(1 + d) - lf(1 - d)) / (2 * d); };
  const double c1 = central(delta), c2 = central(delta / 2), c3 = central(delta / 4);
  const double r1 = (4 * c2 - c1) / 3, r2 = (4 * c3 - c2) / 3;
  const double elasticity = r2;
  Difference out;
  out.derivative = elasticity * f(theta) / theta;
  const double noise = 32 * 2.2e-16 / (delta / 2);
  out.well_conditioned = std::fabs(r1 - r2) <= 1e-7 * std::fabs(elasticity) && noise <= 1e-7 * std::fabs(elasticity);
  return out;
}

}  // namespace

TEST_CASE("CVaR gradients match central differences to 1e-6 over the grid", "[math]") {
  double worst = 0.0;
  int compared = 0, skipped = 0;
  for (const bool upper : {false, true}) {
    for (const double a : kBetaShapes) {
      for (const double b : kBetaShapes) {
        for (const double lambda : kLevels) {
          const auto g = upper ? dial::math::beta_upper_cvar_with_gradient(a, b, lambda)
                               : dial::math::beta_cvar_with_gradient(a, b, lambda);
          const auto cvar = [&](double aa, double bb) {
            return upper ? dial::math::beta_upper_cvar(aa, bb, lambda) : dial::math::beta_cvar(aa, bb, lambda);
          };
          const Difference fa = log_difference([&](double t) { return cvar(t, b); }, a);
          const Difference fb = log_difference([&](double t) { return cvar(a, t); }, b);
          for (const auto& [analytic, fd] : {std::pair{g.d_a, fa}, std::pair{g.d_b, fb}}) {
            if (!fd.well_conditioned) {
              ++skipped;
              // Only a CVaR close to 1 may be skipped: there it barely moves with a or b, so its difference
              // quotient resolves nothing. Upper tail: within 1e-3 of 1 (elasticity below 1.4e-4). Lower tail:
              // the one such grid point is a = 200, b = 0.05, lambda = 1e-4 (value 0.973, skipped since the side
              // selection by series cost); its gradient is checked against the quadrature of the integral form
              // in the next test case, which covers the same grid.
              INFO((upper ? "upper" : "lower") << " a=" << a << " b=" << b << " lambda=" << lambda
                                               << " skipped with value " << g.value);
              CHECK(1.0 - g.value < (upper ? 1e-3 : 3e-2));
              if (!upper) CHECK((a == 200.0 && b == 0.05 && lambda == 1e-4));
              continue;
            }
            ++compared;
            const double e = std::fabs(analytic - fd.derivative) / std::fabs(fd.derivative);
            INFO((upper ? "upper" : "lower") << " a=" << a << " b=" << b << " lambda=" << lambda << " analytic="
                                             << analytic << " fd=" << fd.derivative);
            CHECK(e <= 1e-6);
            worst = std::max(worst, e);
          }
        }
      }
    }
  }
  WARN("CVaR gradient vs central differences: " << compared << " compared, " << skipped
                                                << " skipped as ill-conditioned, max relative error " << worst);
  CHECK(compared >= 2900);  // of 2 * 2 * 810 (2950 at the time of writing; each skip is checked above)
}

TEST_CASE("CVaR gradients match a long-double quadrature of the integral form over the grid", "[math]") {
  // An independent route to the same derivative (DESIGN 4.1): (1/lambda) integral over the tail of
  // (t - q) df/dtheta, by tanh-sinh in long double, at the long-double quantile. Where the gradient is tiny
  // against the terms it is made of (|gradient| < 1e-9 (1 + |d mean|), e.g. the upper CVaR within 1e-10 of 1)
  // the comparison is absolute instead.
  double worst = 0.0;
  int relative_points = 0, absolute_points = 0;
  for (const double a : kBetaShapes) {
    for (const double b : kBetaShapes) {
      Reference reference(a, b);
      for (const double lambda : kLevels) {
        if (lambda == 1.0) continue;  // the mean: checked in closed form in test_beta.cpp
        const Real l = lambda;
        for (const bool upper : {false, true}) {
          Real y = 0;
          const Real x = upper ? boost::math::ibetac_inv(Real(a), Real(b), l, &y)
                               : boost::math::ibeta_inv(Real(a), Real(b), l, &y);
          const auto ref = reference.tail_gradient(x, y, !upper);
          const auto got = upper ? dial::math::beta_upper_cvar_with_gradient(a, b, lambda)
                                 : dial::math::beta_cvar_with_gradient(a, b, lambda);
          const Real scale = 1 + std::fabs(Real(b) / ((Real(a) + Real(b)) * (Real(a) + Real(b))));
          for (const auto& [analytic, expected] : {std::pair{got.d_a, ref.d_a / l}, std::pair{got.d_b, ref.d_b / l}}) {
            INFO((upper ? "upper" : "lower") << " a=" << a << " b=" << b << " lambda=" << lambda << " analytic="
                                             << analytic << " quadrature=" << static_cast<double>(expected));
            if (std::fabs(expected) >= 1e-9L * scale) {
              ++relative_points;
              const double e = relative(analytic, expected);
              CHECK(e <= 1e-8);
              worst = std::max(worst, e);
            } else {
              ++absolute_points;
              CHECK(std::fabs(analytic - expected) <= 1e-15L * scale);
            }
          }
        }
      }
    }
  }
  WARN("CVaR gradient vs long-double quadrature of the integral form: " << relative_points
       << " compared relatively, max relative error " << worst << "; " << absolute_points
       << " tiny gradients compared absolutely (<= 1e-15)");
  CHECK(relative_points >= 2500);  // of 9 * 9 * 9 * 2 * 2 (2558 at the time of writing)
}

TEST_CASE("small a: the lower CVaR and its gradient match 80-digit references (mpmath)", "[math]") {
  // A suspected 1/a cancellation in the gradient of the lower CVaR for a in 1e-4 .. 0.05 (tail_moments), checked
  // against an independent multiprecision reference: tests/math/beta_small_a_reference.py (mpmath, 80 digits;
  // value from mpmath's betainc at the 60-digit quantile, gradient by central differences of it, confirmed to
  // 1e-25 by the fixed-q derivative of a binomial series). Run `python3 tests/math/beta_small_a_reference.py`
  // to print these rows. d_a was accurate (<= 5e-12 relative over a grid of a in [1e-4, 0.2], b in [0.5, 1000],
  // lambda in [1e-3, 1 - 1e-6]); d_b lost about eps b ln(b) / a to psi(a + b) - psi(b) (2.3e-10 at a = 1e-4,
  // b = 50, 1.9e-8 at b = 1000), which past 20 bits lost (kDigammaCancellation) is now summed without
  // cancellation: 5e-12 there. Below that threshold the gradient is unchanged (2e-11 at a = 1e-3, b = 50).
  struct Point {
    double a, b, lambda, value, d_a, d_b;
  };
  const std::vector<Point> points = {
      {0.0001, 5, 0.999, 5.6246364803836637383e-10, 6.1899614233631303337e-5, -1.2448456350152656219e-10},
      {0.0001, 50, 0.999, 5.1237201560719459407e-11, 5.6387104834742455682e-6, -1.0350586038379318348e-12},
      {0.0001, 1000, 0.999999, 9.5972788413896793715e-8, 9.917972611670156572e-4, -9.5979245742624727259e-11},
      {0.0001, 0.5, 0.999999, 1.9896021529414737415e-4, 1.9992020724516513372, -3.9984022672824146174e-4},
      {0.001, 0.5, 0.5, 3.7232046344501667845e-304, 2.5844421735998104604e-298, -1.8342010222553644086e-303},
      {0.001, 50, 0.9, 1.9821377485088052021e-51, 2.108208215141383658e-46, -4.0041420728912222329e-53},
      {0.01, 5, 0.1, 1.2415747040820126363e-103, 2.8712116354602091416e-99, -2.7448654546689585344e-104},
      {0.01, 50, 0.95, 6.7138850479630792527e-7, 4.1196236905173661339e-4, -1.3561341120151813777e-8},
      {0.05, 50, 0.9, 7.080751831690527536e-5, 4.499667017276750083e-3, -1.4291254512128696603e-6},
      {0.05, 1, 0.001, 4.7619047619048006588e-62, 1.3248332050669029497e-58, -7.5591117715869652702e-62},
      {0.2, 0.5, 0.9, 2.0987642134880678481e-1, 1.106096185162002274, -4.2431278553414188281e-1},
  };
  double worst_value = 0.0, worst_d_a = 0.0, worst_d_b = 0.0;
  for (const Point& p : points) {
    const auto got = dial::math::beta_cvar_with_gradient(p.a, p.b, p.lambda);
    INFO("a=" << p.a << " b=" << p.b << " lambda=" << p.lambda << " value=" << got.value << " d_a=" << got.d_a
              << " d_b=" << got.d_b);
    CHECK(relative(got.value, p.value) <= 1e-12);
    CHECK(relative(got.d_a, p.d_a) <= 1e-11);
    CHECK(relative(got.d_b, p.d_b) <= 1e-10);
    // beta_upper_cvar(b, a, l) = 1 - beta_cvar(a, b, l): the mirrored kernel has the gradient with a, b swapped
    // and the sign flipped (so small b there). Its value near 1 carries only absolute accuracy.
    const auto mirrored = dial::math::beta_upper_cvar_with_gradient(p.b, p.a, p.lambda);
    CHECK(std::abs(mirrored.value - (1.0 - p.value)) <= 1e-15);
    CHECK(relative(-mirrored.d_b, p.d_a) <= 1e-11);
    CHECK(relative(-mirrored.d_a, p.d_b) <= 1e-10);
    worst_value = std::max(worst_value, relative(got.value, p.value));
    worst_d_a = std::max(worst_d_a, relative(got.d_a, p.d_a));
    worst_d_b = std::max(worst_d_b, relative(got.d_b, p.d_b));
  }
  WARN("small a vs mpmath: max relative error value " << worst_value << ", d_a " << worst_d_a << ", d_b "
                                                       << worst_d_b);
  // Where the quantile underflows (a = 1e-4, lambda <= 0.9: q < 1e-457) the CVaR, below q, and its gradient,
  // about q |ln lambda| / a, are zero in double precision: returned exactly so, not NaN.
  const auto underflow = dial::math::beta_cvar_with_gradient(1e-4, 1.0, 0.5);
  CHECK(underflow.value == 0.0);
  CHECK(underflow.d_a == 0.0);
  CHECK(underflow.d_b == 0.0);
}
