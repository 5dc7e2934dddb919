// Tests of BetaConstraint and LogisticConstraint: gradients of the full loss against central differences, the
// Adam ascent step, bad input naming the value, parameter files (bit-exact, corrupt -> IoError), determinism.
// Reference: paper Eq. 7-8 and DESIGN 4.2 (loss, prior), DESIGN 5 (errors, determinism), nn/serialization.hpp.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "constraint_test_support.hpp"
#include "dial/concepts.hpp"
#include "dial/constraint/beta_constraint.hpp"
#include "dial/constraint/logistic_constraint.hpp"
#include "dial/core/random.hpp"
#include "temp_path.hpp"

using namespace constraint_test;
using dial::constraint::BetaConstraint;
using dial::constraint::BetaConstraintConfig;
using dial::constraint::LogisticConstraint;
using dial::constraint::LogisticConstraintConfig;
using Catch::Matchers::Contains;

static_assert(dial::ConstraintModel<BetaConstraint>);
static_assert(dial::ConstraintModel<LogisticConstraint>);

namespace {

BetaConstraintConfig small_beta_config() {
  BetaConstraintConfig c;
  c.hidden = {8, 8};
  c.max_grad_norm = 0.0;  // the test reads the unclipped gradient after the step
  c.forward_kl_bound = c.backward_kl_bound = 1e9;
  c.prior_weight = 0.3;   // large enough that the prior's share of the gradient is visible
  return c;
}

LogisticConstraintConfig small_logistic_config() {
  LogisticConstraintConfig c;
  c.hidden = {8, 8};
  c.max_grad_norm = 0.0;
  c.forward_kl_bound = c.backward_kl_bound = 1e9;
  c.regularizer_weight = 0.2;
  return c;
}

/// Central differences of f over every parameter of `probe`, compared entry by entry with `gradient`.
template <class Model, class F>
void check_against_central_differences(Model probe, const Vector& gradient, F&& f, double h = 1e-5) {
  const Vector base = probe.parameters();
  REQUIRE(gradient.size() == base.size());
  double worst = 0.0;
  for (Index k = 0; k < base.size(); ++k) {
    probe.parameters() = base;
    probe.parameters()(k) += h;
    const double up = f(probe);
    probe.parameters()(k) = base(k) - h;
    const double down = f(probe);
    const double fd = (up - down) / (2.0 * h);
    INFO("parameter " << k << ": analytic " << gradient(k) << ", central difference " << fd);
    CHECK(std::abs(fd - gradient(k)) <= 1e-7 + 1e-6 * std::abs(fd));
    worst = std::max(worst, std::abs(gradient(k)));
  }
  CHECK(worst > 1e-4);  // the comparison is not vacuous
}

/// Moves the parameters away from the snapshot so that the importance weights differ from 1.
template <class Model>
void perturb(Model& model, double scale, std::uint64_t seed) {
  dial::Generator g(seed);
  for (Index k = 0; k < model.parameter_count(); ++k) model.parameters()(k) += scale * g.normal();
}

}  // namespace

TEST_CASE("BetaConstraint: the inverse step's gradient of Eq. 7 + Eq. 8 matches central differences", "[constraint]") {
  // 7: several chunks per pass (the nominal backward pass re-runs the forward per chunk); 32768: one chunk.
  const Index max_batch = GENERATE(Index(7), Index(32768));
  CAPTURE(max_batch);
  BetaConstraintConfig config = small_beta_config();
  config.max_batch = max_batch;
  dial::Generator gen(11);
  BetaConstraint model(3, config, gen);
  const Matrix expert = uniform_rows(gen, 24, 3);
  const Matrix nominal = uniform_rows(gen, 30, 3);
  const auto views = views_of({7, 12, 4, 7});
  const double lambda = 0.35;
  model.snapshot();
  perturb(model, 0.05, 3);

  // Independent weights: feasibility under the snapshot and the current parameters, as plain products.
  BetaConstraint old_model = model;
  old_model.parameters() = model.snapshot_parameters();
  Vector g_new(nominal.rows()), g_old(nominal.rows());
  model.feasibility(nominal, lambda, g_new);
  old_model.feasibility(nominal, lambda, g_old);
  const PlainWeights w = plain_weights(g_new, g_old, views, model.config().feasibility_floor);
  const Vector w_rows = row_weights(w, views, nominal.rows());
  const double j0 = beta_objective(model, expert, nominal, w_rows, lambda);

  const Vector before = model.parameters();
  const auto stats = model.inverse_step(expert, nominal, views, lambda);
  REQUIRE_FALSE(stats.early_stopped);
  CHECK(stats.loss == Approx(-j0).epsilon(1e-12));
  CHECK(stats.forward_kl == Approx(w.forward_kl).epsilon(1e-9));
  CHECK(stats.backward_kl == Approx(w.backward_kl).epsilon(1e-9));
  CHECK(std::abs(stats.forward_kl) > 1e-3);  // the weights are not trivially 1
  CHECK(stats.prior_kl > 0.0);
  CHECK(stats.regularizer == Approx(model.config().prior_weight * stats.prior_kl).epsilon(1e-12));

  BetaConstraint probe = model;
  probe.parameters() = before;
  check_against_central_differences(probe, model.gradient(), [&](const BetaConstraint& m) {
    return beta_objective(m, expert, nominal, w_rows, lambda);
  });

  // The first Adam step from zero moments moves every parameter by lr * sign(gradient) (|g| >> eps): ascent.
  const double lr = model.config().optimizer.learning_rate;
  for (Index k = 0; k < before.size(); ++k) {
    const double g = model.gradient()(k);
    if (std::abs(g) < 1e-5) continue;
    CHECK(model.parameters()(k) - before(k) == Approx(lr * (g > 0 ? 1.0 : -1.0)).epsilon(1e-3));
  }

  // The chunked step equals the single-chunk step from the same state (fresh Adam, same snapshot), up to the
  // order of the gradient's sums.
  BetaConstraintConfig one_chunk_config = config;
  one_chunk_config.max_batch = 32768;
  dial::Generator gen_single(11);
  BetaConstraint single(3, one_chunk_config, gen_single);
  single.parameters() = model.snapshot_parameters();
  single.snapshot();
  single.parameters() = before;
  const auto single_stats = single.inverse_step(expert, nominal, views, lambda);
  CHECK(single_stats.loss == Approx(stats.loss).epsilon(1e-12));
  CHECK(single_stats.forward_kl == Approx(stats.forward_kl).epsilon(1e-12));
  CHECK(single_stats.backward_kl == Approx(stats.backward_kl).epsilon(1e-12));
  CHECK(single_stats.prior_kl == Approx(stats.prior_kl).epsilon(1e-12));
  CHECK(single_stats.gradient_norm == Approx(stats.gradient_norm).epsilon(1e-12));
  CHECK((single.gradient() - model.gradient()).lpNorm<Eigen::Infinity>() <= 1e-12 * model.gradient().norm());
  CHECK((single.parameters() - model.parameters()).lpNorm<Eigen::Infinity>() <= 1e-12);
}

TEST_CASE("BetaConstraint: accumulate_gradient and accumulate_prior_gradient match central differences",
          "[constraint]") {
  dial::Generator gen(5);
  BetaConstraintConfig config = small_beta_config();
  config.max_batch = 7;  // several chunks per call
  BetaConstraint model(4, config, gen);
  perturb(model, 0.3, 8);  // rows away from the prior
  const Matrix rows = uniform_rows(gen, 20, 4, -2.0, 2.0);
  Vector weights(rows.rows());
  for (Index i = 0; i < weights.size(); ++i) weights(i) = gen.uniform(-1.0, 2.0);

  for (const double lambda : {0.05, 0.5, 1.0}) {
    DYNAMIC_SECTION("lambda " << lambda) {
      model.zero_gradient();
      const double value = model.accumulate_gradient(rows, weights, lambda);
      const auto objective = [&](const BetaConstraint& m) {
        Vector g(rows.rows());
        m.feasibility(rows, lambda, g);
        double s = 0.0;
        for (Index i = 0; i < g.size(); ++i) s += weights(i) * std::log(std::clamp(g(i), 1e-5, 1.0));
        return s;
      };
      CHECK(value == Approx(objective(model)).epsilon(1e-12));
      check_against_central_differences(model, model.gradient(), objective);
    }
  }

  SECTION("prior") {
    model.zero_gradient();
    const double penalty = model.accumulate_prior_gradient(rows);
    const auto objective = [&](const BetaConstraint& m) {
      Matrix a(rows.rows(), 2);
      m.beta_parameters(rows, a);
      double kl = 0.0;
      for (Index i = 0; i < a.rows(); ++i) kl += dial::math::beta_kl(a(i, 0), a(i, 1), 0.9, 0.1);
      return -m.config().prior_weight * kl / double(a.rows());
    };
    CHECK(penalty == Approx(-objective(model)).epsilon(1e-12));
    CHECK(penalty > 0.0);
    check_against_central_differences(model, model.gradient(), objective);
  }
}

TEST_CASE("BetaConstraint: feasibility is the lower-tail CVaR of the network's Beta", "[constraint]") {
  dial::Generator gen(21);
  BetaConstraint model(3, small_beta_config(), gen);
  perturb(model, 0.5, 2);
  const Matrix rows = uniform_rows(gen, 9, 3);
  Matrix ab(rows.rows(), 2);
  model.beta_parameters(rows, ab);
  // 0x1p-53: the smallest lambda = 1 - uniform() can draw (SafeIL samples lambda that way).
  for (const double lambda : {0x1p-53, 1e-3, 0.2, 0.9, 1.0}) {
    Vector g(rows.rows()), c(rows.rows());
    model.feasibility(rows, lambda, g);
    model.cost(rows, lambda, c);
    for (Index i = 0; i < rows.rows(); ++i) {
      CHECK(ab(i, 0) >= 1e-4);
      CHECK(ab(i, 1) >= 1e-4);
      CHECK(g(i) == dial::math::beta_cvar(ab(i, 0), ab(i, 1), lambda));
      CHECK(c(i) == 1.0 - g(i));
      CHECK(g(i) >= 0.0);
      CHECK(g(i) <= ab(i, 0) / (ab(i, 0) + ab(i, 1)) * (1.0 + 1e-12));  // CVaR <= mean
      if (lambda == 1.0) CHECK(g(i) == Approx(ab(i, 0) / (ab(i, 0) + ab(i, 1))).epsilon(1e-14));
    }
  }
}

TEST_CASE("BetaConstraint: the inverse step is finite at the smallest drawable lambda", "[constraint]") {
  dial::Generator gen(23);
  BetaConstraint model(3, small_beta_config(), gen);
  perturb(model, 0.3, 5);
  const Matrix expert = uniform_rows(gen, 20, 3), nominal = uniform_rows(gen, 30, 3);
  model.snapshot();
  const auto s = model.inverse_step(expert, nominal, views_of({10, 20}), 0x1p-53);
  CHECK(std::isfinite(s.loss));
  CHECK(std::isfinite(s.gradient_norm));
  CHECK(model.parameters().allFinite());
}

TEST_CASE("BetaConstraint: a fresh model starts at Beta(ln 2, ln 2), or at the prior when asked", "[constraint]") {
  dial::Generator gen(1);
  BetaConstraintConfig config;
  config.hidden = {64, 64};
  const Matrix rows = uniform_rows(gen, 50, 5);
  Matrix ab(rows.rows(), 2);
  Vector mean(rows.rows());
  {
    BetaConstraint model(5, config, gen);
    model.beta_parameters(rows, ab);
    // Zero output bias, output gain 0.01: softplus(~0) + floor, spread over (0, 1), mean 1/2.
    CHECK(ab.col(0).mean() == Approx(std::log(2.0) + 1e-4).epsilon(0.02));
    CHECK(ab.col(1).mean() == Approx(std::log(2.0) + 1e-4).epsilon(0.02));
    model.feasibility(rows, 1.0, mean);
    CHECK(mean.mean() == Approx(0.5).epsilon(0.02));
  }
  config.initialize_at_prior = true;
  BetaConstraint model(5, config, gen);
  model.beta_parameters(rows, ab);
  CHECK(ab.col(0).mean() == Approx(0.9).epsilon(0.05));
  CHECK(ab.col(1).mean() == Approx(0.1).epsilon(0.05));
  model.feasibility(rows, 1.0, mean);
  CHECK(mean.mean() == Approx(0.9).epsilon(0.02));
  // The output bias subtracts the floor that the parameters add back: with alpha_floor = 0.05, a bias that
  // ignored it would give alpha2 about 0.15, not 0.1.
  config.alpha_floor = 0.05;
  BetaConstraint floored(5, config, gen);
  floored.beta_parameters(rows, ab);
  CHECK(ab.col(0).mean() == Approx(0.9).epsilon(0.05));
  CHECK(ab.col(1).mean() == Approx(0.1).epsilon(0.05));
}

TEST_CASE("LogisticConstraint: the inverse step's gradient matches central differences", "[constraint]") {
  const Index max_batch = GENERATE(Index(7), Index(32768));  // several chunks per pass, one chunk
  CAPTURE(max_batch);
  LogisticConstraintConfig config = small_logistic_config();
  config.max_batch = max_batch;
  dial::Generator gen(17);
  LogisticConstraint model(3, config, gen);
  const Matrix expert = uniform_rows(gen, 21, 3);
  const Matrix nominal = uniform_rows(gen, 25, 3);
  const auto views = views_of({10, 5, 10});
  model.snapshot();
  perturb(model, 0.1, 4);
  LogisticConstraint old_model = model;
  old_model.parameters() = model.snapshot_parameters();
  Vector g_new(nominal.rows()), g_old(nominal.rows());
  model.feasibility(nominal, 0.7, g_new);
  old_model.feasibility(nominal, 0.7, g_old);
  const PlainWeights w = plain_weights(g_new, g_old, views, 1e-5);
  const Vector w_rows = row_weights(w, views, nominal.rows());
  const double j0 = logistic_objective(model, expert, nominal, w_rows);

  const Vector before = model.parameters();
  const auto stats = model.inverse_step(expert, nominal, views, 0.7);
  REQUIRE_FALSE(stats.early_stopped);
  CHECK(stats.loss == Approx(-j0).epsilon(1e-12));
  CHECK(stats.prior_kl == 0.0);
  CHECK(stats.regularizer > 0.0);
  CHECK(stats.forward_kl == Approx(w.forward_kl).epsilon(1e-9));
  CHECK(stats.backward_kl == Approx(w.backward_kl).epsilon(1e-9));

  LogisticConstraint probe = model;
  probe.parameters() = before;
  check_against_central_differences(probe, model.gradient(), [&](const LogisticConstraint& m) {
    return logistic_objective(m, expert, nominal, w_rows);
  });
}

/// weight * mean log clip(1 - Gamma) over `rows`: the negative rows' term, from the model's public feasibility.
template <class Model>
double negative_term(const Model& m, const Matrix& rows, double lambda, double weight) {
  Vector g(rows.rows());
  m.feasibility(rows, lambda, g);
  double t = 0.0;
  for (Index i = 0; i < g.size(); ++i) t += std::log(std::clamp(1.0 - g(i), m.config().feasibility_floor, 1.0));
  return weight * t / double(g.size());
}

TEST_CASE("constraint models: the inverse step with negative rows matches central differences", "[constraint]") {
  dial::Generator gen(23);
  const Matrix expert = uniform_rows(gen, 20, 3);
  const Matrix nominal = uniform_rows(gen, 24, 3);
  const Matrix negatives = uniform_rows(gen, 13, 3, 1.0, 3.0);  // away from the others
  const auto views = views_of({9, 6, 9});
  const double lambda = 0.45, weight = 1.7;
  const Index max_batch = GENERATE(Index(7), Index(32768));  // several chunks per pass, one chunk
  CAPTURE(max_batch);
  auto chunked = [&](auto config) {
    config.max_batch = max_batch;
    return config;
  };

  // One check for both models: `base(m, w_rows)` is the model's objective without the negatives.
  auto check = [&](auto model, auto base) {
    using Model = decltype(model);
    model.snapshot();
    perturb(model, 0.05, 8);
    Model old_model = model;
    old_model.parameters() = model.snapshot_parameters();
    Vector g_new(nominal.rows()), g_old(nominal.rows());
    model.feasibility(nominal, lambda, g_new);
    old_model.feasibility(nominal, lambda, g_old);
    const Vector w_rows =
        row_weights(plain_weights(g_new, g_old, views, model.config().feasibility_floor), views, nominal.rows());
    auto objective = [&](const Model& m) { return base(m, w_rows) + negative_term(m, negatives, lambda, weight); };
    const double j0 = objective(model), neg0 = negative_term(model, negatives, lambda, 1.0);
    Vector g_neg(negatives.rows());
    model.feasibility(negatives, lambda, g_neg);

    Model without = model;  // the same step without the negatives
    const auto plain = without.inverse_step(expert, nominal, views, lambda);
    const Vector before = model.parameters();
    const auto stats = model.inverse_step(expert, nominal, views, lambda, negatives, weight);
    REQUIRE_FALSE(stats.early_stopped);
    CHECK(stats.loss == Approx(-j0).epsilon(1e-12));
    CHECK(stats.negative_log_infeasibility == Approx(neg0).epsilon(1e-12));
    CHECK(stats.mean_negative_feasibility == Approx(g_neg.mean()).epsilon(1e-12));
    CHECK(plain.negative_log_infeasibility == 0.0);
    CHECK(plain.loss == Approx(stats.loss + weight * stats.negative_log_infeasibility).epsilon(1e-12));
    CHECK((model.gradient() - without.gradient()).norm() > 1e-4);  // the term moves the gradient

    Model probe = model;
    probe.parameters() = before;
    check_against_central_differences(probe, model.gradient(), objective);
  };
  SECTION("BetaConstraint") {
    check(BetaConstraint(3, chunked(small_beta_config()), gen), [&](const BetaConstraint& m, const Vector& w_rows) {
      return beta_objective(m, expert, nominal, w_rows, lambda);
    });
  }
  SECTION("LogisticConstraint") {
    check(LogisticConstraint(3, chunked(small_logistic_config()), gen),
          [&](const LogisticConstraint& m, const Vector& w_rows) {
      return logistic_objective(m, expert, nominal, w_rows);
    });
  }

  SECTION("ascending the term lowers the negatives' feasibility; bad input names the value") {
    BetaConstraintConfig cfg = small_beta_config();
    BetaConstraint model(3, cfg, gen);
    Vector g0(negatives.rows()), g1(negatives.rows());
    model.feasibility(negatives, lambda, g0);
    for (int i = 0; i < 20; ++i) {
      model.snapshot();
      (void)model.inverse_step(expert, nominal, views, lambda, negatives, 5.0);
    }
    model.feasibility(negatives, lambda, g1);
    CHECK(g1.mean() < g0.mean() - 0.1);

    CHECK_THROWS_WITH(model.inverse_step(expert, nominal, views, lambda, negatives, -1.0),
                      Contains("negative_weight") && Contains("-1"));
    CHECK_THROWS_WITH(model.inverse_step(expert, nominal, views, lambda, negatives,
                                         std::numeric_limits<double>::quiet_NaN()),
                      Contains("negative_weight") && Contains("nan"));
    const Matrix wide = uniform_rows(gen, 4, 4);
    CHECK_THROWS_AS(model.inverse_step(expert, nominal, views, lambda, wide, 1.0), dial::DimensionError);
    Matrix bad = negatives;
    bad(2, 1) = std::numeric_limits<double>::infinity();
    CHECK_THROWS_WITH(model.inverse_step(expert, nominal, views, lambda, bad, 1.0),
                      Contains("negative rows") && Contains("inf"));
    // Zero negative rows: the four-argument step, bit for bit.
    BetaConstraint a = model, b = model;
    const auto sa = a.inverse_step(expert, nominal, views, lambda);
    const auto sb = b.inverse_step(expert, nominal, views, lambda, Matrix(0, 3), 2.0);
    CHECK(sa.loss == sb.loss);
    CHECK(a.parameters() == b.parameters());
  }
}

TEST_CASE("LogisticConstraint: feasibility is the sigmoid of the logits, lambda is ignored", "[constraint]") {
  dial::Generator gen(2);
  LogisticConstraint model(2, small_logistic_config(), gen);
  perturb(model, 1.0, 9);
  const Matrix rows = uniform_rows(gen, 12, 2, -3.0, 3.0);
  Vector z(rows.rows()), a(rows.rows()), b(rows.rows());
  model.logits(rows, z);
  model.feasibility(rows, 0.1, a);
  model.feasibility(rows, 1.0, b);
  for (Index i = 0; i < rows.rows(); ++i) {
    CHECK(a(i) == b(i));
    CHECK(a(i) == Approx(1.0 / (1.0 + std::exp(-z(i)))).epsilon(1e-14));
  }
}

TEST_CASE("constraint models: one network pass, the head at many lambda, equals feasibility bit for bit",
          "[constraint]") {
  // SafeIL evaluates the same rows at a new lambda per gradient step; network_outputs + feasibility_from_outputs
  // must give exactly what feasibility gives, on the chunked path (max_batch 16 < 50 rows) and the one-chunk one.
  for (const Index max_batch : {Index(16), Index(32768)}) {
    INFO("max_batch " << max_batch);
    dial::Generator gen(21);
    auto bc = small_beta_config();
    bc.max_batch = max_batch;
    BetaConstraint beta(3, bc, gen);
    perturb(beta, 0.5, 4);
    auto lc = small_logistic_config();
    lc.max_batch = max_batch;
    LogisticConstraint logistic(3, lc, gen);
    perturb(logistic, 0.5, 5);
    const Matrix rows = uniform_rows(gen, 50, 3, -2.0, 2.0);
    Matrix ab(50, BetaConstraint::output_count()), z(50, LogisticConstraint::output_count());
    CHECK(ab.cols() == 2);
    CHECK(z.cols() == 1);
    beta.network_outputs(rows, ab);
    logistic.network_outputs(rows, z);
    Matrix alpha(50, 2);
    beta.beta_parameters(rows, alpha);
    CHECK((alpha.array() - ab.array() - bc.alpha_floor).abs().maxCoeff() < 1e-15);  // the raw softplus outputs
    Vector direct(50), cached(50), direct_cost(50), cached_cost(50), first(50);
    beta.feasibility(rows, 1e-6, first);
    bool lambda_matters = false;
    for (const double lambda : {1e-6, 0.05, 0.3, 0.71, 1.0}) {
      INFO("lambda " << lambda);
      beta.feasibility(rows, lambda, direct);
      beta.feasibility_from_outputs(ab, lambda, cached);
      CHECK(cached == direct);
      beta.cost(rows, lambda, direct_cost);
      beta.cost_from_outputs(ab, lambda, cached_cost);
      CHECK(cached_cost == direct_cost);
      lambda_matters = lambda_matters || direct != first;
      logistic.feasibility(rows, lambda, direct);
      logistic.feasibility_from_outputs(z, lambda, cached);
      CHECK(cached == direct);
    }
    CHECK(lambda_matters);  // the risk levels give different values: the comparisons are not of one vector
    // A block of leading rows is contiguous too.
    beta.feasibility_from_outputs(ab.topRows(20), 0.4, cached.head(20));
    beta.feasibility(rows.topRows(20), 0.4, direct.head(20));
    CHECK(cached.head(20) == direct.head(20));
    // Outputs belong to the parameters they were computed with.
    perturb(beta, 0.5, 6);
    beta.feasibility(rows, 0.3, direct);
    beta.feasibility_from_outputs(ab, 0.3, cached);
    CHECK(cached != direct);
  }

  dial::Generator gen(22);
  BetaConstraint beta(3, small_beta_config(), gen);
  const Matrix rows = uniform_rows(gen, 6, 3);
  Matrix ab(6, 2), wrong(5, 2), wide(6, 3), nan_rows = rows;
  Vector out(6), short_out(5);
  nan_rows(2, 1) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(beta.network_outputs(rows, wrong), dial::DimensionError);
  CHECK_THROWS_WITH(beta.network_outputs(rows, wrong), Contains("5 x 2") && Contains("6 x 2"));
  CHECK_THROWS_WITH(beta.network_outputs(nan_rows, ab), Contains("nan") && Contains("(2, 1)"));
  beta.network_outputs(rows, ab);
  CHECK_THROWS_AS(beta.feasibility_from_outputs(ab, 0.5, short_out), dial::DimensionError);
  CHECK_THROWS_AS(beta.feasibility_from_outputs(wide, 0.5, out), dial::DimensionError);
  CHECK_THROWS_WITH(beta.feasibility_from_outputs(wide.leftCols(2), 0.5, out), Contains("outer stride 3"));
  CHECK_THROWS_WITH(beta.feasibility_from_outputs(ab, 0.0, out), Contains("lambda") && Contains("got 0"));
  CHECK_THROWS_WITH(beta.cost_from_outputs(ab, 1.5, out), Contains("lambda") && Contains("1.5"));
  ab(3, 0) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(beta.feasibility_from_outputs(ab, 0.5, out), Contains("inf") && Contains("(3, 0)"));
}

TEST_CASE("constraint models: bad input raises dial::Error naming the value", "[constraint]") {
  dial::Generator gen(3);
  BetaConstraint beta(3, small_beta_config(), gen);
  LogisticConstraint logistic(3, small_logistic_config(), gen);
  const Matrix rows = uniform_rows(gen, 6, 3);
  Vector out(6);

  for (const double lambda : {0.0, -0.5, 1.5, std::numeric_limits<double>::quiet_NaN()}) {
    CHECK_THROWS_AS(beta.feasibility(rows, lambda, out), dial::InvalidArgument);
    CHECK_THROWS_AS(logistic.feasibility(rows, lambda, out), dial::InvalidArgument);
  }
  CHECK_THROWS_WITH(beta.feasibility(rows, 1.5, out), Contains("lambda must lie in (0, 1], got 1.5"));
  CHECK_THROWS_WITH(beta.accumulate_gradient(rows, Vector::Ones(6), 0.0), Contains("got 0"));

  Matrix bad = rows;
  bad(4, 1) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(beta.feasibility(bad, 0.5, out), dial::InvalidArgument);
  CHECK_THROWS_WITH(beta.feasibility(bad, 0.5, out), Contains("nan") && Contains("(4, 1)"));
  CHECK_THROWS_WITH(logistic.feasibility(bad, 0.5, out), Contains("nan"));

  const Matrix wide = uniform_rows(gen, 6, 4);
  CHECK_THROWS_AS(beta.feasibility(wide, 0.5, out), dial::DimensionError);
  CHECK_THROWS_WITH(beta.feasibility(wide, 0.5, out), Contains("4 columns, expected 3"));
  Vector short_out(5);
  CHECK_THROWS_WITH(beta.feasibility(rows, 0.5, short_out), Contains("5 entries, expected 6"));
  Matrix ab(6, 3);
  CHECK_THROWS_AS(beta.beta_parameters(rows, ab), dial::DimensionError);
  CHECK_THROWS_AS(beta.accumulate_gradient(rows, Vector::Ones(5), 0.5), dial::DimensionError);
  Vector nan_w = Vector::Ones(6);
  nan_w(2) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(beta.accumulate_gradient(rows, nan_w, 0.5), Contains("inf"));

  // Views that do not tile the nominal rows.
  const Matrix expert = uniform_rows(gen, 4, 3);
  CHECK_THROWS_WITH(beta.inverse_step(expert, rows, views_of({2, 3}), 0.5), Contains("cover 5 rows") && Contains("6"));
  CHECK_THROWS_AS(beta.inverse_step(expert, rows, views_of({3, 4}), 0.5), dial::DimensionError);
  CHECK_THROWS_AS(beta.inverse_step(expert, rows, views_of({3, 0, 3}), 0.5), dial::DimensionError);
  auto gap = views_of({3, 3});
  gap[1].begin = 4;
  CHECK_THROWS_WITH(beta.inverse_step(expert, rows, gap, 0.5), Contains("begins at row 4, expected 3"));
  CHECK_THROWS_AS(logistic.inverse_step(expert, rows, std::vector<dial::RolloutBuffer::View>{}, 0.5),
                  dial::DimensionError);
  CHECK_THROWS_AS(beta.inverse_step(Matrix(0, 3), rows, views_of({6}), 0.5), dial::InvalidArgument);
  CHECK_THROWS_AS(beta.inverse_step(expert, rows, views_of({6}), 2.0), dial::InvalidArgument);
  CHECK_THROWS_AS(beta.inverse_step(wide, rows, views_of({6}), 0.5), dial::DimensionError);

  // Configurations.
  auto c = small_beta_config();
  c.prior_weight = -1.0;
  CHECK_THROWS_WITH(BetaConstraint(3, c, gen), Contains("prior_weight") && Contains("-1"));
  c = small_beta_config();
  c.feasibility_floor = 0.0;
  CHECK_THROWS_AS(BetaConstraint(3, c, gen), dial::InvalidArgument);
  c = small_beta_config();
  c.alpha_floor = 0.0;
  CHECK_THROWS_AS(BetaConstraint(3, c, gen), dial::InvalidArgument);
  c = small_beta_config();
  c.hidden = {};
  CHECK_THROWS_AS(BetaConstraint(3, c, gen), dial::InvalidArgument);
  c = small_beta_config();
  c.optimizer.learning_rate = 0.0;
  CHECK_THROWS_AS(BetaConstraint(3, c, gen), dial::InvalidArgument);
  CHECK_THROWS_WITH(BetaConstraint(0, small_beta_config(), gen), Contains("input_dim") && Contains("0"));
  auto lc = small_logistic_config();
  lc.forward_kl_bound = 0.0;
  CHECK_THROWS_AS(LogisticConstraint(3, lc, gen), dial::InvalidArgument);
  lc = small_logistic_config();
  lc.regularizer_weight = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(LogisticConstraint(3, lc, gen), dial::InvalidArgument);

  // A non-finite gradient is refused before anything changes.
  const Vector params = beta.parameters();
  beta.zero_gradient();
  const_cast<Vector&>(beta.gradient())(3) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(beta.apply_gradient(), dial::NumericalError);
  CHECK(beta.parameters() == params);
}

namespace {

// A file in this process's own temporary folder, removed with the folder when the test process exits.
std::string temp_path(const std::string& name) {
  static const dial_test::TempDir dir("constraint");
  return dir.file(name);
}

template <class Model>
void train_a_little(Model& model, dial::Generator& gen) {
  const Matrix expert = uniform_rows(gen, 30, model.input_dim());
  const Matrix nominal = uniform_rows(gen, 40, model.input_dim());
  model.snapshot();
  for (int i = 0; i < 3; ++i) (void)model.inverse_step(expert, nominal, views_of({20, 20}), gen.uniform(0.05, 1.0));
}

}  // namespace

TEST_CASE("constraint models: save/load round trip is bit-exact, corrupt files raise IoError", "[constraint]") {
  dial::Generator gen(31);
  BetaConstraintConfig config = small_beta_config();
  // Every saved field distinct from its default and from the others, so a dropped or swapped field shows.
  config.hidden = {8, 6};
  config.alpha_floor = 2e-4;
  config.prior_alpha = 0.8;
  config.prior_beta = 0.15;
  config.prior_weight = 0.05;
  config.optimizer = {3e-3, 0.85, 0.995, 2e-8, 1e-3};
  config.max_grad_norm = 7.5;
  config.feasibility_floor = 2e-5;
  config.forward_kl_bound = 1e9;
  config.backward_kl_bound = 2e9;
  config.shift_invariant_kl = false;
  config.max_batch = 4096;
  BetaConstraint model(3, config, gen);
  dial::Vector mean(3), sd(3);
  mean << 0.1, -0.2, 0.3;
  sd << 1.5, 0.5, 2.0;
  model.input_normalization().set(mean, sd);
  train_a_little(model, gen);
  const std::string path = temp_path("beta.dialparm");
  model.save(path);

  const Matrix rows = uniform_rows(gen, 10, 3);
  Vector expected(10), got(10);
  model.feasibility(rows, 0.3, expected);

  BetaConstraint loaded = BetaConstraint::load(path);
  CHECK(loaded.parameters() == model.parameters());
  CHECK(loaded.snapshot_parameters() == model.parameters());
  CHECK(loaded.input_normalization().shift == model.input_normalization().shift);
  CHECK(loaded.input_normalization().inv_scale == model.input_normalization().inv_scale);
  const BetaConstraintConfig& lc = loaded.config();
  CHECK(lc.hidden == config.hidden);
  CHECK(lc.alpha_floor == config.alpha_floor);
  CHECK(lc.prior_alpha == config.prior_alpha);
  CHECK(lc.prior_beta == config.prior_beta);
  CHECK(lc.prior_weight == config.prior_weight);
  CHECK(lc.optimizer.learning_rate == config.optimizer.learning_rate);
  CHECK(lc.optimizer.beta1 == config.optimizer.beta1);
  CHECK(lc.optimizer.beta2 == config.optimizer.beta2);
  CHECK(lc.optimizer.epsilon == config.optimizer.epsilon);
  CHECK(lc.optimizer.weight_decay == config.optimizer.weight_decay);
  CHECK(lc.max_grad_norm == config.max_grad_norm);
  CHECK(lc.feasibility_floor == config.feasibility_floor);
  CHECK(lc.forward_kl_bound == config.forward_kl_bound);
  CHECK(lc.backward_kl_bound == config.backward_kl_bound);
  CHECK(lc.shift_invariant_kl == config.shift_invariant_kl);
  CHECK(lc.max_batch == config.max_batch);
  loaded.feasibility(rows, 0.3, got);
  CHECK(got == expected);

  dial::Generator other(99);
  BetaConstraint target(3, config, other);
  target.load_into(path);
  CHECK(target.parameters() == model.parameters());
  target.feasibility(rows, 0.3, got);
  CHECK(got == expected);

  // The loaded model trains as one built with the saved configuration and given the file (fresh Adam state in
  // both): two steps, so that Adam's betas matter too.
  {
    BetaConstraint a = loaded, b = target;
    const Matrix expert = uniform_rows(gen, 20, 3), nominal = uniform_rows(gen, 30, 3);
    const auto views = views_of({10, 20});
    for (int step = 0; step < 2; ++step) {
      const auto sa = a.inverse_step(expert, nominal, views, 0.4);
      const auto sb = b.inverse_step(expert, nominal, views, 0.4);
      CHECK(sa.loss == sb.loss);
      CHECK(sa.prior_kl == sb.prior_kl);
      CHECK(sa.gradient_norm == sb.gradient_norm);
      CHECK(a.parameters() == b.parameters());
    }
  }

  // Corruptions: a flipped byte, a truncated file, a missing file, another model kind, another layout.
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  const auto write = [&](const std::string& p, const std::string& b) {
    std::ofstream out(p, std::ios::binary | std::ios::trunc);
    out.write(b.data(), static_cast<std::streamsize>(b.size()));
  };
  std::string flipped = bytes;
  flipped[bytes.size() / 2] = static_cast<char>(flipped[bytes.size() / 2] ^ 0x20);
  write(temp_path("flipped.dialparm"), flipped);
  CHECK_THROWS_AS(BetaConstraint::load(temp_path("flipped.dialparm")), dial::IoError);
  CHECK_THROWS_WITH(BetaConstraint::load(temp_path("flipped.dialparm")), Contains("corrupt"));
  write(temp_path("truncated.dialparm"), bytes.substr(0, bytes.size() - 100));
  CHECK_THROWS_AS(BetaConstraint::load(temp_path("truncated.dialparm")), dial::IoError);
  CHECK_THROWS_WITH(BetaConstraint::load(temp_path("truncated.dialparm")),
                    Contains(temp_path("truncated.dialparm")) && Contains("corrupt"));
  write(temp_path("empty.dialparm"), "");
  CHECK_THROWS_AS(BetaConstraint::load(temp_path("empty.dialparm")), dial::IoError);
  CHECK_THROWS_WITH(BetaConstraint::load(temp_path("empty.dialparm")),
                    Contains(temp_path("empty.dialparm")) && Contains("too short"));
  CHECK_THROWS_AS(BetaConstraint::load(temp_path("does-not-exist.dialparm")), dial::IoError);
  CHECK_THROWS_WITH(BetaConstraint::load(temp_path("does-not-exist.dialparm")),
                    Contains(temp_path("does-not-exist.dialparm")) && Contains("cannot open"));
  CHECK_THROWS_WITH(LogisticConstraint::load(path), Contains("another kind"));
  BetaConstraintConfig wider = config;
  wider.hidden = {8, 9};
  BetaConstraint mismatch(3, wider, other);
  const Vector untouched = mismatch.parameters();
  CHECK_THROWS_AS(mismatch.load_into(path), dial::IoError);
  CHECK(mismatch.parameters() == untouched);

  LogisticConstraint logistic(3, small_logistic_config(), gen);
  train_a_little(logistic, gen);
  logistic.save(temp_path("logistic.dialparm"));
  const LogisticConstraint logistic_loaded = LogisticConstraint::load(temp_path("logistic.dialparm"));
  CHECK(logistic_loaded.parameters() == logistic.parameters());
  CHECK(logistic_loaded.config().regularizer_weight == logistic.config().regularizer_weight);
  CHECK(logistic_loaded.config().hidden == logistic.config().hidden);
  CHECK(logistic_loaded.config().max_grad_norm == logistic.config().max_grad_norm);
  CHECK(logistic_loaded.config().feasibility_floor == logistic.config().feasibility_floor);
  CHECK_THROWS_AS(BetaConstraint::load(temp_path("logistic.dialparm")), dial::IoError);
}

TEST_CASE("constraint models: the same seed gives bit-identical parameters after N steps", "[constraint]") {
  const auto run = [](std::uint64_t seed) {
    dial::Generator gen(seed);
    BetaConstraintConfig config;
    config.hidden = {16, 16};
    BetaConstraint model(3, config, gen);
    dial::Generator data(7);
    const Matrix expert = uniform_rows(data, 40, 3);
    const Matrix nominal = uniform_rows(data, 60, 3);
    const auto views = views_of({20, 20, 20});
    for (int epoch = 0; epoch < 3; ++epoch) {
      model.snapshot();
      for (int g = 0; g < 4; ++g) (void)model.inverse_step(expert, nominal, views, data.uniform(0.01, 1.0));
    }
    return Vector(model.parameters());
  };
  const Vector a = run(42), b = run(42), c = run(43);
  CHECK(a == b);
  CHECK(a != c);

  const auto run_logistic = [](std::uint64_t seed) {
    dial::Generator gen(seed);
    LogisticConstraintConfig config;
    config.hidden = {16, 16};
    LogisticConstraint model(3, config, gen);
    dial::Generator data(7);
    train_a_little(model, data);
    return Vector(model.parameters());
  };
  CHECK(run_logistic(5) == run_logistic(5));

  // Parallelism on or off: 400 expert and 640 nominal rows take the batched Beta kernels' parallel path
  // (more than kParallelRows = 256 rows) with set_threads(3); the parameters must be the bits of one thread.
  const auto run_threads = [](int threads) {
    struct RestoreThreads {
      ~RestoreThreads() { dial::set_threads(1); }
    } restore;
    dial::set_threads(threads);
    dial::Generator gen(42);
    BetaConstraintConfig config;
    config.hidden = {16, 16};
    BetaConstraint model(3, config, gen);
    dial::Generator data(8);
    const Matrix expert = uniform_rows(data, 400, 3);
    const Matrix nominal = uniform_rows(data, 640, 3);
    const auto views = views_of({160, 160, 160, 160});
    for (int epoch = 0; epoch < 2; ++epoch) {
      model.snapshot();
      for (int g = 0; g < 2; ++g) (void)model.inverse_step(expert, nominal, views, data.uniform(0.01, 1.0));
    }
    return Vector(model.parameters());
  };
  const Vector one_thread = run_threads(1);
  CHECK(run_threads(3) == one_thread);
}

TEST_CASE("the docs/constraint.md example", "[constraint]") {
  // Set-up the snippet assumes: expert rows in x < 0.3, nominal trajectories of 25 steps, half in x > 0.5.
  dial::Generator data(3);
  Matrix expert_rows(100, 2), nominal_rows(200, 2);
  for (Index i = 0; i < 100; ++i) expert_rows.row(i) << data.uniform(-1.0, 0.3), data.uniform(-1.0, 1.0);
  for (Index i = 0; i < 200; ++i) {
    const bool inside = (i / 25) % 2 == 0;
    nominal_rows.row(i) << (inside ? data.uniform(0.5, 1.0) : data.uniform(-1.0, 0.3)), data.uniform(-1.0, 1.0);
  }
  const auto views = views_of(std::vector<Index>(8, 25));
  const std::string path = temp_path("docs.dialparm");

  // --- docs/constraint.md, verbatim ---
  dial::Generator gen(7);
  dial::constraint::BetaConstraintConfig config;  // 2x256 ReLU, softplus head, prior Beta(0.9, 0.1), eta_C = 1e-2
  config.hidden = {64, 64};                       // smaller than the paper's 2x256, for the example
  dial::constraint::BetaConstraint model(2, config, gen);

  // expert_rows: N_E x 2, nominal_rows: N x 2, views: one RolloutBuffer::View per nominal trajectory, in order.
  for (int epoch = 0; epoch < 5; ++epoch) {
    model.snapshot();                             // Gamma_old of the importance weights: the weights start at 1
    for (int g = 0; g < 10; ++g) {
      const double lambda = 1.0 - gen.uniform();  // lambda ~ U(0, 1], one per gradient step (safe IL)
      const auto stats = model.inverse_step(expert_rows, nominal_rows, views, lambda);
      if (stats.early_stopped) break;             // ICRL: the weights left their KL bounds, nothing changed
    }
  }
  dial::Vector cost(nominal_rows.rows());
  model.cost(nominal_rows, 0.5, cost);            // 1 - CVaR_0.5: the learned per-step cost at a fixed lambda (safe TL)
  model.save(path);                               // path: a std::string
  const auto loaded = dial::constraint::BetaConstraint::load(path);
  // --- end of the snippet ---

  // The rows inside the unsafe region cost more than the nominal rows outside it, and the file reloads exactly.
  double inside = 0.0, outside = 0.0;
  for (Index i = 0; i < 200; ++i) ((i / 25) % 2 == 0 ? inside : outside) += cost(i) / 100.0;
  INFO("mean learned cost at lambda 0.5: inside " << inside << ", outside " << outside);
  CHECK(inside > outside + 0.3);
  Vector reloaded(nominal_rows.rows());
  loaded.cost(nominal_rows, 0.5, reloaded);
  CHECK(reloaded == cost);
}

TEST_CASE("constraint configs reject non-finite init gains and an absurd alpha_floor", "[constraint]") {
  BetaConstraintConfig beta = small_beta_config();
  beta.init.output_gain = std::nan("");
  CHECK_THROWS_WITH(beta.validate(), Contains("BetaConstraintConfig") && Contains("output_gain") && Contains("nan"));
  beta.init.output_gain = 0.01;
  beta.init.hidden_gain = 0.0;
  CHECK_THROWS_WITH(beta.validate(), Contains("hidden_gain"));
  beta.init.hidden_gain = 1.0;
  beta.alpha_floor = 1e308;
  CHECK_THROWS_WITH(beta.validate(), Contains("alpha_floor") && Contains("1e+308"));
  beta.alpha_floor = BetaConstraintConfig::kMaxAlphaFloor;
  CHECK_NOTHROW(beta.validate());
  LogisticConstraintConfig logistic = small_logistic_config();
  logistic.init.hidden_gain = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(logistic.validate(), Contains("LogisticConstraintConfig") && Contains("hidden_gain"));
  dial::Generator gen(1);
  CHECK_THROWS_AS(LogisticConstraint(2, logistic, gen), dial::InvalidArgument);
}

TEST_CASE("constraint models: a non-finite learned feasibility raises NumericalError naming the model", "[constraint]") {
  dial::Generator gen(1);
  LogisticConstraint logistic(2, small_logistic_config(), gen);
  logistic.parameters().setConstant(std::nan(""));
  Vector out(3);
  CHECK_THROWS_AS(logistic.feasibility(Matrix::Ones(3, 2), 0.5, out), dial::NumericalError);
  CHECK_THROWS_WITH(logistic.feasibility(Matrix::Ones(3, 2), 0.5, out),
                    Contains("LogisticConstraint::feasibility must be finite, got nan at index 0") &&
                        Contains("(non-finite parameters or input normalisation?)"));
  CHECK_THROWS_AS(logistic.cost(Matrix::Ones(3, 2), 0.5, out), dial::NumericalError);
}

TEST_CASE("constraint files: max_batch and shift_invariant_kl must be what save() writes", "[constraint]") {
  dial::Generator gen(1);
  BetaConstraint model(2, small_beta_config(), gen);
  const std::string path = temp_path("settings.dialparm");
  model.save(path);
  const auto blocks = dial::nn::read_parameter_file(path);
  const auto tampered = [&](std::size_t entry, double value) {
    auto b = blocks;
    for (auto& block : b) {
      if (block.name == "constraint.settings") block.values[entry] = value;
    }
    const std::string p = temp_path("tampered.dialparm");
    dial::nn::write_parameter_file(p, b);
    return p;
  };
  for (double bad : {1e300, std::nan(""), 2.5, 0.0, -3.0}) {
    CHECK_THROWS_AS(BetaConstraint::load(tampered(9, bad)), dial::IoError);
    CHECK_THROWS_WITH(BetaConstraint::load(tampered(9, bad)), Contains("max_batch") && Contains("entry 9"));
  }
  CHECK(BetaConstraint::load(tampered(9, 64.0)).settings().max_batch == 64);
  CHECK_THROWS_WITH(BetaConstraint::load(tampered(10, 0.37)), Contains("shift_invariant_kl") && Contains("0.37"));
  CHECK_FALSE(BetaConstraint::load(tampered(10, 0.0)).settings().shift_invariant_kl);

  LogisticConstraint logistic(2, small_logistic_config(), gen);
  logistic.save(path);
  auto lb = dial::nn::read_parameter_file(path);
  for (auto& block : lb) {
    if (block.name == "constraint.model_settings") block.values.push_back(1.0);
  }
  dial::nn::write_parameter_file(temp_path("extra.dialparm"), lb);
  LogisticConstraint target(2, small_logistic_config(), gen);
  CHECK_THROWS_WITH(target.load_into(temp_path("extra.dialparm")), Contains("2 LogisticConstraint settings"));
}

TEST_CASE("constraint files: a huge layout with a small parameter block raises IoError before building the network",
          "[constraint]") {
  // The parameter count is compared with the layout's (computed from the widths, overflow checked) before load()
  // builds the model: a 1e8 x 1e8 layout used to allocate 1e16 parameters first (std::bad_alloc, not a
  // dial::Error), and 3e4-wide layouts allocated gigabytes and ran a 3e4 x 3e4 QR before the IoError.
  dial::Generator gen(3);
  const auto tampered = [](const std::string& path, const std::vector<double>& layout) {
    auto blocks = dial::nn::read_parameter_file(path);
    for (auto& block : blocks) {
      if (block.name == "constraint.layout") block.values = layout;
    }
    const std::string p = temp_path("huge_layout.dialparm");
    dial::nn::write_parameter_file(p, blocks);
    return p;
  };
  const double relu = static_cast<double>(static_cast<int>(dial::nn::Activation::relu));

  BetaConstraint beta(2, small_beta_config(), gen);
  const std::string beta_path = temp_path("huge_beta.dialparm");
  beta.save(beta_path);
  const double beta_out = dial::nn::detail::layout_block(beta.network().layout()).back();
  const Index beta_count = beta.parameter_count();
  REQUIRE(beta_count == 2 * 8 + 8 + 8 * 8 + 8 + 8 * 2 + 2);
  // 1e8 -> 1e8 -> 2: 1e16 + 1e8 + 2e8 + 2 parameters.
  const std::string huge = tampered(beta_path, {1e8, 1e8, 2.0, relu, beta_out});
  CHECK_THROWS_AS(BetaConstraint::load(huge), dial::IoError);
  CHECK_THROWS_WITH(BetaConstraint::load(huge), Contains("huge_layout.dialparm") &&
                                                    Contains("block 'constraint.parameters' has 114 values") &&
                                                    Contains("its layout needs 10000000300000002"));
  // load_into refuses it too (the layout differs from the model's), and leaves the model unchanged.
  const Vector before = beta.parameters();
  CHECK_THROWS_AS(beta.load_into(huge), dial::IoError);
  CHECK(beta.parameters() == before);
  // Eleven widths of 999999999 and an output of 2: the count overflows 64 bits.
  std::vector<double> overflowing(11, 999999999.0);
  overflowing.push_back(2.0);
  for (int l = 0; l < 10; ++l) overflowing.push_back(relu);
  overflowing.push_back(beta_out);
  CHECK_THROWS_WITH(BetaConstraint::load(tampered(beta_path, overflowing)),
                    Contains("has 114 values, its layout needs more than 2^63"));
  // A layout of the right size still loads.
  CHECK(BetaConstraint::load(beta_path).parameters() == beta.parameters());

  LogisticConstraint logistic(2, small_logistic_config(), gen);
  const std::string logistic_path = temp_path("huge_logistic.dialparm");
  logistic.save(logistic_path);
  const double logistic_out = dial::nn::detail::layout_block(logistic.network().layout()).back();
  const std::string huge_logistic = tampered(logistic_path, {1e8, 1e8, 1.0, relu, logistic_out});
  CHECK_THROWS_AS(LogisticConstraint::load(huge_logistic), dial::IoError);
  CHECK_THROWS_WITH(LogisticConstraint::load(huge_logistic),
                    Contains("block 'constraint.parameters' has " + std::to_string(logistic.parameter_count()) +
                             " values, its layout needs 10000000200000001"));
}

TEST_CASE("constraint configs: feasibility_floor must lie in the open interval (0, 1)", "[constraint]") {
  // A floor of 1 would clip every Gamma to 1: log cG = 0 and no gradient anywhere.
  for (const double floor : {1.0, 1.5}) {
    INFO("feasibility_floor = " << floor);
    BetaConstraintConfig beta = small_beta_config();
    beta.feasibility_floor = floor;
    CHECK_THROWS_WITH(beta.validate(), Contains("feasibility_floor must lie in (0, 1)"));
    LogisticConstraintConfig logistic = small_logistic_config();
    logistic.feasibility_floor = floor;
    CHECK_THROWS_AS(logistic.validate(), dial::InvalidArgument);
  }
  BetaConstraintConfig near_one = small_beta_config();
  near_one.feasibility_floor = 0.999;
  CHECK_NOTHROW(near_one.validate());
}

TEST_CASE("BetaConstraint::load_into refuses a file of another alpha_floor and leaves the model unchanged",
          "[constraint]") {
  dial::Generator gen(41);
  BetaConstraintConfig config = small_beta_config();
  config.alpha_floor = 2e-4;
  BetaConstraint source(3, config, gen);
  const std::string path = temp_path("alpha_floor.dialparm");
  source.save(path);
  BetaConstraintConfig other = small_beta_config();  // same layout, alpha_floor 1e-4
  BetaConstraint target(3, other, gen);
  const Vector untouched = target.parameters();
  CHECK_THROWS_AS(target.load_into(path), dial::IoError);
  CHECK_THROWS_WITH(target.load_into(path), Contains("alpha_floor"));
  CHECK(target.parameters() == untouched);
  // The same floor loads.
  BetaConstraint same(3, config, gen);
  same.load_into(path);
  CHECK(same.parameters() == source.parameters());
}

TEST_CASE("constraint files: a file with 10 shared settings (before shift_invariant_kl) keeps ICRL's estimates",
          "[constraint]") {
  // read_blocks: 10 values are files written before shift_invariant_kl existed, whose early stop used ICRL's raw
  // estimates; such a file loads with shift_invariant_kl = false, an 11-value one with what it holds.
  dial::Generator gen(43);
  BetaConstraint model(2, small_beta_config(), gen);
  REQUIRE(model.settings().shift_invariant_kl);
  const std::string path = temp_path("legacy.dialparm");
  model.save(path);
  auto blocks = dial::nn::read_parameter_file(path);
  for (auto& block : blocks) {
    if (block.name == "constraint.settings") {
      REQUIRE(block.values.size() == 11);
      block.values.pop_back();
    }
  }
  const std::string legacy = temp_path("legacy10.dialparm");
  dial::nn::write_parameter_file(legacy, blocks);
  const BetaConstraint loaded = BetaConstraint::load(legacy);
  CHECK_FALSE(loaded.settings().shift_invariant_kl);
  CHECK(loaded.parameters() == model.parameters());
  CHECK(BetaConstraint::load(path).settings().shift_invariant_kl);
}

TEST_CASE("inverse_step: negative rows of weight 0 are accepted and leave the plain step", "[constraint]") {
  // negative_weight must be finite and >= 0: 0 is allowed, and its term vanishes.
  dial::Generator gen(47);
  const Matrix expert = uniform_rows(gen, 12, 3);
  const Matrix nominal = uniform_rows(gen, 15, 3);
  const Matrix negatives = uniform_rows(gen, 5, 3, 1.0, 3.0);
  const auto views = views_of({6, 9});
  const double lambda = 0.4;
  BetaConstraint plain(3, small_beta_config(), gen);
  plain.snapshot();
  BetaConstraint with_negatives = plain;
  Vector g(negatives.rows());
  with_negatives.feasibility(negatives, lambda, g);
  double log_sum = 0.0;
  for (Index i = 0; i < g.size(); ++i) log_sum += std::log(std::clamp(1.0 - g(i), 1e-5, 1.0));
  const auto a = plain.inverse_step(expert, nominal, views, lambda);
  dial::constraint::InverseStepStats b;
  REQUIRE_NOTHROW(b = with_negatives.inverse_step(expert, nominal, views, lambda, negatives, 0.0));
  CHECK(b.negative_log_infeasibility == Approx(log_sum / static_cast<double>(g.size())).epsilon(1e-12));
  CHECK(b.loss == Approx(a.loss).epsilon(1e-14));
  CHECK((with_negatives.parameters() - plain.parameters()).lpNorm<Eigen::Infinity>() <= 1e-15);
  CHECK_THROWS_AS(with_negatives.inverse_step(expert, nominal, views, lambda, negatives, -1e-300),
                  dial::InvalidArgument);
}

TEST_CASE("BetaConstraintConfig: initialize_at_prior needs both prior shapes above alpha_floor", "[constraint]") {
  // The output bias is inverse_softplus(prior - alpha_floor): -inf at the floor, NaN below it.
  BetaConstraintConfig c = small_beta_config();
  c.initialize_at_prior = true;
  CHECK_NOTHROW(c.validate());
  c.prior_beta = c.alpha_floor;
  CHECK_THROWS_WITH(c.validate(), Contains("initialize_at_prior") && Contains("alpha_floor"));
  c.prior_beta = 0.5 * c.alpha_floor;
  dial::Generator gen(1);
  CHECK_THROWS_AS(BetaConstraint(3, c, gen), dial::InvalidArgument);
  c.prior_beta = 0.1;
  c.prior_alpha = c.alpha_floor;
  CHECK_THROWS_AS(c.validate(), dial::InvalidArgument);
  c.initialize_at_prior = false;  // without it, a prior at the floor is only a KL target
  CHECK_NOTHROW(c.validate());
}

TEST_CASE("constraint files: a non-positive input scale raises IoError and load_into leaves the model unchanged",
          "[constraint]") {
  dial::Generator gen(51);
  BetaConstraint model(3, small_beta_config(), gen);
  const std::string path = temp_path("scale.dialparm");
  model.save(path);
  for (const double bad : {0.0, -2.0}) {
    INFO("inv_scale entry 1 = " << bad);
    auto blocks = dial::nn::read_parameter_file(path);
    for (auto& block : blocks) {
      if (block.name == "constraint.input_inv_scale") block.values[1] = bad;
    }
    const std::string tampered = temp_path("scale_bad.dialparm");
    dial::nn::write_parameter_file(tampered, blocks);
    CHECK_THROWS_AS(BetaConstraint::load(tampered), dial::IoError);
    CHECK_THROWS_WITH(BetaConstraint::load(tampered), Contains("non-positive input scale") && Contains("entry 1"));
    BetaConstraint target(3, small_beta_config(), gen);
    const Vector untouched = target.parameters();
    CHECK_THROWS_AS(target.load_into(tampered), dial::IoError);
    CHECK(target.parameters() == untouched);
    CHECK((target.input_normalization().inv_scale.array() == 1.0).all());
  }
}

TEST_CASE("load_into resets Adam's moments: a model trained before the load then trains as a freshly loaded one",
          "[constraint]") {
  dial::Generator gen(53);
  const BetaConstraintConfig config = small_beta_config();
  BetaConstraint source(3, config, gen);
  train_a_little(source, gen);
  const std::string path = temp_path("adam_reset.dialparm");
  source.save(path);
  BetaConstraint fresh = BetaConstraint::load(path);
  BetaConstraint trained(3, config, gen);
  train_a_little(trained, gen);  // non-zero first and second moments, three Adam steps taken
  trained.load_into(path);
  REQUIRE(trained.parameters() == fresh.parameters());
  const Matrix expert = uniform_rows(gen, 20, 3), nominal = uniform_rows(gen, 30, 3);
  const auto views = views_of({10, 20});
  for (int step = 0; step < 2; ++step) {
    INFO("step " << step);
    const auto a = fresh.inverse_step(expert, nominal, views, 0.4);
    const auto b = trained.inverse_step(expert, nominal, views, 0.4);
    CHECK(a.loss == b.loss);
    CHECK(trained.parameters() == fresh.parameters());
  }
}

TEST_CASE("LogisticConstraint: accumulate_prior_gradient is regularizer_weight * mean(1 - zeta), gradient included",
          "[constraint]") {
  // ICRL's regulariser on one batch: penalty = regularizer_weight * mean_i (1 - zeta_i); the buffer receives the
  // gradient of -penalty (the objective apply_gradient ascends), checked by central differences.
  dial::Generator gen(59);
  LogisticConstraint model(3, small_logistic_config(), gen);
  perturb(model, 0.3, 8);
  const Matrix rows = uniform_rows(gen, 17, 3);
  const auto objective = [&](const LogisticConstraint& m) {
    Vector zeta(rows.rows());
    m.feasibility(rows, 0.5, zeta);
    return -m.config().regularizer_weight * (1.0 - zeta.array()).mean();
  };
  model.zero_gradient();
  const double penalty = model.accumulate_prior_gradient(rows);
  CHECK(penalty == Approx(-objective(model)).epsilon(1e-12));
  CHECK(penalty > 0.0);
  check_against_central_differences(model, model.gradient(), objective);
  CHECK(model.accumulate_prior_gradient(Matrix(0, 3)) == 0.0);
}

TEST_CASE("LogisticConstraint::logits checks its output size and gives the logit of zeta", "[constraint]") {
  dial::Generator gen(61);
  LogisticConstraint model(3, small_logistic_config(), gen);
  const Matrix rows = uniform_rows(gen, 6, 3);
  Vector short_out(5), z(6), zeta(6);
  CHECK_THROWS_AS(model.logits(rows, short_out), dial::DimensionError);
  model.logits(rows, z);
  model.feasibility(rows, 0.5, zeta);
  for (Index i = 0; i < 6; ++i) CHECK(z(i) == Approx(std::log(zeta(i) / (1.0 - zeta(i)))).epsilon(1e-12));
}
