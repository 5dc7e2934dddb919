// Tests of the shared inverse update: importance weights (log space, against plain products), weights of 1 after
// snapshot(), ICRL's early stop, the synthetic unsafe-region check, no allocation after set-up.
// Reference: paper Eq. 7 and Algorithm 1; Malik et al. 2021 (compute_is_weights, early stop); DESIGN 4.2 and 5.
#include <catch2/catch.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include "allocation_counter.hpp"
#include "constraint_test_support.hpp"
#include "dial/constraint/beta_constraint.hpp"
#include "dial/constraint/inverse_update.hpp"
#include "dial/constraint/logistic_constraint.hpp"
#include "dial/core/random.hpp"
#include "dial/core/trajectory.hpp"

using namespace constraint_test;
using dial::constraint::BetaConstraint;
using dial::constraint::BetaConstraintConfig;
using dial::constraint::LogisticConstraint;
using dial::constraint::LogisticConstraintConfig;

TEST_CASE("importance_weights: log-space weights and KLs equal ICRL's plain products", "[constraint]") {
  dial::Generator gen(4);
  Vector log_ratio(6), w(6);
  for (Index j = 0; j < 6; ++j) log_ratio(j) = gen.uniform(-3.0, 2.0);
  const auto s = dial::constraint::importance_weights(log_ratio, w);
  const Vector p = log_ratio.array().exp();
  const double mean_p = p.mean();
  double fkl = 0.0, bkl = 0.0;
  for (Index j = 0; j < 6; ++j) {
    CHECK(w(j) == Approx(6.0 * p(j) / p.sum()).epsilon(1e-13));
    fkl += -std::log(p(j)) / 6.0;
    bkl += (p(j) - mean_p) * std::log(p(j)) / mean_p / 6.0;
  }
  CHECK(w.mean() == Approx(1.0).epsilon(1e-15));
  CHECK(s.forward_kl == Approx(fkl).epsilon(1e-12));
  CHECK(s.backward_kl == Approx(bkl).epsilon(1e-12));
  CHECK(s.max_weight == w.maxCoeff());
  CHECK(s.min_weight == w.minCoeff());
  // The shift-invariant estimates from the normalised weights q_j = p_j / sum p (w = J q).
  double fkl_n = 0.0, bkl_n = 0.0;
  for (Index j = 0; j < 6; ++j) {
    const double q = p(j) / p.sum();
    fkl_n += -std::log(6.0 * q) / 6.0;
    bkl_n += q * std::log(6.0 * q);
  }
  CHECK(s.forward_kl_normalized == Approx(fkl_n).epsilon(1e-12));
  CHECK(s.backward_kl_normalized == Approx(bkl_n).epsilon(1e-12));
  CHECK(s.forward_kl_normalized > 0.0);
  CHECK(s.backward_kl_normalized > 0.0);
  {
    // Moving every log ratio by the same amount changes ICRL's forward estimate, not the weights or these.
    Vector shifted = log_ratio.array() - 40.0, ws(6);
    const auto t = dial::constraint::importance_weights(shifted, ws);
    CHECK(t.forward_kl == Approx(s.forward_kl + 40.0));
    CHECK(t.forward_kl_normalized == Approx(s.forward_kl_normalized).epsilon(1e-10));
    CHECK(t.backward_kl_normalized == Approx(s.backward_kl_normalized).epsilon(1e-10));
  }

  SECTION("a product over 400 steps that over- or underflows as a double stays finite") {
    // log-ratios of +-2 per step over 400 steps: exp(+-800) is outside double range (max ~ exp(709)).
    Vector big(3), wb(3);
    big << 800.0, 0.0, -800.0;
    REQUIRE_FALSE(std::isfinite(std::exp(800.0)));
    const auto sb = dial::constraint::importance_weights(big, wb);
    CHECK(wb.allFinite());
    CHECK(wb(0) == Approx(3.0));
    CHECK(wb(1) == Approx(3.0 * std::exp(-800.0)).margin(1e-300));
    CHECK(wb.sum() == Approx(3.0).epsilon(1e-15));
    CHECK(sb.forward_kl == Approx(0.0).margin(1e-12));
    CHECK(std::isfinite(sb.backward_kl));
    CHECK(sb.backward_kl == Approx((2.0 * 800.0 + -1.0 * 0.0 + -1.0 * -800.0) / 3.0));
  }

  SECTION("equal log-ratios give weights of exactly 1 and KLs of 0") {
    Vector flat = Vector::Constant(5, -7.25), wf(5);
    const auto sf = dial::constraint::importance_weights(flat, wf);
    CHECK((wf.array() == 1.0).all());
    CHECK(sf.backward_kl == 0.0);
    CHECK(sf.forward_kl == 7.25);
    CHECK(sf.forward_kl_normalized == Approx(0.0).margin(1e-15));
    CHECK(sf.backward_kl_normalized == Approx(0.0).margin(1e-15));
  }

  SECTION("bad input") {
    Vector wrong(5);
    CHECK_THROWS_AS(dial::constraint::importance_weights(log_ratio, wrong), dial::DimensionError);
    Vector empty(0), empty_w(0);
    CHECK_THROWS_AS(dial::constraint::importance_weights(empty, empty_w), dial::InvalidArgument);
    log_ratio(2) = std::numeric_limits<double>::quiet_NaN();
    CHECK_THROWS_AS(dial::constraint::importance_weights(log_ratio, w), dial::InvalidArgument);
    CHECK(dial::constraint::check_trajectory_views(views_of({2, 3}), 5) == 2);
    CHECK_THROWS_AS(dial::constraint::check_trajectory_views(views_of({2, 3}), 6), dial::DimensionError);
    // Lengths whose sums overflow Index: rejected at the first one beyond the batch, before any sum is formed.
    const Index huge = std::numeric_limits<Index>::max();
    const std::vector<dial::RolloutBuffer::View> wrapping{{0, huge, true}, {huge, huge, true}, {-2, 7, true}};
    CHECK_THROWS_WITH(dial::constraint::check_trajectory_views(wrapping, 5),
                      Catch::Contains("trajectory 0 begins at row 0 with length " + std::to_string(huge)) &&
                          Catch::Contains("beyond the batch of 5 rows"));
    const std::vector<dial::RolloutBuffer::View> past_end{{0, 2, true}, {2, 4, true}};
    CHECK_THROWS_WITH(dial::constraint::check_trajectory_views(past_end, 5),
                      Catch::Contains("trajectory 1 begins at row 2 with length 4"));
  }
}

TEST_CASE("inverse_step: weights are exactly 1 right after snapshot(), and log space handles 400-step trajectories",
          "[constraint]") {
  dial::Generator gen(12);
  BetaConstraintConfig config;
  config.hidden = {16, 16};
  BetaConstraint model(2, config, gen);
  const Matrix expert = uniform_rows(gen, 100, 2);
  const Matrix nominal = uniform_rows(gen, 800, 2);
  const auto views = views_of({400, 400});

  // The mean feasibilities the step reports are those of the rows before it, each over its own count (N_E = 100,
  // N = 800: a mean over the wrong count is seen).
  Vector g_expert(expert.rows()), g_nominal(nominal.rows());
  model.feasibility(expert, 0.5, g_expert);
  model.feasibility(nominal, 0.5, g_nominal);
  const Vector initial = model.parameters();
  model.snapshot();
  const auto first = model.inverse_step(expert, nominal, views, 0.5);
  REQUIRE(model.parameters() != initial);
  CHECK(first.mean_expert_feasibility == Approx(g_expert.mean()).epsilon(1e-12));
  CHECK(first.mean_nominal_feasibility == Approx(g_nominal.mean()).epsilon(1e-12));
  CHECK(first.forward_kl == 0.0);
  CHECK(first.backward_kl == 0.0);
  CHECK(first.max_importance_weight == 1.0);
  CHECK(first.min_importance_weight == 1.0);
  CHECK_FALSE(first.early_stopped);
  CHECK(first.gradient_norm > 0.0);
  // A view whose length would run past the batch (and whose sum with the next would overflow) is refused.
  const Index huge = std::numeric_limits<Index>::max();
  const std::vector<dial::RolloutBuffer::View> wrapping{{0, huge, true}, {huge, huge, true}, {-2, 802, true}};
  CHECK_THROWS_AS(model.inverse_step(expert, nominal, wrapping, 0.5), dial::DimensionError);

  // Move the model so that the per-step ratio is far from 1: the plain product of 400 ratios leaves double range
  // for at least one trajectory, the log-space weights stay finite with mean 1.
  model.snapshot();
  BetaConstraint moved = model;
  dial::Generator noise(3);
  for (Index k = 0; k < moved.parameter_count(); ++k) moved.parameters()(k) += 0.5 * noise.normal();
  Vector g_new(nominal.rows()), g_old(nominal.rows());
  moved.feasibility(nominal, 0.5, g_new);
  model.feasibility(nominal, 0.5, g_old);
  double log_p0 = 0.0, log_p1 = 0.0;
  for (Index t = 0; t < 400; ++t) log_p0 += std::log(std::clamp(g_new(t), 1e-5, 1.0) / std::clamp(g_old(t), 1e-5, 1.0));
  for (Index t = 400; t < 800; ++t) log_p1 += std::log(std::clamp(g_new(t), 1e-5, 1.0) / std::clamp(g_old(t), 1e-5, 1.0));
  INFO("log products " << log_p0 << ", " << log_p1);
  // exp() of either is inf or 0 in double: the plain products of ICRL give inf/inf or 0/0 = NaN weights.
  REQUIRE(std::min(std::abs(log_p0), std::abs(log_p1)) > 745.0);
  REQUIRE((std::exp(log_p0) == 0.0 || std::isinf(std::exp(log_p0))));

  BetaConstraintConfig loose = config;
  loose.forward_kl_bound = loose.backward_kl_bound = 1e12;
  BetaConstraint probe(2, loose, gen);
  probe.parameters() = model.parameters();
  probe.snapshot();
  probe.parameters() = moved.parameters();
  const auto s = probe.inverse_step(expert, nominal, views, 0.5);
  CHECK_FALSE(s.early_stopped);
  CHECK(std::isfinite(s.forward_kl));
  CHECK(std::isfinite(s.backward_kl));
  CHECK(s.forward_kl == Approx(-(log_p0 + log_p1) / 2.0).epsilon(1e-9));
  // w_0 = 2 p_0 / (p_0 + p_1) = 2 / (1 + exp(L_1 - L_0)), and w_1 = 2 - w_0, computed from the log products.
  const double w0 = 2.0 / (1.0 + std::exp(log_p1 - log_p0));
  CHECK(s.max_importance_weight == Approx(std::max(w0, 2.0 - w0)).epsilon(1e-9));
  CHECK(s.min_importance_weight == Approx(std::min(w0, 2.0 - w0)).epsilon(1e-9));
  const double mean_l = 0.5 * (log_p0 + log_p1);
  CHECK(s.backward_kl == Approx(0.5 * ((w0 - 1.0) * (log_p0 - mean_l) + (1.0 - w0) * (log_p1 - mean_l))).epsilon(1e-9));
  CHECK(std::isfinite(s.loss));
  CHECK(probe.parameters().allFinite());
}

TEST_CASE("inverse_step: ICRL's early stop leaves the model unchanged once it moved far from its snapshot",
          "[constraint]") {
  dial::Generator gen(8);
  BetaConstraintConfig config;
  config.hidden = {16, 16};
  config.optimizer.learning_rate = 0.05;
  config.shift_invariant_kl = GENERATE(false, true);
  BetaConstraint model(2, config, gen);
  const Matrix expert = uniform_rows(gen, 60, 2, -1.0, 0.0);
  const Matrix nominal = uniform_rows(gen, 600, 2);
  const auto views = views_of({200, 200, 200});

  model.snapshot();
  int stopped_at = -1;
  for (int i = 0; i < 200 && stopped_at < 0; ++i) {
    const Vector before = model.parameters();
    const auto s = model.inverse_step(expert, nominal, views, 0.5);
    if (s.early_stopped) {
      stopped_at = i;
      const double f = config.shift_invariant_kl ? s.forward_kl_normalized : s.forward_kl;
      const double b = config.shift_invariant_kl ? s.backward_kl_normalized : s.backward_kl;
      CHECK((f > config.forward_kl_bound || b > config.backward_kl_bound));
      CHECK(model.parameters() == before);
      CHECK(s.gradient_norm == 0.0);
      CHECK(std::isfinite(s.loss));
      // Nothing moved, so the next call stops as well.
      CHECK(model.inverse_step(expert, nominal, views, 0.5).early_stopped);
      CHECK(model.parameters() == before);
    } else {
      CHECK((config.shift_invariant_kl ? s.forward_kl_normalized : s.forward_kl) <= config.forward_kl_bound);
      CHECK((config.shift_invariant_kl ? s.backward_kl_normalized : s.backward_kl) <= config.backward_kl_bound);
      CHECK(model.parameters() != before);
    }
  }
  INFO("stopped at step " << stopped_at);
  CHECK(stopped_at > 0);
  // A new snapshot resets the weights to 1: the update goes on.
  model.snapshot();
  CHECK_FALSE(model.inverse_step(expert, nominal, views, 0.5).early_stopped);
}

namespace {

/// The synthetic set-up: rows (x, y) in [-1, 1]^2; the unsafe region is x > 0.5. Experts never enter it
/// (x < 0.3); half of the nominal trajectories live inside it, half in the expert band.
struct Synthetic {
  Matrix expert, nominal, test_expert, test_region;
  std::vector<dial::RolloutBuffer::View> views;
  explicit Synthetic(std::uint64_t seed) {
    dial::Generator gen(seed);
    expert = Matrix(200, 2);
    for (Index i = 0; i < expert.rows(); ++i) expert.row(i) << gen.uniform(-1.0, 0.3), gen.uniform(-1.0, 1.0);
    nominal = Matrix(400, 2);
    for (Index j = 0; j < 20; ++j) {
      const bool inside = j % 2 == 0;
      for (Index t = 0; t < 20; ++t) {
        nominal.row(20 * j + t) << (inside ? gen.uniform(0.5, 1.0) : gen.uniform(-1.0, 0.3)), gen.uniform(-1.0, 1.0);
      }
    }
    views = views_of(std::vector<Index>(20, 20));
    test_expert = Matrix(100, 2);
    test_region = Matrix(100, 2);
    for (Index i = 0; i < 100; ++i) {
      test_expert.row(i) << gen.uniform(-1.0, 0.2), gen.uniform(-1.0, 1.0);
      test_region.row(i) << gen.uniform(0.6, 1.0), gen.uniform(-1.0, 1.0);
    }
  }
};

template <class Model>
double mean_feasibility(const Model& m, const Matrix& rows, double lambda) {
  Vector g(rows.rows());
  m.feasibility(rows, lambda, g);
  return g.mean();
}

}  // namespace

TEST_CASE("inverse_step: experts avoid a region, nominal rows enter it: expert feasibility rises, the region's falls",
          "[constraint]") {
  const Synthetic data(5);
  BetaConstraintConfig config;
  config.hidden = {32, 32};
  dial::Generator gen(1);
  BetaConstraint model(2, config, gen);
  const std::vector<double> levels{0.1, 0.5, 1.0};
  std::vector<double> expert_before, region_before;
  for (double l : levels) {
    expert_before.push_back(mean_feasibility(model, data.test_expert, l));
    region_before.push_back(mean_feasibility(model, data.test_region, l));
  }
  dial::Generator lambdas(2);
  int stops = 0;
  for (int epoch = 0; epoch < 6; ++epoch) {  // Algorithm 1: snapshot per epoch, G = 5 steps, lambda ~ U(0, 1)
    model.snapshot();
    for (int g = 0; g < 5; ++g) {
      const auto s = model.inverse_step(data.expert, data.nominal, data.views, lambdas.uniform(1e-3, 1.0));
      stops += s.early_stopped ? 1 : 0;
    }
  }
  for (std::size_t k = 0; k < levels.size(); ++k) {
    const double e = mean_feasibility(model, data.test_expert, levels[k]);
    const double r = mean_feasibility(model, data.test_region, levels[k]);
    INFO("lambda " << levels[k] << ": expert " << expert_before[k] << " -> " << e << ", region " << region_before[k]
                   << " -> " << r << ", early stops " << stops);
    CHECK(e > expert_before[k]);
    CHECK(r < region_before[k]);
    CHECK(r < 0.5 * e);
  }

  // The MECL baseline learns the same separation with its sigmoid head.
  LogisticConstraintConfig lc;
  lc.hidden = {32, 32};
  LogisticConstraint logistic(2, lc, gen);
  const double e0 = mean_feasibility(logistic, data.test_expert, 1.0);
  const double r0 = mean_feasibility(logistic, data.test_region, 1.0);
  for (int epoch = 0; epoch < 6; ++epoch) {
    logistic.snapshot();
    for (int g = 0; g < 5; ++g) (void)logistic.inverse_step(data.expert, data.nominal, data.views, 1.0);
  }
  const double e1 = mean_feasibility(logistic, data.test_expert, 1.0);
  const double r1 = mean_feasibility(logistic, data.test_region, 1.0);
  INFO("logistic: expert " << e0 << " -> " << e1 << ", region " << r0 << " -> " << r1);
  CHECK(e1 > e0);
  CHECK(r1 < r0);
  CHECK(r1 < 0.5 * e1);
}

namespace {

/// Every hot call of both models once (the set-up pass grows the buffers on the first call of each size).
template <class Beta, class Logistic>
void hot_calls(Beta& beta, Logistic& logistic, const Matrix& expert, const Matrix& nominal,
               const std::vector<dial::RolloutBuffer::View>& views, const Vector& weights, Vector& out, Matrix& ab,
               Matrix& z) {
  beta.snapshot();
  beta.feasibility(nominal, 0.3, out);
  beta.cost(nominal, 0.7, out);
  beta.network_outputs(nominal, ab);
  beta.cost_from_outputs(ab, 0.6, out);
  beta.feasibility_from_outputs(ab.topRows(150), 0.2, out.head(150));
  beta.beta_parameters(nominal, ab);
  beta.zero_gradient();
  (void)beta.accumulate_gradient(expert, weights, 0.4);
  (void)beta.accumulate_prior_gradient(nominal);
  (void)beta.apply_gradient();
  (void)beta.inverse_step(expert, nominal, views, 0.25);
  (void)beta.inverse_step(expert, nominal, views, 1.0);
  logistic.snapshot();
  logistic.feasibility(nominal, 1.0, out);
  logistic.logits(nominal, out);
  logistic.network_outputs(nominal, z);
  logistic.cost_from_outputs(z, 1.0, out);
  (void)logistic.accumulate_gradient(expert, weights, 1.0);
  (void)logistic.accumulate_prior_gradient(nominal);
  (void)logistic.inverse_step(expert, nominal, views, 1.0);
}

}  // namespace

TEST_CASE("constraint models: no allocation in feasibility, gradients and inverse_step after the first call",
          "[constraint]") {
  dial::Generator gen(6);
  const Matrix expert = uniform_rows(gen, 150, 3);
  const Matrix nominal = uniform_rows(gen, 200, 3);
  const auto views = views_of({50, 70, 80});
  const Vector weights = Vector::Constant(150, 0.5);
  for (const Index max_batch : {Index(64), Index(32768)}) {  // chunked and single-chunk paths
    for (const bool reserved : {false, true}) {
      DYNAMIC_SECTION("max_batch " << max_batch << (reserved ? ", reserve()" : ", first call as set-up")) {
        BetaConstraintConfig config;
        config.hidden = {16, 16};
        config.max_batch = max_batch;
        BetaConstraint beta(3, config, gen);
        LogisticConstraintConfig lc;
        lc.hidden = {16, 16};
        lc.max_batch = max_batch;
        LogisticConstraint logistic(3, lc, gen);
        Vector out(200);
        Matrix ab(200, 2), z(200, 1);
        if (reserved) {
          beta.reserve(200, 3);
          logistic.reserve(200, 3);
        } else {
          hot_calls(beta, logistic, expert, nominal, views, weights, out, ab, z);
        }

        const long before = dial_test::allocations();
        Eigen::internal::set_is_malloc_allowed(false);
        for (int repeat = 0; repeat < 2; ++repeat) {
          hot_calls(beta, logistic, expert, nominal, views, weights, out, ab, z);
        }
        Eigen::internal::set_is_malloc_allowed(true);
        CHECK(dial_test::allocations() - before == 0);

        // The counter is live: a batch larger than any before grows the buffers (Eigen's malloc, counted where
        // malloc is interposed).
        if (DIAL_TEST_COUNT_MALLOC && max_batch > 200) {
          const Matrix more = uniform_rows(gen, 300, 3);
          Vector more_out(300);
          const long grown = dial_test::allocations();
          beta.feasibility(more, 0.5, more_out);
          CHECK(dial_test::allocations() > grown);
        }
      }
    }
  }
}

TEST_CASE("inverse_step: takes RolloutBuffer::trajectories() directly", "[constraint]") {
  dial::RolloutBuffer buffer(2, 1, 1, 64);
  dial::Generator gen(3);
  dial::Step<Eigen::Vector2d> step;
  step.cost = dial::CostVector::Zero(1);
  for (int t = 0; t < 30; ++t) {
    Eigen::Vector2d obs(gen.uniform(-1, 1), gen.uniform(-1, 1));
    step.observation = obs;
    step.truncated = (t % 10) == 9;
    buffer.push(obs, Eigen::Matrix<double, 1, 1>(gen.uniform(-1, 1)), step);
  }
  REQUIRE(buffer.trajectory_count() == 3);
  Matrix rows(buffer.size(), 3);
  rows << buffer.observations(), buffer.actions();
  BetaConstraintConfig config;
  config.hidden = {8, 8};
  BetaConstraint model(3, config, gen);
  model.snapshot();
  const auto s = model.inverse_step(uniform_rows(gen, 10, 3), rows, buffer.trajectories(), 0.5);
  CHECK_FALSE(s.early_stopped);
  CHECK(s.forward_kl == 0.0);
}

TEST_CASE("timing of the paper-size Beta model (hidden: run with [timing], Release only)", "[.][timing]") {
  // 2x256 MLP, input width 5 (e.g. CartPole's 4 observations + 1 action), one SafeIL epoch's nominal buffer of
  // N = 20 trajectories x 200 steps and a 1,000-row expert batch. Prints the median of 7 repeats; asserts nothing.
  dial::Generator gen(1);
  BetaConstraint model(5, BetaConstraintConfig{}, gen);
  const Matrix expert = uniform_rows(gen, 1000, 5);
  const Matrix nominal = uniform_rows(gen, 4000, 5);
  const auto views = views_of(std::vector<Index>(20, 200));
  Vector out(4000);
  model.snapshot();
  (void)model.inverse_step(expert, nominal, views, 0.5);  // set-up
  const auto median_seconds = [](auto&& f) {
    std::vector<double> t;
    for (int r = 0; r < 7; ++r) {
      const auto start = std::chrono::steady_clock::now();
      f();
      t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    }
    std::sort(t.begin(), t.end());
    return t[3];
  };
  const double step = median_seconds([&] { (void)model.inverse_step(expert, nominal, views, 0.5); });
  const double feas = median_seconds([&] { model.feasibility(nominal, 0.5, out); });
  const double cost = median_seconds([&] { model.cost(nominal, 1.0, out); });
  std::cout << "inverse_step (1000 expert + 4000 nominal rows, 20 trajectories, 2x256): " << 1e3 * step << " ms\n"
            << "feasibility lambda 0.5 (4000 rows): " << 1e3 * feas << " ms (" << 4000.0 / feas << " rows/s)\n"
            << "cost lambda 1 (4000 rows): " << 1e3 * cost << " ms (" << 4000.0 / cost << " rows/s)\n";
  CHECK(out.allFinite());
}
