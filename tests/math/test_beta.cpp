// Tests of dial/math/beta.hpp and beta_sampling.hpp: Monte Carlo, closed forms, limits, KL, batched forms, errors.
// Reference: DESIGN.md 4.1 (CVaR, gradients, KL) and 5 (no allocation in hot paths, errors name the value).
#include <catch2/catch.hpp>

#include <boost/math/quadrature/tanh_sinh.hpp>
#include <boost/math/special_functions/erf.hpp>
#include <boost/math/special_functions/gamma.hpp>
#include <algorithm>
#include <cmath>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "dial/core/parallel.hpp"
#include "dial/core/random.hpp"
#include "dial/core/types.hpp"
#include "dial/math/beta.hpp"
#include "dial/math/beta_sampling.hpp"
#include "allocation_counter.hpp"

// Counts every operator new of this binary (allocation_counter.cpp).

namespace {

using dial::math::beta_cvar;
using dial::math::beta_upper_cvar;

/// Mean and standard error of a sample.
struct Estimate {
  double mean = 0.0;
  double standard_error = 0.0;
};

Estimate estimate(const std::vector<double>& values) {
  double sum = 0.0, sum_sq = 0.0;
  for (const double v : values) sum += v;
  const double n = static_cast<double>(values.size());
  const double mean = sum / n;
  for (const double v : values) sum_sq += (v - mean) * (v - mean);
  return {mean, std::sqrt(sum_sq / (n - 1) / n)};
}

}  // namespace

TEST_CASE("beta_cvar agrees with Monte Carlo (1e6 seeded samples) within 4 standard errors", "[math]") {
  // Independent of the kernel's algebra: X ~ Beta(a, b) drawn as a ratio of Gamma variates. With q = beta_var,
  // Z = X 1{X <= q} / lambda has mean CVaR exactly (no estimator bias), and 1{X <= q} has mean lambda.
  struct Point {
    double a, b, lambda;
  };
  const Point points[] = {{2.0, 5.0, 0.1}, {0.5, 0.5, 0.3}, {30.0, 3.0, 0.05}, {1.5, 40.0, 0.7}};
  constexpr std::size_t kSamples = 1'000'000;
  const dial::Generator root(20240611);
  std::uint64_t stream = 0;
  for (const auto& p : points) {
    dial::Generator g = root.split(stream++);
    const double q = dial::math::beta_var(p.a, p.b, p.lambda);
    double upper_q = 0.0;
    (void)dial::math::ibetac_inv(p.a, p.b, p.lambda, &upper_q);
    upper_q = 1.0 - upper_q;  // the x with P(X > x) = lambda
    std::vector<double> below(kSamples), inside(kSamples), above(kSamples);
    for (std::size_t i = 0; i < kSamples; ++i) {
      const double x = dial::math::sample_beta(g, p.a, p.b);
      inside[i] = x <= q ? 1.0 : 0.0;
      below[i] = x <= q ? x / p.lambda : 0.0;
      above[i] = x >= upper_q ? x / p.lambda : 0.0;
    }
    const Estimate level = estimate(inside), lower = estimate(below), upper = estimate(above);
    const double exact_lower = beta_cvar(p.a, p.b, p.lambda), exact_upper = beta_upper_cvar(p.a, p.b, p.lambda);
    INFO("a=" << p.a << " b=" << p.b << " lambda=" << p.lambda << " MC lower " << lower.mean << " +- "
              << lower.standard_error << " exact " << exact_lower << "; MC upper " << upper.mean << " +- "
              << upper.standard_error << " exact " << exact_upper);
    CHECK(std::fabs(level.mean - p.lambda) <= 4 * level.standard_error);
    CHECK(std::fabs(lower.mean - exact_lower) <= 4 * lower.standard_error);
    CHECK(std::fabs(upper.mean - exact_upper) <= 4 * upper.standard_error);
  }
}

TEST_CASE("beta_cvar_monte_carlo (the peers' estimator) converges to the closed form", "[math]") {
  // Empirical CVaR of n samples: asymptotic standard error sqrt(Var(Z) / n) with the influence function
  // Z = (X - q) 1{X <= q} / lambda + q; allow 4 of them plus the O(1/n) bias.
  constexpr std::size_t kSamples = 1'000'000;
  std::vector<double> workspace(kSamples);
  dial::Generator g(7);
  for (const auto& [a, b, lambda] : {std::tuple{2.0, 5.0, 0.1}, std::tuple{0.7, 3.0, 0.5}}) {
    const double q = dial::math::beta_var(a, b, lambda);
    const double mc = dial::math::beta_cvar_monte_carlo(a, b, lambda, g, workspace);
    std::vector<double> z(kSamples);
    for (std::size_t i = 0; i < kSamples; ++i) {
      const double x = dial::math::sample_beta(g, a, b);
      z[i] = (x <= q ? (x - q) / lambda : 0.0) + q;
    }
    const Estimate influence = estimate(z);
    CHECK(std::fabs(mc - beta_cvar(a, b, lambda)) <= 4 * influence.standard_error + 10.0 / kSamples);
  }
  // Same seed, same estimate (bit for bit); and the argument checks.
  std::vector<double> w1(1000), w2(1000);
  dial::Generator g1(99), g2(99);
  CHECK(dial::math::beta_cvar_monte_carlo(3.0, 2.0, 0.2, g1, w1) == dial::math::beta_cvar_monte_carlo(3.0, 2.0, 0.2, g2, w2));
  CHECK_THROWS_AS(dial::math::beta_cvar_monte_carlo(3.0, 2.0, 0.0, g1, w1), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::math::sample_beta(g1, -1.0, 2.0), dial::InvalidArgument);
}

TEST_CASE("beta_cvar: closed forms for Beta(1, 1), Beta(a, 1) and Beta(1, b)", "[math]") {
  for (const double lambda : {1e-4, 0.05, 0.5, 0.9}) {
    // Uniform: VaR = lambda, CVaR = lambda / 2, upper CVaR = 1 - lambda / 2.
    CHECK(dial::math::beta_var(1.0, 1.0, lambda) == Approx(lambda).epsilon(1e-15));
    CHECK(beta_cvar(1.0, 1.0, lambda) == Approx(lambda / 2).epsilon(1e-14));
    CHECK(beta_upper_cvar(1.0, 1.0, lambda) == Approx(1 - lambda / 2).epsilon(1e-14));
    for (const double a : {0.05, 0.6, 3.0, 80.0}) {
      // Beta(a, 1): F(x) = x^a, q = lambda^(1/a), CVaR = a q / (a + 1),
      // dCVaR/da = lambda^(1/a) [1/(a+1)^2 - ln(lambda) / (a (a+1))].
      const double q = std::pow(lambda, 1.0 / a);
      const auto g = dial::math::beta_cvar_with_gradient(a, 1.0, lambda);
      CHECK(g.value == Approx(a * q / (a + 1)).epsilon(1e-12));
      CHECK(g.d_a == Approx(q * (1.0 / ((a + 1) * (a + 1)) - std::log(lambda) / (a * (a + 1)))).epsilon(1e-10));
    }
    for (const double b : {0.3, 2.0, 9.0}) {
      // Beta(1, b): (1 - q)^b = 1 - lambda, CVaR = [-q (1 - lambda) + (1 - (1 - lambda)^((b+1)/b)) / (b + 1)] / lambda.
      // The two terms cancel to O(lambda): the closed form itself carries about 1e-16 / lambda relative error.
      const double log_tail = std::log1p(-lambda);
      const double q = -std::expm1(log_tail / b);
      const double expected = (-q * (1 - lambda) - std::expm1(log_tail * (b + 1) / b) / (b + 1)) / lambda;
      CHECK(beta_cvar(1.0, b, lambda) == Approx(expected).epsilon(1e-12 + 1e-15 / lambda));
    }
  }
}

TEST_CASE("beta_cvar: lambda = 1 gives the mean, the CVaR is monotone in lambda and bounded by VaR and mean", "[math]") {
  for (const auto& [a, b] : {std::pair{0.05, 0.05}, std::pair{0.3, 7.0}, std::pair{2.0, 2.0}, std::pair{200.0, 0.4},
                             std::pair{150.0, 180.0}}) {
    const double mean = a / (a + b);
    CHECK(beta_cvar(a, b, 1.0) == mean);
    CHECK(beta_upper_cvar(a, b, 1.0) == mean);
    const auto g = dial::math::beta_cvar_with_gradient(a, b, 1.0);
    CHECK(g.d_a == Approx(b / ((a + b) * (a + b))));
    CHECK(g.d_b == Approx(-a / ((a + b) * (a + b))));
    double previous_lower = 0.0, previous_upper = 2.0;
    for (int i = 1; i <= 200; ++i) {
      const double lambda = i / 200.0;
      const double lower = beta_cvar(a, b, lambda), upper = beta_upper_cvar(a, b, lambda);
      INFO("a=" << a << " b=" << b << " lambda=" << lambda);
      CHECK(lower > previous_lower);
      // Non-strict above: for a = b = 0.05 the top 10% lies within 1e-15 of 1 and the upper CVaR rounds to 1.
      CHECK(upper <= previous_upper);
      CHECK(lower <= dial::math::beta_var(a, b, lambda));
      CHECK(lower <= mean * (1 + 1e-15));
      CHECK(upper >= mean * (1 - 1e-15));
      CHECK(upper <= 1.0);
      previous_lower = lower;
      previous_upper = upper;
    }
  }
}

TEST_CASE("beta_cvar: limits for very small and very large a, b", "[math]") {
  // a -> 0 (mass at 0): the lower CVaR vanishes; b -> 0 (mass at 1): it tends to 1; a -> infinity: to 1.
  const double tiny = beta_cvar(1e-3, 1.0, 0.5);  // = a/(a+1) 0.5^1000, about 9e-305
  CHECK(tiny == Approx(1e-3 / 1.001 * std::pow(0.5, 1000.0)).epsilon(1e-9));
  CHECK(beta_cvar(2.0, 1e-4, 0.5) > 1 - 1e-3);
  CHECK(beta_cvar(1e6, 2.0, 0.3) > 1 - 1e-5);
  // a = b = 1e-3: half the mass near 0, half near 1. Below lambda = 1/2 the quantile is ~1e-222 and the CVaR
  // tiny but positive; at lambda = 0.7 the tail holds the lower half and 0.2 near 1, so CVaR ~ 0.2 / 0.7.
  const auto small = dial::math::beta_cvar_with_gradient(1e-3, 1e-3, 0.3);
  CHECK(small.value > 0.0);
  CHECK(small.value < 1e-200);
  CHECK(std::isfinite(small.d_a));
  CHECK(beta_cvar(1e-3, 1e-3, 0.7) == Approx(0.2 / 0.7).epsilon(2e-3));
  // Large concentration k with mean m: the normal limit CVaR ~ m - sigma phi(z_lambda) / lambda (error ~ skew sigma).
  for (const double k : {1e4, 1e5}) {
    const double m = 0.3, a = m * k, b = (1 - m) * k, sigma = std::sqrt(m * (1 - m) / (k + 1));
    for (const double lambda : {0.05, 0.5}) {
      const double z = -std::sqrt(2.0) * boost::math::erfc_inv(2 * lambda);
      const double normal = m - sigma * std::exp(-z * z / 2) / std::sqrt(2 * M_PI) / lambda;
      CHECK(std::fabs(beta_cvar(a, b, lambda) - normal) <= 0.05 * sigma);
      const auto g = dial::math::beta_cvar_with_gradient(a, b, lambda);
      CHECK(std::isfinite(g.d_a));
      CHECK(g.d_a > 0.0);
      CHECK(g.d_b < 0.0);
    }
  }
}

TEST_CASE("beta_upper_cvar: where the lower quantile underflows to 0, the gradient is the tail mean's", "[math]") {
  // With a = 1e-4 the quantile at 1 - lambda underflows, so the upper tail holds (to double precision) all the
  // mass and the upper CVaR is mean / lambda = a / (a + b) / lambda, whose gradient is (b, -a) / (a + b)^2 /
  // lambda. Central differences check the branch that computes it (a lost 1 / lambda there went untested).
  for (const auto& [a, b, lambda] : {std::tuple{1e-4, 1.0, 0.95}, std::tuple{1e-4, 3.0, 0.5},
                                     std::tuple{2e-4, 0.5, 0.2}}) {
    CAPTURE(a, b, lambda);
    REQUIRE(dial::math::beta_var(a, b, 1.0 - lambda) == 0.0);
    const auto g = dial::math::beta_upper_cvar_with_gradient(a, b, lambda);
    const double s = a + b;
    CHECK(g.value == Approx(a / s / lambda).epsilon(1e-12));
    CHECK(g.d_a == Approx(b / (s * s) / lambda).epsilon(1e-12));
    CHECK(g.d_b == Approx(-a / (s * s) / lambda).epsilon(1e-12));
    const double ha = 1e-4 * a, hb = 1e-6 * b;
    const double fd_a = (beta_upper_cvar(a + ha, b, lambda) - beta_upper_cvar(a - ha, b, lambda)) / (2 * ha);
    const double fd_b = (beta_upper_cvar(a, b + hb, lambda) - beta_upper_cvar(a, b - hb, lambda)) / (2 * hb);
    CHECK(g.d_a == Approx(fd_a).epsilon(1e-6));
    CHECK(g.d_b == Approx(fd_b).epsilon(1e-6));
  }
}

namespace {

/// KL(Beta(a, b) || Beta(a0, b0)) by long-double tanh-sinh, split at 1/2, each half in the variable measured
/// from its endpoint (where x^(a-1) or (1-x)^(b-1) may be singular).
long double kl_quadrature(double a, double b, double a0, double b0) {
  using Real = long double;
  static boost::math::quadrature::tanh_sinh<Real> integrator(18);
  const Real la = a, lb = b, la0 = a0, lb0 = b0;
  const Real log_norm = boost::math::lgamma(la) + boost::math::lgamma(lb) - boost::math::lgamma(la + lb);
  const Real log_norm0 = boost::math::lgamma(la0) + boost::math::lgamma(lb0) - boost::math::lgamma(la0 + lb0);
  const auto integrand = [&](Real t, Real one_minus_t) {
    const Real lt = std::log(t), l1t = std::log(one_minus_t);
    const Real log_f = (la - 1) * lt + (lb - 1) * l1t - log_norm;
    return std::exp(log_f) * ((la - la0) * lt + (lb - lb0) * l1t - log_norm + log_norm0);
  };
  const Real left = integrator.integrate([&](Real t) { return integrand(t, 1 - t); }, Real(0), Real(0.5), Real(1e-17));
  const Real right = integrator.integrate([&](Real s) { return integrand(1 - s, s); }, Real(0), Real(0.5), Real(1e-17));
  return left + right;
}

}  // namespace

TEST_CASE("beta_kl: zero at equal parameters, matches quadrature, gradient matches central differences", "[math]") {
  for (const auto& [a, b] : {std::pair{0.3, 4.0}, std::pair{5.0, 5.0}, std::pair{0.9, 0.1}}) {
    CHECK(dial::math::beta_kl(a, b, a, b) == 0.0);
    const auto g = dial::math::beta_kl_with_gradient(a, b, a, b);
    CHECK(g.value == 0.0);
    CHECK(g.d_a == 0.0);
    CHECK(g.d_b == 0.0);
  }
  const std::vector<double> shapes = {0.1, 0.9, 3.0, 40.0};
  double worst_value = 0.0, worst_gradient = 0.0;
  for (const double a : shapes) {
    for (const double b : shapes) {
      for (const auto& prior : {std::pair{0.9, 0.1}, std::pair{2.0, 7.0}}) {
        const double a0 = prior.first, b0 = prior.second;  // not a structured binding: f captures them (clang < 16)
        if (a == a0 && b == b0) continue;
        const auto g = dial::math::beta_kl_with_gradient(a, b, a0, b0);
        const long double reference = kl_quadrature(a, b, a0, b0);
        INFO("a=" << a << " b=" << b << " a0=" << a0 << " b0=" << b0 << " kl=" << g.value
                  << " quadrature=" << static_cast<double>(reference));
        CHECK(g.value > 0.0);
        const double e = static_cast<double>(std::fabs((g.value - reference) / reference));
        CHECK(e <= 1e-10);
        worst_value = std::max(worst_value, e);
        // Central differences with a relative step, Richardson-extrapolated.
        for (int which = 0; which < 2; ++which) {
          const double theta = which == 0 ? a : b, h = 1e-4 * theta;
          const auto f = [&](double t) {
            return which == 0 ? dial::math::beta_kl(t, b, a0, b0) : dial::math::beta_kl(a, t, a0, b0);
          };
          const double d1 = (f(theta + h) - f(theta - h)) / (2 * h), d2 = (f(theta + h / 2) - f(theta - h / 2)) / h;
          const double fd = (4 * d2 - d1) / 3;
          const double analytic = which == 0 ? g.d_a : g.d_b;
          const double eg = std::fabs(analytic - fd) / std::fabs(fd);
          CHECK(eg <= 1e-6);
          worst_gradient = std::max(worst_gradient, eg);
        }
      }
    }
  }
  WARN("beta_kl vs long-double quadrature: max relative error " << worst_value << "; gradient vs central differences "
                                                                << worst_gradient);
}

TEST_CASE("batched kernels equal the scalar ones, accept strided columns and allocate nothing", "[math]") {
  constexpr dial::Index n = 300;
  dial::Generator g(5);
  // Rows of (a, b) as a network would output them: a row-major n x 2 matrix.
  dial::Matrix ab(n, 2);
  Eigen::ArrayXd lambda(n);
  for (dial::Index i = 0; i < n; ++i) {
    ab(i, 0) = std::exp(g.uniform(std::log(0.05), std::log(200.0)));
    ab(i, 1) = std::exp(g.uniform(std::log(0.05), std::log(200.0)));
    lambda[i] = i % 10 == 0 ? 1.0 : g.uniform(1e-4, 1.0);
  }
  const Eigen::ArrayXd a = ab.col(0).array(), b = ab.col(1).array();
  // Views of the strided columns alias the matrix: no copy is made when binding them.
  const dial::math::ArrayCRef a_view(ab.col(0).array());
  CHECK(a_view.data() == ab.data());
  CHECK(a_view.innerStride() == 2);

  Eigen::ArrayXd value(n), d_a(n), d_b(n), var(n), upper(n), upper_a(n), upper_b(n), kl(n), kl_a(n), kl_b(n);
  dial::Matrix out(n, 3);  // outputs written into strided columns
  Eigen::ArrayXd scalar_level(n), scalar_a(n), scalar_b(n);
  // operator new is counted (tests/support/allocation_counter.hpp), malloc too in Release; Eigen's malloc-based temporaries are forbidden as well
  // (EIGEN_RUNTIME_NO_MALLOC; an eigen_assert, so enforced in the Debug/sanitizer build).
  Eigen::internal::set_is_malloc_allowed(false);
  const long before = dial_test::allocations();
  dial::math::beta_var(a, b, lambda, var);
  dial::math::beta_cvar_with_gradient(a, b, lambda, value, d_a, d_b);
  dial::math::beta_cvar_with_gradient(ab.col(0).array(), ab.col(1).array(), 0.25, out.col(0).array(),
                                      out.col(1).array(), out.col(2).array());
  dial::math::beta_upper_cvar_with_gradient(a, b, lambda, upper, upper_a, upper_b);
  dial::math::beta_kl_with_gradient(a, b, 0.9, 0.1, kl, kl_a, kl_b);
  dial::math::beta_cvar(a, b, 0.25, scalar_level);
  const long after = dial_test::allocations();
  Eigen::internal::set_is_malloc_allowed(true);
  CHECK(after == before);

  for (dial::Index i = 0; i < n; ++i) {
    const auto lower = dial::math::beta_cvar_with_gradient(a[i], b[i], lambda[i]);
    CHECK(value[i] == lower.value);
    CHECK(d_a[i] == lower.d_a);
    CHECK(d_b[i] == lower.d_b);
    CHECK(var[i] == dial::math::beta_var(a[i], b[i], lambda[i]));
    const auto at_quarter = dial::math::beta_cvar_with_gradient(a[i], b[i], 0.25);
    CHECK(out(i, 0) == at_quarter.value);
    CHECK(out(i, 1) == at_quarter.d_a);
    CHECK(out(i, 2) == at_quarter.d_b);
    CHECK(scalar_level[i] == at_quarter.value);
    const auto up = dial::math::beta_upper_cvar_with_gradient(a[i], b[i], lambda[i]);
    CHECK(upper[i] == up.value);
    CHECK(upper_a[i] == up.d_a);
    CHECK(upper_b[i] == up.d_b);
    const auto k = dial::math::beta_kl_with_gradient(a[i], b[i], 0.9, 0.1);
    CHECK(kl[i] == k.value);
    CHECK(kl_a[i] == k.d_a);
    CHECK(kl_b[i] == k.d_b);
  }
  // The remaining batched overloads agree too (the one-level VaR, the per-row upper CVaR, the one-level upper CVaR
  // with its gradient and the KL value went unchecked: a swapped prior or the upper quantile in beta_var passed).
  dial::math::beta_cvar(a, b, lambda, scalar_a);
  dial::math::beta_upper_cvar(a, b, 0.25, scalar_b);
  Eigen::ArrayXd var_quarter(n), upper_rows(n), up_q(n), up_q_a(n), up_q_b(n), kl_value(n);
  dial::math::beta_var(a, b, 0.25, var_quarter);
  dial::math::beta_upper_cvar(a, b, lambda, upper_rows);
  dial::math::beta_upper_cvar_with_gradient(a, b, 0.25, up_q, up_q_a, up_q_b);
  dial::math::beta_kl(a, b, 0.9, 0.1, kl_value);
  for (dial::Index i = 0; i < n; ++i) {
    CHECK(scalar_a[i] == value[i]);
    CHECK(scalar_b[i] == beta_upper_cvar(a[i], b[i], 0.25));
    CHECK(var_quarter[i] == dial::math::beta_var(a[i], b[i], 0.25));
    CHECK(upper_rows[i] == upper[i]);
    const auto up = dial::math::beta_upper_cvar_with_gradient(a[i], b[i], 0.25);
    CHECK(up_q[i] == up.value);
    CHECK(up_q_a[i] == up.d_a);
    CHECK(up_q_b[i] == up.d_b);
    CHECK(kl_value[i] == kl[i]);
  }
}

TEST_CASE("batched kernels with set_threads(2, 3): the same bits, the lowest bad row's error, no allocation",
          "[math]") {
  // A batch of more than kParallelRows rows is split into chunks over the pool; each row is the same scalar
  // computation on any thread, and the error reported is that of the lowest bad row, as on one thread.
  constexpr dial::Index n = 9 * dial::math::kParallelRows + 17;
  dial::Generator g(11);
  Eigen::ArrayXd a(n), b(n), lambda(n);
  for (dial::Index i = 0; i < n; ++i) {
    a[i] = std::exp(g.uniform(std::log(0.05), std::log(200.0)));
    b[i] = std::exp(g.uniform(std::log(0.05), std::log(200.0)));
    lambda[i] = g.uniform(1e-4, 1.0);
  }
  struct Result {
    Eigen::ArrayXd var, value, d_a, d_b, one_level, upper, upper_a, upper_b, kl, kl_a, kl_b;
  };
  auto compute = [&](int threads) {
    dial::set_threads(threads);
    CHECK(dial::threads() == threads);
    Result r;
    for (auto* v : {&r.var, &r.value, &r.d_a, &r.d_b, &r.one_level, &r.upper, &r.upper_a, &r.upper_b, &r.kl, &r.kl_a,
                    &r.kl_b}) {
      v->resize(n);
    }
    Eigen::internal::set_is_malloc_allowed(false);
    const long before = dial_test::allocations();
    dial::math::beta_var(a, b, lambda, r.var);
    dial::math::beta_cvar_with_gradient(a, b, lambda, r.value, r.d_a, r.d_b);
    dial::math::beta_cvar(a, b, 0.25, r.one_level);
    dial::math::beta_upper_cvar_with_gradient(a, b, lambda, r.upper, r.upper_a, r.upper_b);
    dial::math::beta_kl_with_gradient(a, b, 0.9, 0.1, r.kl, r.kl_a, r.kl_b);
    const long after = dial_test::allocations();
    Eigen::internal::set_is_malloc_allowed(true);
    CHECK(after == before);
    return r;
  };
  const Result one = compute(1), two = compute(2), three = compute(3);
  for (const Result* r : {&two, &three}) {
    CHECK((r->var == one.var).all());
    CHECK((r->value == one.value).all());
    CHECK((r->d_a == one.d_a).all());
    CHECK((r->d_b == one.d_b).all());
    CHECK((r->one_level == one.one_level).all());
    CHECK((r->upper == one.upper).all());
    CHECK((r->upper_a == one.upper_a).all());
    CHECK((r->upper_b == one.upper_b).all());
    CHECK((r->kl == one.kl).all());
    CHECK((r->kl_a == one.kl_a).all());
    CHECK((r->kl_b == one.kl_b).all());
  }
  // And the values are the scalar kernel's, on a sample of rows of every chunk.
  for (dial::Index i = 0; i < n; i += 97) CHECK(two.value[i] == beta_cvar(a[i], b[i], lambda[i]));

  // Bad rows in the eighth chunk and, lower, in the third: every thread count names the third chunk's row,
  // and the rows of the first two chunks, before it, are written.
  const dial::Index low = 2 * dial::math::kParallelRows + 5, high = 7 * dial::math::kParallelRows + 1;
  a[high] = -1.0;
  lambda[low] = 0.0;
  const std::string expected = "lambda[" + std::to_string(low) + "]";
  for (int threads : {1, 2, 3}) {
    dial::set_threads(threads);
    Eigen::ArrayXd value = Eigen::ArrayXd::Constant(n, -1.0), d_a(n), d_b(n);
    CHECK_THROWS_WITH(dial::math::beta_cvar_with_gradient(a, b, lambda, value, d_a, d_b),
                      Catch::Contains(expected));
    CHECK((value.head(2 * dial::math::kParallelRows) == one.value.head(2 * dial::math::kParallelRows)).all());
    CHECK_THROWS_WITH(dial::math::beta_cvar(a, b, 0.5, value),
                      Catch::Contains("a[" + std::to_string(high) + "] must be positive"));
  }
  dial::set_threads(1);
}

TEST_CASE("invalid input raises dial::Error naming the value", "[math]") {
  using Catch::Contains;
  const double nan = std::nan(""), inf = INFINITY;
  CHECK_THROWS_AS(beta_cvar(0.0, 1.0, 0.5), dial::InvalidArgument);
  CHECK_THROWS_WITH(beta_cvar(-2.0, 1.0, 0.5), Contains("beta_cvar: a must be positive and finite, got -2"));
  CHECK_THROWS_WITH(beta_cvar(1.0, nan, 0.5), Contains("b must be positive") && Contains("nan"));
  CHECK_THROWS_WITH(beta_cvar(inf, 1.0, 0.5), Contains("a must be positive") && Contains("inf"));
  CHECK_THROWS_WITH(beta_cvar(1.0, 1.0, 0.0), Contains("lambda must lie in (0, 1], got 0"));
  CHECK_THROWS_WITH(beta_cvar(1.0, 1.0, 1.5), Contains("got 1.5"));
  CHECK_THROWS_WITH(beta_cvar(1.0, 1.0, nan), Contains("lambda") && Contains("nan"));
  CHECK_THROWS_AS(dial::math::beta_var(1.0, 1.0, -0.1), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::math::beta_cvar_with_gradient(1.0, -1.0, 0.3), dial::InvalidArgument);
  CHECK_THROWS_AS(beta_upper_cvar(1.0, 1.0, 2.0), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::math::beta_upper_cvar_with_gradient(nan, 1.0, 0.3), dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::math::beta_kl(1.0, 1.0, 0.0, 1.0), Contains("a0 must be positive") && Contains("got 0"));
  CHECK_THROWS_WITH(dial::math::beta_kl_with_gradient(1.0, 1.0, 1.0, -inf), Contains("b0") && Contains("-inf"));

  Eigen::ArrayXd a(3), b(3), lambda(3), out(3), d_a(3), d_b(3), short_out(2);
  a << 1.0, 2.0, -3.0;
  b << 1.0, 1.0, 1.0;
  lambda << 0.5, 0.5, 0.5;
  CHECK_THROWS_WITH(dial::math::beta_cvar(a, b, lambda, out), Contains("a[2] must be positive") && Contains("-3"));
  a[2] = 3.0;
  lambda[1] = 0.0;
  CHECK_THROWS_WITH(dial::math::beta_cvar_with_gradient(a, b, lambda, out, d_a, d_b), Contains("lambda[1]"));
  CHECK_THROWS_WITH(dial::math::beta_cvar(a, b, 1.25, out), Contains("lambda must lie in (0, 1], got 1.25"));
  CHECK_THROWS_AS(dial::math::beta_cvar(a, b, 0.5, short_out), dial::DimensionError);
  CHECK_THROWS_AS(dial::math::beta_cvar(a, b.head(2), 0.5, out), dial::DimensionError);
  CHECK_THROWS_AS(dial::math::beta_cvar_with_gradient(a, b, 0.5, out, d_a, short_out), dial::DimensionError);
  CHECK_THROWS_AS(dial::math::beta_kl(a, b, 1.0, 1.0, short_out), dial::DimensionError);
  CHECK_THROWS_AS(dial::math::beta_var(a, b, lambda.head(2), out), dial::DimensionError);
}

TEST_CASE("the docs/math.md example", "[math]") {
  // Kept identical to the example in docs/math.md.
  // One Beta feasibility per row, as the constraint network outputs it: a row-major N x 2 matrix (alpha1, alpha2).
  dial::Matrix alpha(3, 2);
  alpha << 2.0, 5.0,
           0.5, 0.5,
           30.0, 3.0;
  const double lambda = 0.3;  // one risk level for the whole batch
  Eigen::ArrayXd gamma(3), d_alpha1(3), d_alpha2(3);
  dial::math::beta_cvar_with_gradient(alpha.col(0).array(), alpha.col(1).array(), lambda,
                                      gamma, d_alpha1, d_alpha2);  // strided columns: no copy, no allocation
  // gamma[i] = CVaR_0.3 of Beta(alpha(i, 0), alpha(i, 1)); d_alpha1[i], d_alpha2[i] its partial derivatives.

  const dial::math::ValueGradient one = dial::math::beta_cvar_with_gradient(2.0, 5.0, 0.3);  // value, d_a, d_b
  const double var = dial::math::beta_var(2.0, 5.0, 0.3);      // the 0.3-quantile
  const double kl = dial::math::beta_kl(2.0, 5.0, 0.9, 0.1);   // KL(Beta(2, 5) || Beta(0.9, 0.1))

  CHECK(gamma[0] == one.value);
  CHECK(d_alpha1[0] == one.d_a);
  CHECK(d_alpha2[0] == one.d_b);
  CHECK(one.value < var);
  CHECK(one.d_a > 0.0);
  CHECK(one.d_b < 0.0);
  CHECK(kl > 0.0);
}

TEST_CASE("beta_cvar: thin tails of concentrated Betas at tiny lambda match the closed forms, no cancellation",
          "[math]") {
  // Beta(a, 1) lower CVaR = a/(a+1) lambda^(1/a), d/da = lambda^(1/a) [1/(a+1)^2 - ln(lambda) / (a (a+1))];
  // by symmetry the upper CVaR of Beta(1, b) is 1 - b/(b+1) lambda^(1/b) = -expm1(L/b) + exp(L/b)/(b+1).
  // Here the mirror series is the cheaper one and the requested tail followed from the mean by a subtraction
  // that cancelled (beta_cvar(1e4, 1, 1e-20) gave 0, beta_upper_cvar(1, 1e4, 1e-20) gave 0).
  // (a = 1e6 costs about 1e6 series terms per call: checked once below, without the differences.)
  for (const double a : {3e3, 1e4}) {
    for (const double lambda : {1e-8, 1e-12, 1e-20}) {
      INFO("a = " << a << ", lambda = " << lambda);
      const double log_lambda = std::log(lambda);
      const double q = std::exp(log_lambda / a);
      const auto g = dial::math::beta_cvar_with_gradient(a, 1.0, lambda);
      CHECK(g.value == Approx(a * q / (a + 1)).epsilon(1e-13));
      CHECK(beta_cvar(a, 1.0, lambda) == g.value);
      CHECK(g.d_a == Approx(q * (1.0 / ((a + 1) * (a + 1)) - log_lambda / (a * (a + 1)))).epsilon(1e-9));
      const auto u = dial::math::beta_upper_cvar_with_gradient(1.0, a, lambda);
      CHECK(u.value == Approx(-std::expm1(log_lambda / a) + q / (a + 1)).epsilon(1e-11));
      CHECK(beta_upper_cvar(1.0, a, lambda) == u.value);
      CHECK(u.d_b == Approx(-g.d_a).epsilon(1e-9));
      // Central differences of both partial derivatives (relative steps 1e-5 in the large shape, 1e-4 in the other).
      for (const bool upper : {false, true}) {
        const double big = a, h_big = a * 1e-5, h_one = 1e-4;
        const auto f = [&](double p, double r) {
          return upper ? beta_upper_cvar(r, p, lambda) : beta_cvar(p, r, lambda);
        };
        const double d_big = (f(big + h_big, 1.0) - f(big - h_big, 1.0)) / (2 * h_big);
        const double d_one = (f(big, 1.0 + h_one) - f(big, 1.0 - h_one)) / (2 * h_one);
        const auto r = upper ? u : g;
        CHECK((upper ? r.d_b : r.d_a) == Approx(d_big).epsilon(1e-5));
        CHECK((upper ? r.d_a : r.d_b) == Approx(d_one).epsilon(1e-5));
      }
    }
  }
  {
    const double a = 1e6, lambda = 1e-10, q = std::exp(std::log(lambda) / a);
    const auto g = dial::math::beta_cvar_with_gradient(a, 1.0, lambda);
    CHECK(g.value == Approx(a * q / (a + 1)).epsilon(1e-13));
    CHECK(g.d_a == Approx(q * (1.0 / ((a + 1) * (a + 1)) - std::log(lambda) / (a * (a + 1)))).epsilon(1e-9));
  }
  // Further cases of the audit: in range and on the right side of the quantile, never 0, negative or > 1.
  for (const auto& [a, b, lambda] : {std::tuple{0.05, 1e5, 1e-20}, std::tuple{1e-6, 1e8, 1e-300},
                                     std::tuple{4.0, 1e4, 1e-12}, std::tuple{100.0, 1e4, 1e-10}}) {
    INFO("a = " << a << ", b = " << b << ", lambda = " << lambda);
    double complement = 0.0;
    const double q = dial::math::detail::upper_quantile(a, b, lambda, complement);
    const double v = beta_upper_cvar(a, b, lambda);
    CHECK(v >= q);
    CHECK(v <= 1.0);
    CHECK(beta_cvar(b, a, lambda) == Approx(1.0 - v).epsilon(1e-12));
  }
  // Where the direct sum needs more than the series' 1e7 terms: a NumericalError naming the call (it was
  // 1.000000082 > 1 before), never a value out of range.
  try {
    const double v = beta_cvar(1e8, 1.0, 1e-10);
    CHECK(v == Approx(1e8 / (1e8 + 1) * std::exp(std::log(1e-10) / 1e8)).epsilon(1e-12));
  } catch (const dial::NumericalError& e) {
    CHECK_THAT(e.what(), Catch::Contains("beta_cvar(a=100000000, b=1, lambda=1e-10)"));
  }
}

TEST_CASE("beta kernels: shapes whose sum overflows are refused, huge ones raise NumericalError", "[math]") {
  using Catch::Contains;
  // a = b = 1e308 aborted inside Boost (an assertion in ibeta_fraction2) in assert builds.
  CHECK_THROWS_WITH(beta_cvar(1e308, 1e308, 0.3), Contains("beta_cvar: a + b must be finite") && Contains("1e+308"));
  CHECK_THROWS_AS(dial::math::beta_var(1e308, 1e308, 0.3), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::math::beta_upper_cvar_with_gradient(1.5e308, 1e308, 0.3), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::math::beta_kl(1e308, 1e308, 1.0, 1.0), dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::math::beta_kl(1.0, 1.0, 1e308, 1e308), Contains("a0 + b0 must be finite"));
  Eigen::ArrayXd a(2), b(2), out(2);
  a << 1.0, 1e308;
  b << 1.0, 1e308;
  CHECK_THROWS_WITH(dial::math::beta_cvar(a, b, 0.3, out), Contains("a[1] + b[1] must be finite"));
  // Boost's quantile is NaN (no error) for a = b = 1e200: refused instead of returned.
  CHECK_THROWS_AS(dial::math::beta_var(1e200, 1e200, 0.3), dial::NumericalError);
  CHECK_THROWS_AS(beta_cvar(1e200, 1e200, 0.3), dial::NumericalError);
}

TEST_CASE("sample_beta terminates for shapes whose Gamma draws always underflow", "[math]") {
  // Beta(1e-20, 1e-20) puts half its mass next to 0 and half next to 1; both Gamma draws underflow to 0, so the
  // retry loop never ended before.
  dial::Generator g(5);
  int low = 0;
  for (int i = 0; i < 400; ++i) {
    const double x = dial::math::sample_beta(g, 1e-20, 1e-20);
    REQUIRE(x >= 0.0);
    REQUIRE(x <= 1.0);
    low += x < 0.5;
  }
  CHECK(low > 140);
  CHECK(low < 260);
  // Asymmetric shapes, also drawn in logarithms: as a, b -> 0, Beta(a, b) puts mass b / (a + b) = 3/4 next to 0
  // (P(ln G_b > ln G_a) = P(E_a / a > E_b / b) = b / (a + b)). Expected 300 +- 8.7 of 400; swapped shapes give 100.
  low = 0;
  for (int i = 0; i < 400; ++i) low += dial::math::sample_beta(g, 1e-20, 3e-20) < 0.5;
  CHECK(low > 255);
  CHECK(low < 345);
  // Beta(1e-20, 1): almost all mass at 0.
  for (int i = 0; i < 20; ++i) CHECK(dial::math::sample_beta(g, 1e-20, 1.0) < 1e-300);
  std::vector<double> workspace(50);
  const double mc = dial::math::beta_cvar_monte_carlo(1e-20, 1e-20, 0.5, g, workspace);
  CHECK(mc >= 0.0);
  CHECK(mc <= 1.0);
  CHECK_THROWS_WITH(dial::math::beta_cvar_monte_carlo(-1.0, 2.0, 0.5, g, workspace),
                    Catch::Contains("beta_cvar_monte_carlo: a must be positive and finite, got -1"));
}

TEST_CASE("beta_cvar_monte_carlo averages the ceil(lambda n) smallest draws, and lambda = 1 is the sample mean",
          "[math]") {
  // The estimator draws its n samples with sample_beta's stream: the same seed replays them here, so the
  // expected value is computed by hand from a full sort. n = 10, lambda = 0.25: k = ceil(2.5) = 3 (not 2).
  constexpr std::size_t n = 10;
  const double a = 2.0, b = 3.0;
  for (const auto& [lambda, k] : {std::pair{0.25, std::size_t{3}}, std::pair{0.05, std::size_t{1}},
                                  std::pair{0.61, std::size_t{7}}, std::pair{1.0, n}}) {
    INFO("lambda = " << lambda << ", k = " << k);
    dial::Generator replay(314), used(314);
    std::vector<double> draws(n);
    for (double& x : draws) x = dial::math::sample_beta(replay, a, b);
    std::sort(draws.begin(), draws.end());
    double sum = 0.0;
    for (std::size_t i = 0; i < k; ++i) sum += draws[i];
    std::vector<double> workspace(n);
    CHECK(dial::math::beta_cvar_monte_carlo(a, b, lambda, used, workspace) == Approx(sum / k).epsilon(1e-14));
  }
}

TEST_CASE("beta kernels: the documented checks hold where no later step would catch the value", "[math]") {
  using Catch::Contains;
  const double nan = std::nan("");
  // lambda = NaN is refused by the level check itself (not by whatever Boost does with a NaN probability).
  CHECK_THROWS_AS(beta_cvar(1.0, 1.0, nan), dial::InvalidArgument);
  CHECK_THROWS_WITH(beta_cvar(1.0, 1.0, nan), Contains("beta_cvar: lambda must lie in (0, 1], got nan"));
  CHECK_THROWS_WITH(beta_upper_cvar(2.0, 3.0, nan), Contains("beta_upper_cvar: lambda must lie in (0, 1], got nan"));
  // ... also for an empty batch, where no row would reach a kernel.
  Eigen::ArrayXd none(0), none_out(0);
  CHECK_THROWS_WITH(dial::math::beta_cvar(none, none, nan, none_out), Contains("lambda must lie in (0, 1]"));
  CHECK_THROWS_AS(dial::math::beta_upper_cvar(none, none, 0.0, none_out), dial::InvalidArgument);

  Eigen::ArrayXd a(3), b(3), out(3), d_a(3), d_b(3), short_out(2);
  a << 1.0, 2.0, 3.0;
  b << 1.0, 1.0, 1.0;
  // Every output of the gradient kernels is checked, d_a as well as d_b.
  CHECK_THROWS_AS(dial::math::beta_cvar_with_gradient(a, b, 0.5, out, short_out, d_b), dial::DimensionError);
  CHECK_THROWS_AS(dial::math::beta_upper_cvar_with_gradient(a, b, 0.5, out, short_out, d_b), dial::DimensionError);
  CHECK_THROWS_AS(dial::math::beta_kl_with_gradient(a, b, 1.0, 1.0, out, short_out, d_b), dial::DimensionError);
  CHECK_THROWS_AS(dial::math::beta_cvar_with_gradient(a, b, 0.5, short_out, d_a, d_b), dial::DimensionError);
  // The batched KL checks the prior's sum as the scalar one does.
  CHECK_THROWS_WITH(dial::math::beta_kl(a, b, 1e308, 1e308, out), Contains("a0 + b0 must be finite"));
  CHECK_THROWS_WITH(dial::math::beta_kl_with_gradient(a, b, 1e308, 1e308, out, d_a, d_b),
                    Contains("a0 + b0 must be finite"));
}
