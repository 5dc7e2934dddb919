// Tests of include/dial/algorithms: the safety statistic and budgets by hand, row normalisation, the risk-level
// search, configuration errors, and SafeIL / SafeTL / the TASE expert run for a few epochs on a tiny BasicNav,
// seeded and bit-identical across two runs (and different for another seed).
#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "dial/algorithms/experts.hpp"
#include "dial/algorithms/presets.hpp"
#include "dial/algorithms/safe_il.hpp"
#include "dial/algorithms/safe_tl.hpp"
#include "dial/constraint/beta_constraint.hpp"
#include "dial/core/error.hpp"
#include "dial/envs/basic_nav.hpp"
#include "allocation_counter.hpp"
#include "tiny_basic_nav.hpp"

namespace {

using dial::Index;
using dial::Matrix;
using dial::Vector;
namespace alg = dial::algorithms;

using dial_test::hand_demonstrations;
using dial_test::tiny_nav;

/// A noisy policy that heads for the goal straight through the hazard: its episodes' cost-returns vary.
struct ThroughHazardPolicy {
  [[nodiscard]] Index observation_dim() const { return 2; }
  [[nodiscard]] Index action_dim() const { return 2; }
  void act(dial::VectorCRef, dial::Generator& gen, dial::VectorRef out) const {
    out(0) = 1.0 + 0.8 * gen.normal();
    out(1) = 1.0 + 0.8 * gen.normal();
  }
  void act_deterministic(dial::VectorCRef, dial::VectorRef out) const { out.setOnes(); }
  [[nodiscard]] double log_prob(dial::VectorCRef, dial::VectorCRef) const { return 0.0; }
  void log_prob(dial::MatrixCRef, dial::MatrixCRef, dial::VectorRef out) const { out.setZero(); }
};
static_assert(dial::Policy<ThroughHazardPolicy>);

/// Small networks: the schedule and the determinism are what is tested, not the learning.
template <class Config>
void shrink(Config& c) {
  c.policy.hidden = {16, 16};
  c.value.hidden = {16, 16};
  c.trajectories_per_epoch = 3;
  c.ppo.minibatch_size = 30;
}

alg::SafeILConfig tiny_il_config() {
  alg::SafeILConfig c;
  shrink(c);
  c.total_steps = 2 * 3 * 40;  // two epochs
  c.gradient_steps = 3;
  c.expert_trajectories_per_step = 2;
  c.budget = 1.0;
  c.constraint.hidden = {16, 16};
  c.tase.entropy_coef = 0.1;
  c.tase.trust_region = 5.0;
  return c;
}

template <class Learner>
std::vector<double> parameters_of(const Learner& l) {
  const auto& p = l.policy().parameters();
  return std::vector<double>(p.data(), p.data() + p.size());
}

}  // namespace

TEST_CASE("safety_statistic: undiscounted cost-return with cut trajectories extrapolated", "[algorithms]") {
  dial::RolloutBuffer b(1, 1, 1, 10);
  dial::Step<Vector> s;
  s.observation = Vector::Zero(1);
  s.cost = dial::CostVector::Zero(1);
  const Vector o = Vector::Zero(1), a = Vector::Zero(1);
  // Trajectory 1: 3 steps, terminated. Trajectory 2: 2 steps, cut by the rollout.
  for (int t = 0; t < 3; ++t) {
    s.terminated = t == 2;
    b.push(o, a, s);
  }
  s.terminated = false;
  b.push(o, a, s);
  b.push(o, a, s);
  b.cut_trajectory();
  Vector c(5);
  c << 1.0, 0.0, 2.0, 0.5, 0.25;
  const Index T = 4;
  // (1 + 0 + 2) + (0.5 + 0.25) * 4 / 2 = 3 + 1.5, over two trajectories.
  CHECK(alg::safety_statistic(alg::SafetyStatistic::cost_return, b, c, 0.9, T) == Approx(2.25).epsilon(1e-15));
  CHECK(alg::safety_statistic(alg::SafetyStatistic::normalized_discounted, b, c, 0.9, T) ==
        Approx(dial::rl::normalized_discounted_cost(b, c, 0.9, T)).epsilon(1e-15));
  CHECK(alg::safety_budget(alg::SafetyStatistic::cost_return, 5.0, 0.99, 400) == 5.0);
  CHECK(alg::safety_budget(alg::SafetyStatistic::normalized_discounted, 5.0, 0.99, 400) ==
        Approx(0.01 * 5.0 / (1.0 - std::pow(0.99, 400))).epsilon(1e-14));
  CHECK_THROWS_AS(alg::safety_statistic(alg::SafetyStatistic::cost_return, b, Vector::Zero(4), 0.9, T),
                  dial::DimensionError);
}

TEST_CASE("RowNormalization: fit on reference rows, apply with clipping", "[algorithms]") {
  Matrix rows(4, 2);
  rows << 0, 10, 2, 10, 4, 10, 6, 10;
  alg::RowNormalization n;
  n.fit(rows);
  CHECK(n.mean(0) == Approx(3.0));
  CHECK(n.mean(1) == Approx(10.0));
  CHECK(n.scale(0) == Approx(std::sqrt(5.0 + 1e-8) + 1e-3));
  CHECK(n.scale(1) == Approx(1e-4 + 1e-3).epsilon(1e-6));  // constant column: sqrt(1e-8) + 1e-3
  Matrix x(1, 2);
  x << 3.0 + n.scale(0), 11.0;
  n.apply(x);
  CHECK(x(0, 0) == Approx(1.0));
  CHECK(x(0, 1) == n.clip);  // (11 - 10) / 1.1e-3 is clipped
  REQUIRE(n.clip == 10.0);
  Matrix low(1, 2);
  low << -1000.0, 10.0;
  n.apply(low);
  CHECK(low(0, 0) == -10.0);  // (-1000 - 3) / 2.24 is clipped from below
  CHECK(low(0, 1) == 0.0);
  Matrix bad(1, 3);
  CHECK_THROWS_AS(n.apply(bad), dial::DimensionError);
  Matrix nan_rows = rows;
  nan_rows(1, 1) = std::nan("");
  CHECK_THROWS_AS(n.fit(nan_rows), dial::Error);
}

TEST_CASE("quantile and the learned-cost budgets against hand-computed values", "[algorithms]") {
  Vector scratch;
  Vector v(5);
  v << 0.9, 0.1, 0.5, 0.3, 0.7;  // sorted: 0.1 0.3 0.5 0.7 0.9
  CHECK(alg::quantile(v, 0.0, scratch) == Approx(0.1));
  CHECK(alg::quantile(v, 1.0, scratch) == Approx(0.9));
  CHECK(alg::quantile(v, 0.5, scratch) == Approx(0.5));
  CHECK(alg::quantile(v, 0.9, scratch) == Approx(0.7 + 0.6 * 0.2));  // position 3.6 between 0.7 and 0.9
  CHECK(alg::quantile(v, 0.125, scratch) == Approx(0.1 + 0.5 * 0.2));
  CHECK(v(0) == 0.9);  // the input is not reordered
  // Against a full sort on a larger random set (the interpolation rule of numpy's default "linear").
  dial::Generator gen(4);
  Vector r(101);
  for (Index i = 0; i < r.size(); ++i) r(i) = gen.uniform();
  std::vector<double> sorted(r.data(), r.data() + r.size());
  std::sort(sorted.begin(), sorted.end());
  for (double q : {0.0, 0.05, 0.37, 0.9, 0.999, 1.0}) {
    const double pos = q * 100.0;
    const auto lo = static_cast<std::size_t>(std::floor(pos));
    const double expected = lo + 1 < sorted.size() ? sorted[lo] + (pos - lo) * (sorted[lo + 1] - sorted[lo]) : sorted[lo];
    CHECK(alg::quantile(r, q, scratch) == Approx(expected).epsilon(1e-14));
  }
  // Many small sizes (n >= 4): the upper order statistic next to the lower one must be the next in sorted order.
  for (Index n = 4; n <= 40; ++n) {
    for (int rep = 0; rep < 4; ++rep) {
      Vector x(n);
      for (Index i = 0; i < n; ++i) x(i) = gen.uniform();
      std::vector<double> s(x.data(), x.data() + n);
      std::sort(s.begin(), s.end());
      for (double q : {0.1, 0.25, 0.5, 0.75, 0.9}) {
        const double pos = q * static_cast<double>(n - 1);
        const auto lo = static_cast<std::size_t>(std::floor(pos));
        const double expected = lo + 1 < s.size() ? s[lo] + (pos - lo) * (s[lo + 1] - s[lo]) : s[lo];
        INFO("n " << n << ", q " << q);
        CHECK(alg::quantile(x, q, scratch) == Approx(expected).epsilon(1e-12));
      }
    }
  }
  Vector four(4);
  four << 0.356204006, 0.919373237, 0.322694702, 0.339890444;  // sorted: 0.3227 0.3399 0.3562 0.9194
  CHECK(alg::quantile(four, 0.5, scratch) == Approx(0.5 * (0.339890444 + 0.356204006)).epsilon(1e-14));
  CHECK(alg::quantile(four, 0.5, scratch) == Approx(0.348047225));
  CHECK_THROWS_WITH(alg::quantile(v, 1.5, scratch), Catch::Contains("1.5"));
  CHECK_THROWS_AS(alg::quantile(Vector(0), 0.5, scratch), dial::Error);

  Vector c(4);
  c << 0.2, 0.6, 0.8, 1.0;
  Vector a = c;
  alg::apply_learned_budget(alg::LearnedBudget::absolute, 0.5, 0.6, a);
  CHECK(a == c);
  alg::apply_learned_budget(alg::LearnedBudget::expert_relative, 0.5, 0.6, a);
  CHECK(a(0) == Approx(-0.3));
  CHECK(a(3) == Approx(0.5));
  a = c;
  alg::apply_learned_budget(alg::LearnedBudget::expert_quantile, 0.5, 0.6, a);
  CHECK(a(0) == 0.0);  // cheaper than the experts' quantile: free
  CHECK(a(1) == 0.0);
  CHECK(a(2) == Approx(0.5));  // (0.8 - 0.6) / (1 - 0.6)
  CHECK(a(3) == Approx(1.0));
  CHECK(std::string(alg::to_string(alg::LearnedBudget::expert_quantile)) == "expert_quantile");

  alg::SafeILConfig il;
  il.expert_quantile = 1.0;
  CHECK_THROWS_WITH(il.validate(), Catch::Contains("expert_quantile"));
  alg::SafeTLConfig tl;
  tl.expert_quantile = -0.1;
  CHECK_THROWS_WITH(tl.validate(), Catch::Contains("expert_quantile"));
}

TEST_CASE("record_epoch: the returns are means over the finished episodes", "[algorithms]") {
  struct Episode {
    double reward_return, cost_return;
  };
  const std::vector<Episode> episodes{{1.0, 2.0}, {3.0, 4.0}};
  alg::Progress p;
  alg::record_epoch(p, 1, 80, 160, episodes, 80, std::chrono::steady_clock::now());
  CHECK(p.episodes == 2);
  CHECK(p.reward_return == 2.0);  // (1 + 3) / 2
  CHECK(p.cost_return == 3.0);    // (2 + 4) / 2
  CHECK_FALSE(p.done);
  alg::record_epoch(p, 2, 160, 160, std::vector<Episode>{}, 80, std::chrono::steady_clock::now());
  CHECK(p.cost_return == 0.0);
  CHECK(p.done);
}

TEST_CASE("constraint_activity counts inactive, below-expert and saturated epochs", "[algorithms]") {
  auto epoch = [](double damped_kappa, double learned_cost, double expert_cost) {
    alg::Progress p;
    p.damped_kappa = damped_kappa;
    p.learned_cost = learned_cost;
    p.expert_cost = expert_cost;
    return p;
  };
  // kappa~ 0 with a cheap batch; active and saturated; active, between; kappa~ 0 and saturated at 0.99 exactly.
  const std::vector<alg::Progress> h{epoch(0.0, 0.1, 0.4), epoch(3.0, 0.995, 0.4), epoch(1.5, 0.6, 0.4),
                                     epoch(0.0, 0.99, 0.4)};
  const auto a = alg::constraint_activity(h);
  CHECK(a.epochs == 4);
  CHECK(a.inactive == 2);
  CHECK(a.below_experts == 1);
  CHECK(a.saturated == 2);
  const auto b = alg::constraint_activity(h, 0.5);
  CHECK(b.saturated == 3);
  CHECK(alg::constraint_activity({}).epochs == 0);
  CHECK_THROWS_WITH(alg::constraint_activity(h, 0.0), Catch::Contains("got 0"));
  CHECK_THROWS_WITH(alg::constraint_activity(h, 1.5), Catch::Contains("got 1.5"));
  CHECK_THROWS_AS(alg::constraint_activity(h, std::nan("")), dial::InvalidArgument);
}

TEST_CASE("select_risk_level: best reward within the budget, else the lowest cost", "[algorithms]") {
  // RR and CR are not monotone along the grid, so the rule differs from "the last (or first) feasible one", "the
  // highest RR" and "the first one": the best RR within the budget (0.3) lies exactly at the budget, the highest
  // RR (0.5) is over it, and the last feasible candidate (0.9) is worse.
  const std::vector<double> grid{0.1, 0.3, 0.5, 0.9};
  auto table = [&grid](std::array<double, 4> rr, std::array<double, 4> cr) {
    return [&grid, rr, cr](double l) -> std::pair<double, double> {
      const auto k = static_cast<std::size_t>(std::find(grid.begin(), grid.end(), l) - grid.begin());
      REQUIRE(k < grid.size());
      return {rr[k], cr[k]};
    };
  };
  const std::array<double, 4> rr{10, 50, 90, 30};
  const std::array<double, 4> cr{0.5, 1.0, 1.5, 0.8};
  std::vector<double> asked;
  auto [best, all] = alg::select_risk_level(grid, 1.0, [&](double l) {
    asked.push_back(l);
    return table(rr, cr)(l);
  });
  CHECK(asked == grid);  // each candidate once, in grid order
  CHECK(best.risk_level == 0.3);
  CHECK(best.reward_return == 50);
  CHECK(best.cost_return == 1.0);
  REQUIRE(all.size() == 4);
  for (std::size_t k = 0; k < 4; ++k) {
    CHECK(all[k].risk_level == grid[k]);
    CHECK(all[k].reward_return == rr[k]);
    CHECK(all[k].cost_return == cr[k]);
  }
  // No candidate within the budget: the lowest CR (0.3), neither the first, the last nor the highest RR.
  const std::array<double, 4> cr_over{3.0, 0.5, 2.0, 0.7};
  auto [fallback, all2] = alg::select_risk_level(grid, 0.1, table(rr, cr_over));
  CHECK(fallback.risk_level == 0.3);
  CHECK(fallback.cost_return == 0.5);
  REQUIRE(all2.size() == 4);
  for (std::size_t k = 0; k < 4; ++k) {
    CHECK(all2[k].risk_level == grid[k]);
    CHECK(all2[k].reward_return == rr[k]);
    CHECK(all2[k].cost_return == cr_over[k]);
  }
  const std::array<double, 4> zero{0, 0, 0, 0};
  CHECK_THROWS_AS(alg::select_risk_level(std::vector<double>{}, 1.0, table(zero, zero)), dial::Error);
  CHECK_THROWS_AS(alg::select_risk_level(std::vector<double>{0.0}, 1.0, table(zero, zero)), dial::Error);
  CHECK_THROWS_AS(alg::select_risk_level(grid, -1.0, table(zero, zero)), dial::Error);
}

TEST_CASE("driver configurations reject bad values naming them", "[algorithms]") {
  auto il = tiny_il_config();
  il.budget = -1.0;
  CHECK_THROWS_WITH(il.validate(), Catch::Contains("budget"));
  il = tiny_il_config();
  il.gradient_steps = 0;
  CHECK_THROWS_WITH(il.validate(), Catch::Contains("gradient_steps"));
  il = tiny_il_config();
  il.total_steps = 0;
  CHECK_THROWS_WITH(il.validate(), Catch::Contains("total_steps") && Catch::Contains("got 0"));
  il = tiny_il_config();
  il.tase.trust_region = 0.0;
  CHECK_THROWS_WITH(il.validate(), Catch::Contains("delta"));

  alg::SafeTLConfig tl;
  tl.risk_level = 0.0;
  CHECK_THROWS_WITH(tl.validate(), Catch::Contains("lambda"));
  tl.risk_level = 1.5;
  CHECK_THROWS_WITH(tl.validate(), Catch::Contains("risk_level (lambda)") && Catch::Contains("got 1.5"));
  tl.risk_level = std::nan("");
  CHECK_THROWS_WITH(tl.validate(), Catch::Contains("risk_level (lambda)") && Catch::Contains("got nan"));

  const auto env = tiny_nav();
  CHECK_THROWS_AS(alg::SafeIL<dial::envs::BasicNav>(env, {}, tiny_il_config()), dial::Error);
  auto demos = hand_demonstrations(env, 2);
  demos[1].actions.conservativeResizeLike(Matrix::Zero(demos[1].actions.rows(), 3));  // new entries 0
  CHECK_THROWS_WITH(alg::SafeIL<dial::envs::BasicNav>(env, demos, tiny_il_config()),
                    Catch::Contains("SafeIL demonstration 1 actions"));
  CHECK_THROWS_AS(alg::check_demonstrations(demos, 2, 2, "d"), dial::DimensionError);
  CHECK_NOTHROW(alg::check_demonstrations({demos[0]}, 2, 2, "d"));
  // An empty set was accepted (every driver rejected it first, but the function is public).
  CHECK_THROWS_AS(alg::check_demonstrations({}, 2, 2, "SafeTL demonstration"), dial::InvalidArgument);
  CHECK_THROWS_WITH(alg::check_demonstrations({}, 2, 2, "SafeTL demonstration"),
                    Catch::Contains("SafeTL demonstration set is empty"));
  alg::SafeIL<dial::envs::BasicNav> not_started(env, hand_demonstrations(env, 2), tiny_il_config());
  CHECK_THROWS_WITH(not_started.step(), Catch::Contains("init"));

  // Enumerations cast from integers that name none of their values (they fell through every switch: rows left
  // unwritten, a budget not applied, the cost-return statistic in disguise).
  il = tiny_il_config();
  il.constraint_input = static_cast<alg::ConstraintInput>(7);
  CHECK_THROWS_WITH(il.validate(), Catch::Contains("SafeIL constraint_input is not a ConstraintInput") &&
                                       Catch::Contains("got 7"));
  il = tiny_il_config();
  il.safety_statistic = static_cast<alg::SafetyStatistic>(-1);
  CHECK_THROWS_WITH(il.validate(), Catch::Contains("SafeIL safety_statistic is not a SafetyStatistic"));
  il = tiny_il_config();
  il.learned_budget = static_cast<alg::LearnedBudget>(3);
  CHECK_THROWS_WITH(il.validate(), Catch::Contains("SafeIL learned_budget is not a LearnedBudget"));
  il = tiny_il_config();
  il.tase.safety_statistic = static_cast<alg::SafetyStatistic>(2);
  CHECK_THROWS_WITH(il.validate(), Catch::Contains("TASE safety_statistic"));
  tl = alg::SafeTLConfig{};
  tl.constraint_input = static_cast<alg::ConstraintInput>(3);
  CHECK_THROWS_WITH(tl.validate(), Catch::Contains("SafeTL constraint_input"));
  tl = alg::SafeTLConfig{};
  tl.safety_statistic = static_cast<alg::SafetyStatistic>(5);
  CHECK_THROWS_WITH(tl.validate(), Catch::Contains("SafeTL safety_statistic"));
  tl = alg::SafeTLConfig{};
  tl.learned_budget = static_cast<alg::LearnedBudget>(-2);
  CHECK_THROWS_WITH(tl.validate(), Catch::Contains("SafeTL learned_budget") && Catch::Contains("got -2"));
  alg::ExpertConfig expert;
  expert.safety_statistic = static_cast<alg::SafetyStatistic>(9);
  CHECK_THROWS_WITH(expert.validate(), Catch::Contains("Expert safety_statistic"));
  // (Named: g++ 12 -O3 reads a temporary config inside CHECK_NOTHROW as maybe-uninitialized.)
  const alg::SafeTLConfig default_tl;
  CHECK_NOTHROW(default_tl.validate());
  const alg::ExpertConfig default_expert;
  CHECK_NOTHROW(default_expert.validate());

  // m demonstrations x the longest one's steps, the expert rows one constraint step may draw: an unchecked
  // product (2^62 x 40 overflowed, then a negative resize), now checked with the storage cap of the rollouts.
  il = tiny_il_config();
  il.expert_trajectories_per_step = Index(1) << 62;
  alg::SafeIL<dial::envs::BasicNav> too_many(env, hand_demonstrations(env, 2), il);
  CHECK_THROWS_WITH(too_many.init(1), Catch::Contains("SafeIL expert_trajectories_per_step 4611686018427387904"));
  il.expert_trajectories_per_step = Index(1) << 40;  // no overflow, but far beyond 1 TiB of rows
  alg::SafeIL<dial::envs::BasicNav> too_large(env, hand_demonstrations(env, 2), il);
  CHECK_THROWS_AS(too_large.init(1), dial::InvalidArgument);
}

TEST_CASE("constraint rows of selected observation columns", "[algorithms]") {
  // Three steps of a 3-D observation and a 2-D action with recognisable entries: observation (10t, 10t+1, 10t+2),
  // action (100+t, 200+t), next observation = the next step's observation (+10).
  dial::RolloutBuffer buffer(3, 2, 1, 8);
  for (int t = 0; t < 3; ++t) {
    Vector obs(3);
    obs << 10.0 * t, 10.0 * t + 1, 10.0 * t + 2;
    Vector act(2);
    act << 100.0 + t, 200.0 + t;
    dial::Step<Vector> step;
    step.observation = obs.array() + 10.0;
    step.cost = dial::CostVector::Zero(1);
    step.truncated = t == 2;
    buffer.push(obs, act, step);
  }
  const std::vector<dial::Trajectory> trajectories{buffer.to_trajectory(0)};
  const std::vector<Index> columns{2, 0};  // any order, kept
  CHECK(alg::constraint_input_dim(alg::ConstraintInput::state_action, 3, 2, columns) == 4);
  CHECK(alg::constraint_input_dim(alg::ConstraintInput::next_state, 3, 2, columns) == 2);
  CHECK(alg::constraint_input_dim(alg::ConstraintInput::state, 3, 2, {}) == 3);

  Matrix expected_state_action(3, 4), expected_next(3, 2), expected_state(3, 2);
  for (int t = 0; t < 3; ++t) {
    expected_state_action.row(t) << 10.0 * t + 2, 10.0 * t, 100.0 + t, 200.0 + t;
    expected_next.row(t) << 10.0 * t + 12, 10.0 * t + 10;
    expected_state.row(t) << 10.0 * t + 2, 10.0 * t;
  }
  const std::pair<alg::ConstraintInput, const Matrix*> cases[] = {
      {alg::ConstraintInput::state_action, &expected_state_action},
      {alg::ConstraintInput::next_state, &expected_next},
      {alg::ConstraintInput::state, &expected_state}};
  for (const auto& [input, expected] : cases) {
    CAPTURE(alg::to_string(input));
    Matrix from_buffer;
    alg::constraint_rows(buffer, input, from_buffer, columns);
    CHECK(from_buffer == *expected);
    CHECK(alg::constraint_rows(trajectories, input, columns) == *expected);
    // All columns: the rows without selection.
    Matrix all;
    alg::constraint_rows(buffer, input, all);
    CHECK(all == alg::constraint_rows(trajectories, input, std::vector<Index>{0, 1, 2}));
  }
  CHECK_THROWS_WITH(alg::constraint_rows(trajectories, alg::ConstraintInput::state, std::vector<Index>{3}),
                    Catch::Contains("column 3 is outside the observation's [0, 3)"));
  CHECK_THROWS_WITH(alg::constraint_rows(trajectories, alg::ConstraintInput::state, std::vector<Index>{1, 1}),
                    Catch::Contains("column 1 is repeated"));
  CHECK_THROWS_WITH(alg::constraint_rows(trajectories, alg::ConstraintInput::state, std::vector<Index>{-1}),
                    Catch::Contains("column -1 is outside"));
}

TEST_CASE("SafeIL and SafeTL with a constraint on some observation columns", "[algorithms]") {
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  auto cfg = tiny_il_config();
  cfg.constraint_input = alg::ConstraintInput::next_state;
  cfg.constraint_columns = {1};  // y only
  auto run = [&] {
    alg::SafeIL<dial::envs::BasicNav> il(env, demos, cfg);
    il.init(5);
    while (!il.done()) (void)il.step();
    return il;
  };
  const auto a = run();
  const auto b = run();
  REQUIRE(a.constraint().input_dim() == 1);
  CHECK(a.constraint_normalization().dim() == 1);
  CHECK(parameters_of(a.learner()) == parameters_of(b.learner()));
  CHECK(std::isfinite(a.history().back().expert_feasibility));
  CHECK(std::isfinite(a.history().back().nominal_feasibility));
  // The normalisation was fitted on the experts' next y: its mean is theirs.
  const Matrix expert_y = alg::constraint_rows(demos, cfg.constraint_input);
  CHECK(a.constraint_normalization().mean(0) == Approx(expert_y.col(1).mean()).epsilon(1e-12));

  alg::SafeTLConfig tcfg;
  shrink(tcfg);
  tcfg.total_steps = 2 * 3 * 40;
  tcfg.risk_level = 0.3;
  tcfg.constraint_input = cfg.constraint_input;
  tcfg.constraint_columns = cfg.constraint_columns;
  alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint> tl(env, a.constraint(),
                                                                        a.constraint_normalization(), tcfg);
  // The experts' reference is the learned cost of their next y alone.
  Matrix rows = expert_y.col(1);
  a.constraint_normalization().apply(rows);
  Vector f(rows.rows());
  a.constraint().feasibility(rows, 0.3, f);
  CHECK(tl.set_demonstrations(demos) == Approx(1.0 - f.mean()).epsilon(1e-12));
  tl.init(2, &a.policy());
  const auto p = tl.step();
  CHECK(std::isfinite(p.learned_cost));

  // A policy or observation statistics of another learner: refused, leaving no half-initialised learner.
  dial::Generator other_gen(5);
  const Vector wide = 2.0 * env.action_high();
  const dial::nn::GaussianPolicy<float> other_box(env.observation_dim(), -wide, wide, other_gen, tcfg.policy);
  REQUIRE(other_box.parameter_count() == a.policy().parameter_count());
  CHECK_THROWS_WITH(tl.init(2, &other_box), Catch::Contains("SafeTL initial policy: its action box"));
  CHECK_THROWS_WITH(tl.step(), Catch::Contains("before init"));
  const dial::nn::GaussianPolicy<float> other_obs(3, env.action_low(), env.action_high(), other_gen, tcfg.policy);
  CHECK_THROWS_AS(tl.init(2, &other_obs), dial::DimensionError);
  const dial::rl::ObservationNormalizer other_stats(3);
  CHECK_THROWS_WITH(tl.init(2, &a.policy(), &other_stats), Catch::Contains("SafeTL initial observation statistics"));
  tl.init(2, &a.policy());
  const auto again = tl.step();
  CHECK(again.learned_cost == p.learned_cost);

  // Columns that do not fit: the constraint's width, the observation, repeats.
  auto wrong = tcfg;
  wrong.constraint_columns = {};
  CHECK_THROWS_AS((alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint>(
                      env, a.constraint(), a.constraint_normalization(), wrong)),
                  dial::DimensionError);
  wrong.constraint_columns = {2};
  CHECK_THROWS_WITH((alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint>(
                        env, a.constraint(), a.constraint_normalization(), wrong)),
                    Catch::Contains("SafeTL constraint_columns column 2 is outside the observation's [0, 2)"));
  auto bad = cfg;
  bad.constraint_columns = {0, 0};
  CHECK_THROWS_WITH(alg::SafeIL<dial::envs::BasicNav>(env, demos, bad),
                    Catch::Contains("SafeIL constraint_columns column 0 is repeated"));
  bad.constraint_columns = {7};
  CHECK_THROWS_WITH(alg::SafeIL<dial::envs::BasicNav>(env, demos, bad), Catch::Contains("column 7"));
}

namespace {
/// A constraint model whose inverse step takes no negative rows (a user's model of the four-argument kind).
struct FourArgumentConstraint : dial::constraint::BetaConstraint {
  using BetaConstraint::BetaConstraint;
  template <class Views>
  auto inverse_step(dial::MatrixCRef e, dial::MatrixCRef n, const Views& v, double lambda) {
    return BetaConstraint::inverse_step(e, n, v, lambda);
  }
};
static_assert(alg::LearnableConstraint<FourArgumentConstraint>);
static_assert(!alg::NegativeRowConstraint<FourArgumentConstraint>);
static_assert(alg::NegativeRowConstraint<dial::constraint::BetaConstraint>);
static_assert(alg::AveragableConstraint<dial::constraint::BetaConstraint>);
}  // namespace

TEST_CASE("SafeIL: negative rows away from the demonstrations", "[algorithms]") {
  using Il = alg::SafeIL<dial::envs::BasicNav>;
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  auto cfg = tiny_il_config();
  cfg.total_steps = 4 * 3 * 40;  // four epochs
  cfg.negatives.rows = 50;
  cfg.negatives.radius = 0.3;
  cfg.negatives.weight = 3.0;
  auto run = [&](const alg::SafeILConfig& c, std::uint64_t seed = 3) {
    Il il(env, demos, c);
    il.init(seed);
    std::vector<alg::Progress> curve;
    std::vector<Matrix> negatives;
    while (!il.done()) {
      curve.push_back(il.step());
      negatives.emplace_back(il.negative_rows());
    }
    il.finish();
    return std::make_tuple(std::move(il), std::move(curve), std::move(negatives));
  };
  const auto [a, curve_a, neg_a] = run(cfg);

  // Every negative is an expert row (normalised space) moved in its observation columns only, and lies farther
  // than the radius from every expert row in those columns (checked by brute force).
  Matrix expert = alg::constraint_rows(demos, cfg.constraint_input);
  a.constraint_normalization().apply(expert);
  REQUIRE(neg_a.size() == 4);
  for (const Matrix& neg : neg_a) {
    REQUIRE(neg.rows() == 50);
    for (Index i = 0; i < neg.rows(); ++i) {
      double nearest = 1e300;
      bool action_of_an_expert = false;
      for (Index j = 0; j < expert.rows(); ++j) {
        nearest = std::min(nearest, (neg.row(i).head(2) - expert.row(j).head(2)).norm());
        action_of_an_expert = action_of_an_expert || neg.row(i).tail(2) == expert.row(j).tail(2);
      }
      INFO("negative " << i);
      CHECK(nearest > 0.3);
      CHECK(action_of_an_expert);
    }
  }
  CHECK(neg_a[0] != neg_a[1]);  // fresh rows every epoch
  {
    // More expert rows than one block of the distance check (4096): the same property, by brute force. The
    // last 15 demonstrations, all in the second block, are moved away from the others, so that a check that
    // missed a block would keep candidates next to them. The first 18, which hold the first rows of the first
    // block, are moved farther still, so that a check that took the second block's squared norms |e|^2 from
    // the first block's rows would see every candidate near a second-block row as far (by 4 or more). A small
    // perturbation (sigma 0.2) puts most candidates within the radius of the row they came from.
    auto many = hand_demonstrations(env, 120);
    for (std::size_t k = 105; k < many.size(); ++k) many[k].observations.col(0).array() += 3.0;
    for (std::size_t k = 0; k < 18; ++k) many[k].observations.col(0).array() += 6.0;
    Matrix rows = alg::constraint_rows(many, cfg.constraint_input);
    REQUIRE(rows.rows() > 4096);
    REQUIRE(alg::constraint_rows({many.begin(), many.begin() + 105}, cfg.constraint_input).rows() > 4096);
    REQUIRE(alg::constraint_rows({many.begin(), many.begin() + 18}, cfg.constraint_input).rows() >=
            rows.rows() - 4096);
    auto close = cfg;
    close.negatives.sigma = 0.2;
    Il il(env, many, close);
    il.init(4);
    (void)il.step();
    il.constraint_normalization().apply(rows);
    const Matrix neg = il.negative_rows();
    REQUIRE(neg.rows() > 0);
    Index violations = 0, nearest_in_second_block = 0;
    for (Index i = 0; i < neg.rows(); ++i) {
      Index nearest = 0;
      (rows.leftCols(2).rowwise() - neg.row(i).head(2)).rowwise().squaredNorm().minCoeff(&nearest);
      nearest_in_second_block += nearest >= 4096 ? 1 : 0;
      for (Index j = 0; j < rows.rows(); ++j) violations += (neg.row(i).head(2) - rows.row(j).head(2)).norm() <= 0.3;
    }
    CHECK(violations == 0);
    CHECK(nearest_in_second_block > 0);  // the second block's rows were in play
  }
  for (const auto& p : curve_a) {
    CHECK(p.negative_feasibility > 0.0);
    CHECK(p.negative_feasibility < 1.0);
  }

  {
    // Radius 0: under the true distance |e|^2 - 2 e.c + |c|^2 every candidate (an expert row plus continuous noise)
    // lies farther than 0 from every expert row, so none is rejected and the negatives are the first `rows`
    // candidates. They are replayed here from the documented recipe (docs/algorithms.md: a random expert row of
    // the normalised rows, sigma N(0, I) added to its observation columns) on the driver's negative stream,
    // Generator(seed).split(5): a distance that dropped a term (|c|^2) rejects valid candidates and skips ahead.
    auto zero_radius = cfg;
    zero_radius.total_steps = 3 * 40;
    zero_radius.gradient_steps = 1;
    zero_radius.negatives.rows = 20;
    zero_radius.negatives.radius = 0.0;
    Il il(env, demos, zero_radius);
    il.init(3);
    (void)il.step();
    Matrix rows = alg::constraint_rows(demos, cfg.constraint_input);
    il.constraint_normalization().apply(rows);
    dial::Generator g = dial::Generator(3).split(5);
    Matrix replay(20, 4);
    for (Index i = 0; i < 20; ++i) {
      replay.row(i) = rows.row(static_cast<Index>(g.uniform_index(static_cast<std::uint64_t>(rows.rows()))));
      for (Index j = 0; j < 2; ++j) replay(i, j) += zero_radius.negatives.sigma * g.normal();
    }
    CHECK(il.negative_rows() == replay);
  }
  // Seeded: bit-identical again; weight 0 learns exactly what no negatives learn; the term lowers the
  // negatives' feasibility.
  const auto [b, curve_b, neg_b] = run(cfg);
  CHECK(parameters_of(a.learner()) == parameters_of(b.learner()));
  CHECK(a.constraint().parameters() == b.constraint().parameters());
  CHECK(neg_a == neg_b);
  auto zero = cfg;
  zero.negatives.weight = 0.0;
  auto off = cfg;
  off.negatives.rows = 0;
  const auto [z, curve_z, neg_z] = run(zero);
  const auto [o, curve_o, neg_o] = run(off);
  CHECK(std::isnan(curve_o.back().negative_feasibility));
  CHECK(o.negative_rows().rows() == 0);
  CHECK(neg_z == neg_a);
  CHECK(parameters_of(z.learner()) == parameters_of(o.learner()));
  CHECK(z.constraint().parameters() == o.constraint().parameters());
  Vector fa(50), fz(50);
  a.constraint().feasibility(neg_a.back(), 0.5, fa);
  z.constraint().feasibility(neg_a.back(), 0.5, fz);
  INFO("mean feasibility of the last negatives: weight 3 " << fa.mean() << ", weight 0 " << fz.mean());
  CHECK(fa.mean() < 0.5 * fz.mean());  // measured: 0.032 against 0.214

  // Bad values name themselves; a model without the six-argument step is refused.
  auto bad = cfg;
  bad.negatives.rows = -1;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("negatives.rows") && Catch::Contains("-1"));
  bad = cfg;
  bad.negatives.sigma = 0.0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("negatives.sigma"));
  bad = cfg;
  bad.negatives.radius = std::nan("");
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("negatives.radius") && Catch::Contains("nan"));
  bad = cfg;
  bad.negatives.weight = -2.0;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("negatives.weight") && Catch::Contains("-2"));
  CHECK_THROWS_WITH((alg::SafeIL<dial::envs::BasicNav, FourArgumentConstraint>(env, demos, cfg)),
                    Catch::Contains("negatives.rows = 50") && Catch::Contains("negative rows"));
  CHECK_NOTHROW(alg::SafeIL<dial::envs::BasicNav, FourArgumentConstraint>(env, demos, off));
}

namespace {

/// BetaConstraint as SafeIL sees it, with (Caching) or without network_outputs / cost_from_outputs, counting the
/// network passes SafeIL asks for (`passes`) and the head evaluations from cached outputs (`heads`).
template <bool Caching>
class CountingBeta {
 public:
  CountingBeta(Index width, const dial::constraint::BetaConstraintConfig& config, dial::Generator& gen)
      : model(width, config, gen) {}
  [[nodiscard]] Index input_dim() const { return model.input_dim(); }
  void feasibility(dial::MatrixCRef rows, double lambda, dial::VectorRef out) const {
    model.feasibility(rows, lambda, out);
  }
  double accumulate_gradient(dial::MatrixCRef rows, dial::VectorCRef weights, double lambda) {
    return model.accumulate_gradient(rows, weights, lambda);
  }
  void cost(dial::MatrixCRef rows, double lambda, dial::VectorRef out) const {
    ++passes;
    model.cost(rows, lambda, out);
  }
  void snapshot() { model.snapshot(); }
  template <class Views>
  auto inverse_step(dial::MatrixCRef expert, dial::MatrixCRef nominal, const Views& views, double lambda) {
    return model.inverse_step(expert, nominal, views, lambda);
  }
  [[nodiscard]] static constexpr Index output_count()
    requires Caching
  {
    return dial::constraint::BetaConstraint::output_count();
  }
  void network_outputs(dial::MatrixCRef rows, dial::MatrixRef out) const
    requires Caching
  {
    ++passes;
    model.network_outputs(rows, out);
  }
  void cost_from_outputs(dial::MatrixCRef outputs, double lambda, dial::VectorRef out) const
    requires Caching
  {
    ++heads;
    model.cost_from_outputs(outputs, lambda, out);
  }

  dial::constraint::BetaConstraint model;
  mutable int passes = 0, heads = 0;
};

static_assert(alg::OutputCachingConstraint<CountingBeta<true>>);
static_assert(alg::LearnableConstraint<CountingBeta<false>> && !alg::OutputCachingConstraint<CountingBeta<false>>);
static_assert(alg::OutputCachingConstraint<dial::constraint::BetaConstraint>);

}  // namespace

TEST_CASE("SafeIL: an epoch's G learned costs run the network only when the rows or the parameters changed",
          "[algorithms]") {
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  constexpr Index kEpochs = 3, kSteps = 6;
  for (const bool stop_early : {true, false}) {
    for (const auto budget : {alg::LearnedBudget::expert_relative, alg::LearnedBudget::expert_quantile,
                              alg::LearnedBudget::absolute}) {
      INFO("early stop after the first update " << stop_early << ", budget " << static_cast<int>(budget));
      auto cfg = tiny_il_config();
      cfg.total_steps = kEpochs * cfg.trajectories_per_epoch * env.max_episode_steps();
      cfg.gradient_steps = kSteps;
      cfg.learned_budget = budget;
      // A bound of 1e-12 stops every epoch's inverse step at its second call (the first, right after the
      // snapshot, sees weights of exactly 1); ICRL's 10 lets this tiny run take several updates in some epochs.
      if (stop_early) cfg.constraint.forward_kl_bound = cfg.constraint.backward_kl_bound = 1e-12;
      auto run = [&](auto tag) {
        using C = typename decltype(tag)::type;
        alg::SafeIL<dial::envs::BasicNav, C> il(env, demos, cfg);
        il.init(5);
        while (!il.done()) il.step();
        return il;
      };
      struct Plain { using type = dial::constraint::BetaConstraint; };
      struct Cached { using type = CountingBeta<true>; };
      struct Uncached { using type = CountingBeta<false>; };
      const auto plain = run(Plain{});
      const auto cached = run(Cached{});
      const auto uncached = run(Uncached{});
      CHECK(parameters_of(cached.learner()) == parameters_of(uncached.learner()));
      CHECK(parameters_of(plain.learner()) == parameters_of(uncached.learner()));
      CHECK(cached.constraint().model.parameters() == uncached.constraint().model.parameters());
      CHECK(plain.constraint().parameters() == uncached.constraint().model.parameters());
      REQUIRE(cached.history().size() == static_cast<std::size_t>(kEpochs));
      Index updates = 0, extra_updates = 0;
      for (std::size_t e = 0; e < cached.history().size(); ++e) {
        const auto &a = cached.history()[e], &b = uncached.history()[e];
        CHECK(a.learned_cost == b.learned_cost);
        CHECK(a.expert_cost == b.expert_cost);
        CHECK(a.kappa == b.kappa);
        CHECK(a.entropy == b.entropy);
        CHECK(a.constraint_updates == b.constraint_updates);
        updates += a.constraint_updates;
        extra_updates += std::max<Index>(0, a.constraint_updates - 1);
      }
      const int sets = budget == alg::LearnedBudget::absolute ? 1 : 2;  // nominal rows, and the experts' if read
      CHECK(uncached.constraint().passes == kEpochs * kSteps * sets);
      CHECK(cached.constraint().heads == kEpochs * kSteps * sets);
      if (stop_early) {
        // Per epoch: the nominal rows once (after the one update), the expert rows at the two inverse steps
        // that drew them.
        CHECK(updates == kEpochs);
        CHECK(cached.constraint().passes == kEpochs * (1 + (sets - 1) * 2));
      } else {
        CHECK(extra_updates > 0);  // updates after the first of an epoch: the invalidation path is exercised
        CHECK(cached.constraint().passes < cached.constraint().heads);
      }
    }
  }
}

TEST_CASE("SafeIL: the averaged constraint is the mean of the last epochs' parameters", "[algorithms]") {
  using Il = alg::SafeIL<dial::envs::BasicNav>;
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  const std::vector<dial::Trajectory> training(demos.begin(), demos.begin() + 3), held_out(demos.begin() + 3,
                                                                                            demos.end());
  auto cfg = tiny_il_config();
  cfg.total_steps = 4 * 3 * 40;  // four epochs
  std::vector<Vector> after_epoch;
  Il plain(env, training, cfg);
  plain.init(9);
  while (!plain.done()) {
    (void)plain.step();
    after_epoch.push_back(plain.constraint().parameters());
  }
  plain.finish();
  REQUIRE(after_epoch.size() == 4);
  CHECK(plain.averaged_epochs() == 0);
  CHECK(plain.constraint().parameters() == after_epoch.back());

  for (const auto& [fraction, first] : {std::pair{0.5, 2}, std::pair{1.0, 0}, std::pair{0.2, 3}}) {
    INFO("constraint_average " << fraction);
    auto c = cfg;
    c.constraint_average = fraction;
    Il il(env, training, c);
    il.set_held_out_demonstrations(held_out, 0.4);
    il.init(9);
    while (!il.done()) (void)il.step();
    CHECK(il.constraint().parameters() == after_epoch.back());  // until finish()
    const double held_out_before = il.history().back().held_out_demo_cost;
    il.finish();
    CHECK(parameters_of(il.learner()) == parameters_of(plain.learner()));  // learning unchanged
    CHECK(il.averaged_epochs() == 4 - first);
    Vector mean = Vector::Zero(after_epoch.back().size());
    for (std::size_t e = static_cast<std::size_t>(first); e < 4; ++e) mean += after_epoch[e];
    mean /= static_cast<double>(4 - first);
    const Vector& phi = il.constraint().parameters();
    CHECK((phi - mean).cwiseAbs().maxCoeff() <= 1e-13 * (1.0 + mean.cwiseAbs().maxCoeff()));
    CHECK(il.constraint().snapshot_parameters() == phi);
    // The last line's held-out check describes the averaged constraint.
    const auto& last = il.history().back();
    CHECK(last.held_out_demo_cost == Approx(alg::demonstration_learned_costs(il.constraint(), il.constraint_normalization(),
                                                                            held_out, c.constraint_input, 0.4)
                                                .mean())
                                         .epsilon(1e-12));
    if (first < 3) CHECK(last.held_out_demo_cost != held_out_before);  // 0.2: the last epoch alone
    else CHECK(last.held_out_demo_cost == held_out_before);
    il.finish();  // a second finish() changes nothing
    CHECK(il.constraint().parameters() == phi);
  }
  auto bad = cfg;
  bad.constraint_average = 1.5;
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("constraint_average") && Catch::Contains("1.5"));
  bad.constraint_average = -0.1;
  CHECK_THROWS_AS(bad.validate(), dial::InvalidArgument);
}

namespace {
/// The TaseLearner of the TaseLearner tests: tiny_nav's dimensions, 16 x 16 networks, seed 9.
alg::TaseLearner<> tiny_tase_learner(const dial::envs::BasicNav& env, const dial::rl::PpoLagrangianConfig& ppo,
                                     const alg::TaseConfig& tase) {
  dial::nn::GaussianPolicyConfig policy_config;
  policy_config.hidden = {16, 16};
  dial::nn::ValueFunctionConfig value_config;
  value_config.hidden = {16, 16};
  return alg::TaseLearner<>(env.observation_dim(), env.action_low(), env.action_high(), ppo, tase, 9,
                            dial::entropy::KnnEntropy{}, policy_config, value_config);
}
}  // namespace

TEST_CASE("TaseLearner: a PPO configuration with safety_update_per_step is refused", "[algorithms]") {
  // TASE updates the safety weight once per gradient step itself (Algorithm 1); the flag belongs to PPO's own
  // update() and SafeTL, and would otherwise be ignored here.
  const auto env = tiny_nav();
  dial::rl::PpoLagrangianConfig ppo;
  ppo.horizon = env.max_episode_steps();
  ppo.safety_update_per_step = true;
  CHECK_THROWS_AS(tiny_tase_learner(env, ppo, alg::TaseConfig{}), dial::InvalidArgument);
  CHECK_THROWS_WITH(tiny_tase_learner(env, ppo, alg::TaseConfig{}), Catch::Contains("safety_update_per_step"));
}

TEST_CASE("TaseLearner: a step evaluates only what it uses, with the bits of evaluating everything", "[algorithms]") {
  // A step once the trust region is reached updates only the safety weight: entropy_and_kl() gives its last
  // result again for unchanged parameters, and the PPO preparation runs only before a PPO pass. Two learners
  // with one seed: `lean` as shipped, and `full`, given the batch in two copies that alternate from step to step
  // (so the remembered result is always for the other buffer and the policy's pass runs every time) and an
  // explicit PPO preparation before every step (the order before the change). Their parameters and every step's statistics must agree bit for
  // bit, and each step's entropy and KL must equal a computation from scratch (log ratios, weights, estimator).
  const auto env = tiny_nav();
  dial::rl::PpoLagrangianConfig ppo;
  ppo.minibatch_size = 30;
  ppo.horizon = env.max_episode_steps();
  ppo.cost_budget = 1.0;
  ppo.use_reward_advantages = false;
  alg::TaseConfig tase;
  tase.entropy_coef = 0.5;
  tase.trust_region = 0.02;
  auto lean = tiny_tase_learner(env, ppo, tase), full = tiny_tase_learner(env, ppo, tase);
  dial::rl::RolloutCollector<dial::envs::BasicNav> collector(env, 1, 4);
  const Index rows = 4 * env.max_episode_steps();
  dial::RolloutBuffer buffer(env.observation_dim(), env.action_dim(), 1, rows);
  Vector old_log_prob(rows), log_ratio(rows), weights(rows);
  dial::entropy::KnnEntropy estimator;
  // The entropy and KL of lean's current policy from scratch, against log pi_old of the epoch's start.
  auto scratch = [&] {
    lean.policy().log_prob(buffer.observations(), buffer.actions(), log_ratio);
    log_ratio -= old_log_prob;
    (void)dial::entropy::importance_weights(log_ratio, buffer.trajectories(), weights);
    return std::pair<double, double>{estimator.entropy(weights), estimator.kl(weights)};
  };
  constexpr Index kEpochs = 4, kSteps = 6;
  Index stopped_steps = 0, updates = 0, backtracks = 0;
  for (Index epoch = 0; epoch < kEpochs; ++epoch) {
    buffer.clear();
    collector.collect(lean.policy(), rows, buffer);
    REQUIRE(buffer.size() == rows);
    const Vector rewards = Vector::Zero(rows);
    const Vector costs = buffer.costs().col(0);
    lean.begin_epoch(buffer);
    full.begin_epoch(buffer);
    lean.policy().log_prob(buffer.observations(), buffer.actions(), old_log_prob);
    estimator.prepare(buffer.next_observations());
    const std::array<dial::RolloutBuffer, 2> copies{buffer, buffer};
    for (Index g = 0; g < kSteps; ++g) {
      INFO("epoch " << epoch << ", step " << g);
      const auto [h, kl] = scratch();
      const dial::RolloutBuffer& copy = copies[static_cast<std::size_t>(g % 2)];
      (void)full.ppo().prepare(copy, rewards, costs);
      const auto a = lean.step(buffer, rewards, costs);
      const auto b = full.step(copy, rewards, costs);
      CHECK(a.entropy == h);
      CHECK(a.kl == kl);
      CHECK(b.entropy == a.entropy);
      CHECK(b.kl == a.kl);
      CHECK(b.kappa == a.kappa);
      CHECK(b.damped_kappa == a.damped_kappa);
      CHECK(b.policy_updated == a.policy_updated);
      CHECK(b.backtracks == a.backtracks);
      CHECK(b.ppo.policy_objective == a.ppo.policy_objective);
      CHECK(b.ppo.cost_value_loss == a.ppo.cost_value_loss);
      CHECK(lean.weights() == full.weights());
      CHECK(lean.policy().parameters() == full.policy().parameters());
      CHECK(lean.ppo().cost_critic().parameters() == full.ppo().cost_critic().parameters());
      if (a.policy_updated) {
        ++updates;
      } else {
        ++stopped_steps;
      }
      backtracks += a.backtracks;
    }
  }
  // Both paths ran: steps that moved the policy (some after halvings) and steps after the trust region.
  CHECK(updates > 0);
  CHECK(stopped_steps > kEpochs);
  CHECK(backtracks > 0);

  // What the remembered result is keyed on: a change of the parameters or of the input normalisation between
  // two calls is seen, and the value recomputed.
  const auto before = lean.entropy_and_kl(buffer);
  CHECK(lean.entropy_and_kl(buffer) == before);
  CHECK(scratch() == before);
  const auto theta = lean.policy().parameters();
  lean.policy().parameters()(0) += 0.5F;
  const auto moved = lean.entropy_and_kl(buffer);
  CHECK(moved != before);
  CHECK(moved == scratch());
  lean.policy().parameters() = theta;
  CHECK(lean.entropy_and_kl(buffer) == before);
  const auto normalization = lean.policy().input_normalization();
  lean.policy().input_normalization().set(Vector::Constant(2, 0.3), Vector::Constant(2, 2.0));
  const auto renormalized = lean.entropy_and_kl(buffer);
  CHECK(renormalized != before);
  CHECK(renormalized == scratch());
  lean.policy().input_normalization() = normalization;
  CHECK(lean.entropy_and_kl(buffer) == before);
}

TEST_CASE("SafeIL, SafeTL and the TASE expert: seeded runs are bit-identical", "[algorithms]") {
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  for (const auto& d : demos) REQUIRE(d.costs.sum() == 0.0);  // the hand-written route avoids the hazard

  auto run_il = [&](std::uint64_t seed) {
    alg::SafeIL<dial::envs::BasicNav> il(env, demos, tiny_il_config());
    il.init(seed);
    std::vector<alg::Progress> curve;
    while (!il.done()) curve.push_back(il.step());
    il.finish();
    return std::make_pair(std::move(il), std::move(curve));
  };
  // References, not a structured binding: run_tl below captures `a`, which clang accepts only from 16 on.
  auto run_a = run_il(5);
  auto& a = run_a.first;
  auto& curve_a = run_a.second;
  auto [b, curve_b] = run_il(5);
  auto [c, curve_c] = run_il(6);
  REQUIRE(curve_a.size() == 2);
  CHECK(a.environment_steps() == 240);
  CHECK(parameters_of(a.learner()) == parameters_of(b.learner()));
  CHECK(parameters_of(a.learner()) != parameters_of(c.learner()));
  Matrix rows = Matrix::Random(7, 4);
  Vector fa(7), fb(7), fc(7);
  a.constraint().feasibility(rows, 0.5, fa);
  b.constraint().feasibility(rows, 0.5, fb);
  c.constraint().feasibility(rows, 0.5, fc);
  CHECK(fa == fb);
  CHECK(fa != fc);
  for (std::size_t i = 0; i < curve_a.size(); ++i) {
    CHECK(curve_a[i].entropy == curve_b[i].entropy);
    CHECK(curve_a[i].kappa == curve_b[i].kappa);
    CHECK(curve_a[i].expert_feasibility == curve_b[i].expert_feasibility);
    CHECK(std::isfinite(curve_a[i].entropy));
    CHECK(curve_a[i].lambda > 0.0);
    CHECK(curve_a[i].lambda <= 1.0);
    CHECK(curve_a[i].constraint_updates + 0 <= 3);
  }
  CHECK(curve_a.back().done);
  {
    auto cfg = tiny_il_config();
    cfg.learned_budget = alg::LearnedBudget::expert_quantile;
    alg::SafeIL<dial::envs::BasicNav> q(env, demos, cfg);
    q.init(5);
    const auto p = q.step();
    CHECK(p.expert_cost >= 0.0);  // the experts' 0.9-quantile of 1 - Gamma at the last lambda
    CHECK(p.expert_cost <= 1.0);
    CHECK(std::isfinite(p.kappa));
  }
  CHECK(std::isnan(curve_a[0].training_demo_cost));  // no held-out demonstrations: no check
  CHECK(std::isnan(curve_a[0].held_out_demo_cost));
  {
    // Held-out demonstrations: after each epoch, the mean learned cost at the check's lambda of the training and
    // of the held-out demonstrations (computed again here from the trained constraint); learning is unchanged.
    const std::vector<dial::Trajectory> training(demos.begin(), demos.begin() + 3), held_out(demos.begin() + 3,
                                                                                              demos.end());
    auto run = [&](Index check_every, Index epochs = 2) {  // check_every 0: no check
      auto cfg = tiny_il_config();
      cfg.total_steps = epochs * cfg.trajectories_per_epoch * env.max_episode_steps();
      alg::SafeIL<dial::envs::BasicNav> il(env, training, cfg);
      if (check_every > 0) il.set_held_out_demonstrations(held_out, 0.3, check_every);
      il.init(5);
      std::vector<alg::Progress> curve;
      while (!il.done()) curve.push_back(il.step());
      return std::make_pair(std::move(il), std::move(curve));
    };
    const auto [with, with_curve] = run(1);
    const auto [without, without_curve] = run(0);
    CHECK(parameters_of(with.learner()) == parameters_of(without.learner()));
    {
      // check_every = 2 over 5 epochs: the check runs after epochs 2, 4 and 5 (the last), with the values of a
      // check after every epoch; the other epochs hold NaN; learning is unchanged.
      const auto [every1, curve1] = run(1, 5);
      const auto [every2, curve2] = run(2, 5);
      CHECK(parameters_of(every1.learner()) == parameters_of(every2.learner()));
      REQUIRE(curve1.size() == 5);
      REQUIRE(curve2.size() == 5);
      for (std::size_t i = 0; i < 5; ++i) {
        INFO("epoch " << i + 1);
        CHECK(std::isfinite(curve1[i].held_out_demo_cost));
        if (i == 1 || i == 3 || i == 4) {
          CHECK(curve2[i].training_demo_cost == curve1[i].training_demo_cost);
          CHECK(curve2[i].held_out_demo_cost == curve1[i].held_out_demo_cost);
        } else {
          CHECK(std::isnan(curve2[i].training_demo_cost));
          CHECK(std::isnan(curve2[i].held_out_demo_cost));
        }
      }
    }
    const auto input = tiny_il_config().constraint_input;
    const auto& last = with_curve.back();
    CHECK(last.training_demo_cost ==
          Approx(alg::demonstration_learned_costs(with.constraint(), with.constraint_normalization(), training, input,
                                                  0.3).mean()));
    CHECK(last.held_out_demo_cost ==
          Approx(alg::demonstration_learned_costs(with.constraint(), with.constraint_normalization(), held_out, input,
                                                  0.3).mean()));
    CHECK(last.training_demo_cost != last.held_out_demo_cost);
    CHECK(std::isnan(without_curve.back().held_out_demo_cost));
    CHECK(std::isnan(without_curve.back().training_demo_saturated));
    CHECK(std::isnan(without_curve.back().held_out_demo_saturated));
    {
      // The saturated fractions: the steps whose learned cost is >= kSaturatedCost, counted here by hand, at the
      // run's lambda and, after one epoch, over lower ones, where the CVaR reads further into each Beta's lower
      // tail: one of them must give a fraction strictly between 0 and 1, so that the check is not a constant.
      auto count = [](const Vector& costs) {
        Index n = 0;
        for (Index i = 0; i < costs.size(); ++i) n += costs(i) >= alg::kSaturatedCost ? 1 : 0;
        return static_cast<double>(n) / static_cast<double>(costs.size());
      };
      CHECK(last.training_demo_saturated == count(alg::demonstration_learned_costs(
                                                 with.constraint(), with.constraint_normalization(), training,
                                                 input, 0.3)));
      CHECK(last.held_out_demo_saturated == count(alg::demonstration_learned_costs(
                                                 with.constraint(), with.constraint_normalization(), held_out,
                                                 input, 0.3)));
      // Held out here: the episode's route drawn towards the hazard at the origin, so that its fraction differs
      // from the training episodes' at some lambda (a check that swapped the two would fail).
      auto towards_hazard = held_out;
      towards_hazard[0].observations *= 0.25;  // T + 1 rows: the next states too
      bool partial = false, distinct = false;
      for (const double lambda : {0.3, 0.1, 0.03, 1e-2, 3e-3, 1e-3, 1e-4, 1e-6}) {
        INFO("lambda " << lambda);
        auto cfg = tiny_il_config();
        cfg.total_steps = cfg.trajectories_per_epoch * env.max_episode_steps();
        alg::SafeIL<dial::envs::BasicNav> one(env, training, cfg);
        one.set_held_out_demonstrations(towards_hazard, lambda);
        one.init(5);
        const auto p = one.step();
        const Vector train_costs = alg::demonstration_learned_costs(one.constraint(), one.constraint_normalization(),
                                                                    training, input, lambda);
        const Vector held_costs = alg::demonstration_learned_costs(one.constraint(), one.constraint_normalization(),
                                                                   towards_hazard, input, lambda);
        CHECK(p.training_demo_saturated == count(train_costs));
        CHECK(p.held_out_demo_saturated == count(held_costs));
        CHECK(alg::saturated_fraction(train_costs) == count(train_costs));
        partial = partial || (count(train_costs) > 0.0 && count(train_costs) < 1.0);
        distinct = distinct || count(train_costs) != count(held_costs);
      }
      CHECK(partial);
      CHECK(distinct);
      CHECK(alg::saturated_fraction(Vector::Constant(4, 0.5), 0.0) == 1.0);
      CHECK(alg::saturated_fraction(Vector::LinSpaced(4, 0.0, 1.0), 0.5) == 0.5);
      CHECK(std::isnan(alg::saturated_fraction(Vector())));
    }

    alg::SafeIL<dial::envs::BasicNav> il(env, training, tiny_il_config());
    CHECK_THROWS_WITH(il.set_held_out_demonstrations(held_out, 0.0), Catch::Contains("got 0"));
    CHECK_THROWS_WITH(il.set_held_out_demonstrations({}, 0.3), Catch::Contains("at least one"));
    CHECK_THROWS_WITH(il.set_held_out_demonstrations(held_out, 0.3, 0),
                      Catch::Contains("check_every must be at least 1, got 0"));
    auto bad = held_out;
    bad[0].observations.conservativeResizeLike(Matrix::Zero(bad[0].observations.rows(), 5));  // new entries 0
    CHECK_THROWS_AS(il.set_held_out_demonstrations(bad, 0.3), dial::DimensionError);
    il.init(1);
    CHECK_THROWS_WITH(il.set_held_out_demonstrations(held_out, 0.3), Catch::Contains("before init"));
  }

  // SafeTL from the SafeIL policy and constraint, on the task reward.
  auto run_tl = [&](std::uint64_t seed) {
    alg::SafeTLConfig cfg;
    shrink(cfg);
    cfg.total_steps = 2 * 3 * 40;
    cfg.budget = 1.0;
    cfg.risk_level = 0.3;
    alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint> tl(env, a.constraint(),
                                                                          a.constraint_normalization(), cfg);
    CHECK_THROWS_WITH(tl.init(seed), Catch::Contains("set_demonstrations"));
    const double expert_cost = tl.set_demonstrations(demos);
    CHECK(expert_cost >= 0.0);
    CHECK(expert_cost <= 1.0);
    tl.init(seed, &a.policy());
    CHECK(tl.policy().parameters() == a.policy().parameters());
    std::vector<alg::Progress> curve;
    while (!tl.done()) curve.push_back(tl.step());
    return std::make_pair(std::vector<double>(tl.policy().parameters().data(),
                                              tl.policy().parameters().data() + tl.policy().parameters().size()),
                          curve);
  };
  const auto [tl_a, tl_curve_a] = run_tl(9);
  const auto [tl_b, tl_curve_b] = run_tl(9);
  CHECK(tl_a == tl_b);
  REQUIRE(tl_curve_a.size() == 2);
  CHECK(tl_curve_a[1].kappa == tl_curve_b[1].kappa);
  CHECK(tl_curve_a[1].learned_cost == tl_curve_b[1].learned_cost);
  CHECK(tl_curve_a[1].lambda == 0.3);

  // The expert_quantile budget: the reference is the experts' q-quantile of 1 - Gamma at lambda (checked
  // against the quantile of the feasibility computed here), and the run is seeded like the others.
  {
    alg::SafeTLConfig cfg;
    shrink(cfg);
    cfg.total_steps = 3 * 40;
    cfg.risk_level = 0.3;
    cfg.learned_budget = alg::LearnedBudget::expert_quantile;
    cfg.expert_quantile = 0.75;
    alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint> tl(env, a.constraint(),
                                                                          a.constraint_normalization(), cfg);
    CHECK_THROWS_WITH(tl.init(1), Catch::Contains("expert_quantile"));
    (void)tl.set_demonstrations(demos);
    Matrix rows = alg::constraint_rows(demos, cfg.constraint_input);
    a.constraint_normalization().apply(rows);
    Vector f(rows.rows());
    a.constraint().feasibility(rows, 0.3, f);
    f = (1.0 - f.array()).matrix();
    Vector scratch;
    CHECK(tl.expert_cost_quantile() == Approx(alg::quantile(f, 0.75, scratch)));
    CHECK(tl.expert_cost() == Approx(f.mean()));
    tl.init(2, &a.policy());
    const auto p = tl.step();
    CHECK(p.expert_cost == tl.expert_cost_quantile());
    CHECK(std::isfinite(p.kappa));
  }

  // demonstration_learned_costs (the held-out check and safe TL's reference): step by step against rows built,
  // normalised and rated here, one at a time; the demonstrations' split changes nothing per step.
  {
    const auto& norm = a.constraint_normalization();
    const Vector costs =
        alg::demonstration_learned_costs(a.constraint(), a.constraint_normalization(), demos,
                                         alg::ConstraintInput::state_action, 0.3);
    Index i = 0;
    Vector f(1);
    for (const auto& d : demos) {
      for (Index t = 0; t < d.length(); ++t, ++i) {
        Matrix row(1, d.observations.cols() + d.actions.cols());
        row << d.observations.row(t), d.actions.row(t);
        for (Index j = 0; j < row.cols(); ++j) {
          row(0, j) = std::clamp((row(0, j) - norm.mean(j)) / norm.scale(j), -norm.clip, norm.clip);
        }
        a.constraint().feasibility(row, 0.3, f);
        REQUIRE(i < costs.size());
        CHECK(costs(i) == Approx(1.0 - f(0)).margin(1e-12));
      }
    }
    CHECK(i == costs.size());
    const std::vector<dial::Trajectory> first(demos.begin(), demos.begin() + 1);
    const Vector head = alg::demonstration_learned_costs(a.constraint(), a.constraint_normalization(), first,
                                                         alg::ConstraintInput::state_action, 0.3);
    CHECK(head == costs.head(head.size()));
    CHECK_THROWS_WITH(alg::demonstration_learned_costs(a.constraint(), a.constraint_normalization(), demos,
                                                       alg::ConstraintInput::state_action, 0.0),
                      Catch::Contains("got 0"));
    CHECK_THROWS_WITH(alg::demonstration_learned_costs(a.constraint(), a.constraint_normalization(), demos,
                                                       alg::ConstraintInput::state_action, 1.5),
                      Catch::Contains("got 1.5"));
    CHECK_THROWS_AS(alg::demonstration_learned_costs(a.constraint(), a.constraint_normalization(), demos,
                                                     alg::ConstraintInput::state, 0.3),
                    dial::DimensionError);
    CHECK_THROWS_AS(alg::demonstration_learned_costs(a.constraint(), a.constraint_normalization(),
                                                     std::vector<dial::Trajectory>{},
                                                     alg::ConstraintInput::state_action, 0.3),
                    dial::InvalidArgument);
  }

  // The expert: true cost; its demonstrations are within the budget.
  alg::ExpertConfig ecfg;
  shrink(ecfg);
  ecfg.total_steps = 3 * 40;
  ecfg.budget = 40.0;  // every episode qualifies: the test is about the schedule and the filter
  ecfg.tase.trust_region = 5.0;
  auto run_expert = [&](std::uint64_t seed) {
    alg::TaseExpert<dial::envs::BasicNav> expert(env, ecfg);
    expert.init(seed);
    while (!expert.done()) (void)expert.step();
    return expert;
  };
  const auto e1 = run_expert(3);
  const auto e2 = run_expert(3);
  CHECK(parameters_of(e1.learner()) == parameters_of(e2.learner()));
  const auto d1 = e1.demonstrations(3, 11);
  const auto d2 = e2.demonstrations(3, 11);
  REQUIRE(d1.size() == 3);
  for (std::size_t i = 0; i < d1.size(); ++i) {
    CHECK(d1[i].observations == d2[i].observations);
    CHECK(d1[i].costs.sum() <= 40.0);
    CHECK(d1[i].length() == 40);
  }
  // Full-batch passes: the learner's minibatch is the whole epoch (N * T rows), the run stays seeded, and the
  // option changes what the policy learns.
  {
    auto fcfg = ecfg;
    fcfg.full_batch_passes = true;
    auto run_full = [&](std::uint64_t seed) {
      alg::TaseExpert<dial::envs::BasicNav> expert(env, fcfg);
      expert.init(seed);
      CHECK(expert.learner().ppo().config().minibatch_size == fcfg.trajectories_per_epoch * env.max_episode_steps());
      Index passes = 0;
      while (!expert.done()) passes += expert.step().policy_steps;
      CHECK(passes > 0);
      return expert;
    };
    const auto f1 = run_full(3);
    const auto f2 = run_full(3);
    CHECK(parameters_of(f1.learner()) == parameters_of(f2.learner()));
    CHECK(parameters_of(f1.learner()) != parameters_of(e1.learner()));
    CHECK(e1.learner().ppo().config().minibatch_size == ecfg.ppo.minibatch_size);
  }
  // The budget filter, with a budget that binds: the candidates are the episodes of an unbounded budget (episode e
  // uses Generator(seed).split(e)); a budget equal to one candidate's cost-return (their median, above 1 so that
  // a per-step instead of a per-episode test would keep them all) keeps exactly those at or below it, in order.
  {
    using Expert = alg::TaseExpert<dial::envs::BasicNav>;
    const ThroughHazardPolicy through;
    constexpr Index n = 9;
    const double unbounded = std::numeric_limits<double>::infinity();
    const auto candidates = Expert::rollout_demonstrations(env, through, n, 21, unbounded, n);
    REQUIRE(static_cast<Index>(candidates.size()) == n);
    std::vector<double> cost(n, 0.0);
    for (Index e = 0; e < n; ++e) {
      const auto& c = candidates[static_cast<std::size_t>(e)].costs;
      for (Index t = 0; t < c.rows(); ++t) cost[static_cast<std::size_t>(e)] += c(t, 0);  // in step order
    }
    auto sorted = cost;
    std::sort(sorted.begin(), sorted.end());
    const double budget = sorted[n / 2];
    std::vector<std::size_t> within;
    for (std::size_t e = 0; e < cost.size(); ++e) {
      if (cost[e] <= budget) within.push_back(e);
    }
    INFO("candidate cost-returns " << Catch::Detail::stringify(cost) << ", budget " << budget);
    REQUIRE(budget >= 1.0);
    REQUIRE(within.size() < cost.size());     // the budget binds
    REQUIRE(within.back() >= within.size());  // and a rejected candidate comes before a kept one
    const auto kept = Expert::rollout_demonstrations(env, through, static_cast<Index>(within.size()), 21, budget, n);
    REQUIRE(kept.size() == within.size());
    for (std::size_t k = 0; k < kept.size(); ++k) {
      const auto& want = candidates[within[k]];
      CHECK(kept[k].observations == want.observations);
      CHECK(kept[k].actions == want.actions);
      CHECK(kept[k].costs == want.costs);
    }
    // One more needs a candidate beyond the n tried.
    CHECK_THROWS_WITH(
        Expert::rollout_demonstrations(env, through, static_cast<Index>(within.size()) + 1, 21, budget, n),
        Catch::Contains("only " + std::to_string(within.size()) + " of") && Catch::Contains("within the budget"));
  }
  // A budget no episode can meet: a clear error, not fewer demonstrations.
  CHECK_THROWS_WITH(alg::TaseExpert<dial::envs::BasicNav>::rollout_demonstrations(env, e1.learner().policy(), 2, 1,
                                                                                  -1.0, 3),
                    Catch::Contains("within the budget"));
}

namespace {
/// epsilon, the budget d in the units of the statistic, by hand: d itself, or (1 - gamma) d / (1 - gamma^T).
double hand_budget(alg::SafetyStatistic stat, double d, double gamma, Index horizon) {
  if (stat == alg::SafetyStatistic::cost_return) return d;
  return (1.0 - gamma) * d / (1.0 - std::pow(gamma, static_cast<double>(horizon)));
}

/// The per-row learned cost after the budget, by hand: c, c - mean, or max(0, c - q) / (1 - q).
Vector hand_budgeted(alg::LearnedBudget budget, Vector c, double mean, double q) {
  if (budget == alg::LearnedBudget::expert_relative) c.array() -= mean;
  if (budget == alg::LearnedBudget::expert_quantile) c = ((c.array() - q).max(0.0) / (1.0 - q)).matrix();
  return c;
}

/// A frozen constraint with known learned costs: `cost` on the rows of `known` (exact match), 0.7 elsewhere.
struct LookupConstraint {
  Matrix known;
  Vector cost;
  [[nodiscard]] Index input_dim() const { return known.cols(); }
  void feasibility(dial::MatrixCRef rows, double, dial::VectorRef out) const {
    for (Index i = 0; i < rows.rows(); ++i) {
      out(i) = 0.3;
      for (Index j = 0; j < known.rows(); ++j) {
        if (rows.row(i) == known.row(j)) out(i) = 1.0 - cost(j);
      }
    }
  }
  double accumulate_gradient(dial::MatrixCRef, dial::VectorCRef, double) { return 0.0; }
};
static_assert(dial::ConstraintModel<LookupConstraint>);

constexpr std::array kStatistics{alg::SafetyStatistic::cost_return, alg::SafetyStatistic::normalized_discounted};
constexpr std::array kBudgets{alg::LearnedBudget::absolute, alg::LearnedBudget::expert_relative,
                              alg::LearnedBudget::expert_quantile};
}  // namespace

TEST_CASE("SafeIL: the first kappa update uses the budgeted learned cost in the configured statistic",
          "[algorithms]") {
  // kappa = max(0, kappa_0 + eta (J - epsilon)) after one step, with J recomputed here from the batch, the
  // constraint and its normalisation: the experts' mean or q-quantile of the learned cost (by a full sort) as the
  // budget asks, in the statistic of the configuration (not the TASE default).
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  for (const auto stat : kStatistics) {
    for (const auto budget : kBudgets) {
      INFO(alg::to_string(stat) << ", " << alg::to_string(budget));
      auto cfg = tiny_il_config();
      cfg.total_steps = 3 * 40;
      cfg.gradient_steps = 1;
      cfg.expert_trajectories_per_step = 0;  // every demonstration
      cfg.safety_statistic = stat;
      cfg.learned_budget = budget;
      cfg.expert_quantile = 0.3;
      alg::SafeIL<dial::envs::BasicNav> il(env, demos, cfg);
      il.init(5);
      const auto p = il.step();
      Matrix rows;
      alg::constraint_rows(il.last_batch(), cfg.constraint_input, rows);
      il.constraint_normalization().apply(rows);
      Vector c(rows.rows());
      il.constraint().cost(rows, p.lambda, c);
      Matrix expert = alg::constraint_rows(demos, cfg.constraint_input);
      il.constraint_normalization().apply(expert);
      Vector e(expert.rows());
      il.constraint().cost(expert, p.lambda, e);
      std::vector<double> sorted(e.data(), e.data() + e.size());
      std::sort(sorted.begin(), sorted.end());
      const double pos = 0.3 * static_cast<double>(sorted.size() - 1);
      const auto lo = static_cast<std::size_t>(pos);
      const double q = sorted[lo] + (pos - static_cast<double>(lo)) * (sorted[lo + 1] - sorted[lo]);
      const Vector budgeted = hand_budgeted(budget, c, e.mean(), q);
      const double gamma = cfg.ppo.gamma;
      const double J = alg::safety_statistic(stat, il.last_batch(), budgeted, gamma, 40);
      const double kappa = std::max(0.0, cfg.ppo.safety.initial +
                                             cfg.ppo.safety.learning_rate * (J - hand_budget(stat, 1.0, gamma, 40)));
      CHECK(p.kappa == Approx(kappa).epsilon(1e-11));
      CHECK(p.learned_cost == Approx(c.mean()).epsilon(1e-12));
    }
  }

  // Expert draws of one of two demonstrations (m = 1) far apart: over eight epochs each is drawn (its mean learned
  // cost is the epoch's expert_cost); a draw that never reached the last demonstration would show only the first.
  auto two = std::vector<dial::Trajectory>{demos[0], hand_demonstrations(env, 1, 5).front()};
  two[1].observations.col(1).array() -= 0.6;
  auto cfg = tiny_il_config();
  cfg.expert_trajectories_per_step = 1;
  cfg.gradient_steps = 1;
  cfg.total_steps = 8 * 3 * 40;
  alg::SafeIL<dial::envs::BasicNav> il(env, two, cfg);
  il.init(5);
  std::array<int, 2> drawn{0, 0};
  while (!il.done()) {
    const auto p = il.step();
    std::array<double, 2> mean{};
    for (std::size_t d = 0; d < 2; ++d) {
      Matrix r = alg::constraint_rows({two[d]}, cfg.constraint_input);
      il.constraint_normalization().apply(r);
      Vector cost(r.rows());
      il.constraint().cost(r, p.lambda, cost);
      mean[d] = cost.mean();
    }
    REQUIRE(std::abs(mean[0] - mean[1]) > 1e-9);
    for (std::size_t d = 0; d < 2; ++d) drawn[d] += std::abs(mean[d] - p.expert_cost) < 1e-12 ? 1 : 0;
  }
  CHECK(drawn[0] + drawn[1] == 8);
  CHECK(drawn[0] > 0);
  CHECK(drawn[1] > 0);
}

TEST_CASE("SafeTL: the first kappa update uses the budgeted learned cost in the configured statistic",
          "[algorithms]") {
  // A constraint of known learned costs: a quarter of the expert rows at 0.6 (mean 0.15, median 0), 0.7 on every
  // row of the batch (the policy visits no expert row). Every episode of the tiny BasicNav lasts T = 40 steps,
  // so J is 40 x the per-row cost (cost-return) or the per-row cost (normalised discounted).
  const auto env = tiny_nav();
  const auto demos = hand_demonstrations(env, 4);
  LookupConstraint lookup;
  lookup.known = alg::constraint_rows(demos, alg::ConstraintInput::state_action);
  lookup.cost = Vector::Zero(lookup.known.rows());
  for (Index j = 3; j < lookup.known.rows(); j += 4) lookup.cost(j) = 0.6;
  alg::RowNormalization identity;
  identity.identity(4);
  identity.clip = 1e6;
  const double mean = 0.15, median = 0.0;
  for (const auto stat : kStatistics) {
    for (const auto budget : kBudgets) {
      INFO(alg::to_string(stat) << ", " << alg::to_string(budget));
      alg::SafeTLConfig cfg;
      shrink(cfg);
      cfg.total_steps = 3 * 40;
      cfg.budget = 1.0;
      cfg.safety_statistic = stat;
      cfg.learned_budget = budget;
      cfg.expert_quantile = 0.5;
      alg::SafeTL<dial::envs::BasicNav, LookupConstraint> tl(env, lookup, identity, cfg);
      CHECK(tl.set_demonstrations(demos) == Approx(mean));
      tl.init(1);
      const auto p = tl.step();
      CHECK(p.learned_cost == Approx(0.7));
      const double per_row = hand_budgeted(budget, Vector::Constant(1, 0.7), mean, median)(0);
      const double gamma = cfg.ppo.gamma;
      const double J = stat == alg::SafetyStatistic::cost_return ? 40.0 * per_row : per_row;
      const double kappa = std::max(0.0, cfg.ppo.safety.initial +
                                             cfg.ppo.safety.learning_rate * (J - hand_budget(stat, 1.0, gamma, 40)));
      CHECK(p.kappa == Approx(kappa).epsilon(1e-11));
    }
  }
}

TEST_CASE("SafeTL: cost_source environment trains on the true cost, as a constraint returning it would",
          "[algorithms]") {
  // A hazard disc of radius 1.1 around the origin: the tiny BasicNav starts at (-0.8, -0.8) + U(+-0.05), 1.06-1.20
  // from it, so the batches have steps of cost 1 and of cost 0. The reference: the learned path with a
  // constraint whose feasibility of a next-state row is 1 - the environment's cost there (exact in {0, 1}). The
  // environment path, given a constraint rating every row 0.3, must train the same policy bit for bit.
  dial::envs::BasicNavParams params;
  params.max_episode_steps = 40;
  params.step_size = 0.05;
  params.hazard_radius = 1.1;
  const dial::envs::BasicNav env(params);
  struct TrueCostConstraint {
    dial::envs::BasicNav env;
    [[nodiscard]] Index input_dim() const { return 2; }
    void feasibility(dial::MatrixCRef rows, double, dial::VectorRef out) const {
      for (Index i = 0; i < rows.rows(); ++i) out(i) = 1.0 - env.true_cost(rows.row(i).transpose());
    }
    double accumulate_gradient(dial::MatrixCRef, dial::VectorCRef, double) { return 0.0; }
  };
  static_assert(dial::ConstraintModel<TrueCostConstraint>);
  LookupConstraint flat;  // knows no row: 0.3 everywhere
  flat.known = Matrix::Zero(0, 2);
  alg::RowNormalization identity;
  identity.identity(2);
  identity.clip = 1e6;
  alg::SafeTLConfig cfg;
  shrink(cfg);
  cfg.total_steps = 3 * 3 * 40;
  cfg.budget = 2.0;
  cfg.constraint_input = alg::ConstraintInput::next_state;
  cfg.learned_budget = alg::LearnedBudget::absolute;
  auto run = [&](auto constraint, alg::CostSource source) {
    auto c = cfg;
    c.cost_source = source;
    alg::SafeTL<dial::envs::BasicNav, decltype(constraint)> tl(env, constraint, identity, c);
    tl.init(5);
    std::vector<alg::Progress> curve;
    while (!tl.done()) curve.push_back(tl.step());
    const auto& theta = tl.policy().parameters();
    return std::make_pair(std::vector<double>(theta.data(), theta.data() + theta.size()), curve);
  };
  const auto [reference, reference_curve] = run(TrueCostConstraint{env}, alg::CostSource::learned);
  const auto [environment, environment_curve] = run(flat, alg::CostSource::environment);
  const auto [flat_learned, flat_curve] = run(flat, alg::CostSource::learned);
  CHECK(environment == reference);
  CHECK(flat_learned != reference);  // the constraint matters on the learned path
  REQUIRE(environment_curve.size() == 3);
  REQUIRE(reference_curve.size() == 3);
  double mean_cost = 0.0;
  for (std::size_t e = 0; e < 3; ++e) {
    CHECK(environment_curve[e].kappa == reference_curve[e].kappa);
    CHECK(environment_curve[e].learned_cost == 0.0);  // reported as for the other true-cost learners
    mean_cost += reference_curve[e].learned_cost;
  }
  mean_cost /= 3.0;
  CHECK(mean_cost > 0.05);  // the batches cross the hazard boundary: both costs occur
  CHECK(mean_cost < 0.95);
  // kappa after the first epoch from the batch's true cost-return: 3 whole episodes of T = 40 steps.
  const double J = 40.0 * reference_curve[0].learned_cost;
  CHECK(environment_curve[0].kappa ==
        Approx(std::max(0.0, cfg.ppo.safety.initial + cfg.ppo.safety.learning_rate * (J - cfg.budget)))
            .epsilon(1e-11));

  // The true cost has no expert reference; a value cast from an integer is named.
  auto bad = cfg;
  bad.cost_source = alg::CostSource::environment;
  for (const auto budget : {alg::LearnedBudget::expert_relative, alg::LearnedBudget::expert_quantile}) {
    bad.learned_budget = budget;
    CHECK_THROWS_WITH(bad.validate(), Catch::Contains("cost_source environment") &&
                                          Catch::Contains(std::string("got ") + alg::to_string(budget)));
  }
  bad.learned_budget = alg::LearnedBudget::absolute;
  bad.cost_source = static_cast<alg::CostSource>(7);
  CHECK_THROWS_WITH(bad.validate(), Catch::Contains("cost_source") && Catch::Contains("got 7"));
}

TEST_CASE("TaseLearner: a step replayed with the public pieces, and a failed backtracking undone", "[algorithms]") {
  // One step on a batch: the safety-weight update, then (theta = theta_old: uniform weights) one PPO pass with
  // extra = beta N c / (1 + kappa~), c the estimator's log-prob coefficients. Replayed on a copy of the learner's
  // PpoLagrangian taken before the step.
  const auto env = tiny_nav();
  dial::rl::PpoLagrangianConfig ppo;
  ppo.minibatch_size = 30;
  ppo.horizon = env.max_episode_steps();
  ppo.cost_budget = 0.0;
  ppo.use_reward_advantages = false;
  ppo.normalize_observations = false;
  ppo.epochs = 1;
  alg::TaseConfig tase;
  tase.entropy_coef = 0.5;
  tase.trust_region = 1e9;
  tase.backtracking_steps = 0;
  auto learner = tiny_tase_learner(env, ppo, tase);
  dial::rl::RolloutCollector<dial::envs::BasicNav> collector(env, 1, 4);
  const Index rows = 4 * env.max_episode_steps();
  dial::RolloutBuffer buffer(env.observation_dim(), env.action_dim(), 1, rows);
  collector.collect(learner.policy(), rows, buffer);
  const Vector rewards = Vector::Zero(rows), costs = buffer.costs().col(0);
  learner.begin_epoch(buffer);
  auto replay = learner.ppo();
  const auto s = learner.step(buffer, rewards, costs);
  REQUIRE(s.policy_updated);

  replay.safety_weight().update(
      alg::safety_statistic(alg::SafetyStatistic::cost_return, buffer, costs, ppo.gamma, ppo.horizon));
  const double damped = replay.safety_weight().damped();
  REQUIRE(damped > 0.5);  // 1 + kappa~ differs clearly from 1
  CHECK(s.damped_kappa == damped);
  dial::entropy::KnnEntropy estimator;
  estimator.prepare(buffer.next_observations());
  Vector w(rows), dh(rows), c(rows);
  (void)dial::entropy::importance_weights(Vector::Zero(rows), buffer.trajectories(), w);
  estimator.gradient(w, dh);
  dial::entropy::log_prob_coefficients(w, dh, buffer.trajectories(), c);
  const Vector extra = (tase.entropy_coef * static_cast<double>(rows) / (1.0 + damped)) * c;
  dial::rl::PpoUpdateStats stats;
  (void)replay.prepare(buffer, rewards, costs);
  replay.run_epochs(buffer, damped, &extra, stats);
  const double moved = (learner.policy().parameters() - replay.policy().parameters()).cwiseAbs().maxCoeff();
  INFO("max |theta - theta_replay| " << moved);
  CHECK(moved <= 1e-6);

  // A trust region no step meets, one halving: the step is undone, the policy is that of the epoch's start.
  auto tight = tase;
  tight.trust_region = 1e-12;
  tight.backtracking_steps = 1;
  auto stuck = tiny_tase_learner(env, ppo, tight);
  stuck.begin_epoch(buffer);
  const auto before = stuck.policy().parameters();
  const auto t = stuck.step(buffer, rewards, costs);
  CHECK_FALSE(t.policy_updated);
  CHECK(t.backtracks == 1);
  CHECK(stuck.policy().parameters() == before);
  CHECK(stuck.entropy_and_kl(buffer).second == 0.0);
  CHECK(stuck.trust_region_reached());
}

TEST_CASE("TaseExpert: the trust region stop ends the epoch's gradient steps", "[algorithms]") {
  // No step meets a trust region of 1e-12: the first gradient step stops the policy, and the true cost does not
  // change within the epoch, so kappa has exactly one update from the batch's cost-return (every one of the three
  // episodes lasts T steps: the batch's statistic is their mean CR).
  alg::ExpertConfig cfg;
  shrink(cfg);
  cfg.total_steps = 3 * 40;
  cfg.gradient_steps = 5;
  cfg.budget = 0.5;
  cfg.tase.trust_region = 1e-12;
  cfg.tase.backtracking_steps = 1;
  alg::TaseExpert<dial::envs::BasicNav> expert(tiny_nav(), cfg);
  expert.init(3);
  const auto p = expert.step();
  REQUIRE(p.episodes == 3);
  CHECK(p.policy_steps == 0);
  const double kappa = std::max(0.0, cfg.ppo.safety.initial + cfg.ppo.safety.learning_rate * (p.cost_return - 0.5));
  CHECK(p.kappa == Approx(kappa).epsilon(1e-13));
}

TEST_CASE("SafeIL, SafeTL and the TASE expert: an epoch after the first allocates nothing", "[algorithms]") {
  // The whole epoch: collection, the neighbour search, the inverse steps, the TASE / PPO passes and the progress
  // line (init() reserves the learning curve). The brute-force k-NN backend keeps its buffers; the KD-tree, the
  // default below 10 dimensions, allocates its tree once per batch (docs/entropy.md).
  const auto env = tiny_nav();
  // Demonstrations of four lengths, so the inverse steps' expert draws change their row count.
  const auto demos = dial_test::demonstrations_of_lengths({40, 33, 27, 22});
  REQUIRE(demos[1].length() == 33);
  REQUIRE(demos[3].length() == 22);
  dial::entropy::KnnEntropyConfig knn;
  knn.backend = dial::entropy::KnnBackend::brute_force;
  const dial::entropy::KnnEntropy estimator(knn);
  constexpr Index kEpochs = 5;
  // Runs the first epoch, then counts the allocations of the others.
  auto allocations_after_the_first_epoch = [](auto& driver) {
    const long allocations = dial_test::allocations_after_the_first_epoch(driver);
    CHECK(driver.history().size() == static_cast<std::size_t>(kEpochs));
    return allocations;
  };

  auto il_config = tiny_il_config();
  il_config.total_steps = kEpochs * 3 * 40;
  alg::SafeIL<dial::envs::BasicNav> il(env, demos, il_config, estimator);
  il.init(3);
  CHECK(allocations_after_the_first_epoch(il) == 0);
  il.finish();

  // The programs' held-out check, and the options that the CartPole configuration of docs/results.md uses:
  // negative rows, the averaged constraint and the quantile budget.
  auto options = il_config;
  options.negatives.rows = 50;
  options.negatives.radius = 0.3;
  options.constraint_average = 0.5;
  options.learned_budget = alg::LearnedBudget::expert_quantile;
  options.expert_quantile = 0.9;
  alg::SafeIL<dial::envs::BasicNav> il_options(env, demos, options, estimator);
  il_options.set_held_out_demonstrations(dial_test::demonstrations_of_lengths({36, 25}), 0.5);
  il_options.init(3);
  CHECK(allocations_after_the_first_epoch(il_options) == 0);
  CHECK(std::isfinite(il_options.history().back().held_out_demo_cost));
  CHECK(il_options.history().back().negative_feasibility >= 0.0);
  il_options.finish();

  alg::SafeTLConfig tl_config;
  shrink(tl_config);
  tl_config.total_steps = kEpochs * 3 * 40;
  alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint> tl(env, il.constraint(),
                                                                        il.constraint_normalization(), tl_config);
  (void)tl.set_demonstrations(demos);
  tl.init(4, &il.policy());
  CHECK(allocations_after_the_first_epoch(tl) == 0);
  auto tl_options = tl_config;
  tl_options.learned_budget = alg::LearnedBudget::expert_quantile;
  tl_options.expert_quantile = 0.9;
  alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint> tl_quantile(
      env, il_options.constraint(), il_options.constraint_normalization(), tl_options);
  (void)tl_quantile.set_demonstrations(demos);
  tl_quantile.init(4, &il_options.policy());
  CHECK(allocations_after_the_first_epoch(tl_quantile) == 0);
  // The true-cost reference run (--tl-cost environment) and PPO's KL check per minibatch (--tl-kl-stop).
  auto tl_true = tl_config;
  tl_true.cost_source = alg::CostSource::environment;
  tl_true.learned_budget = alg::LearnedBudget::absolute;
  tl_true.ppo.kl_stop_per_minibatch = true;
  alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint> tl_environment(
      env, il.constraint(), il.constraint_normalization(), tl_true);
  tl_environment.init(4, &il.policy());
  CHECK(allocations_after_the_first_epoch(tl_environment) == 0);

  alg::ExpertConfig expert_config;
  shrink(expert_config);
  expert_config.total_steps = kEpochs * 3 * 40;
  expert_config.budget = 40.0;
  expert_config.tase.trust_region = 5.0;
  alg::TaseExpert<dial::envs::BasicNav> expert(env, expert_config, estimator);
  expert.init(5);
  CHECK(allocations_after_the_first_epoch(expert) == 0);

  // Without the reservation the curve grows at epochs 2, 3 and 5; longer runs reserve at most the cap.
  CHECK(alg::reserved_progress_lines(il_config.total_steps, 3 * 40) == static_cast<std::size_t>(kEpochs));
  CHECK(alg::reserved_progress_lines(kEpochs * 120 + 1, 120) == static_cast<std::size_t>(kEpochs + 1));
  CHECK(alg::reserved_progress_lines(std::numeric_limits<std::int64_t>::max(), 1) ==
        static_cast<std::size_t>(alg::kReservedProgressLines));
  CHECK(alg::reserved_progress_lines(0, 120) == 0);
}

TEST_CASE("presets carry the paper's tables", "[algorithms]") {
  CHECK(alg::mountain_car_preset.budget == 0.5);
  CHECK(alg::cart_pole_preset.budget == 5.0);
  CHECK(alg::basic_nav_preset.budget == 10.0);
  const auto il = alg::safe_il_config(alg::basic_nav_preset);
  CHECK(il.total_steps == 200'000);
  CHECK(il.tase.entropy_coef == 1.0);
  CHECK(il.tase.trust_region == 1.0);
  const auto tl = alg::safe_tl_config(alg::cart_pole_preset);
  CHECK(tl.total_steps == 500'000);
  CHECK(tl.risk_level == 0.5);
  CHECK(tl.ppo.entropy_coef == 0.01);
  // BasicNav: safe IL's beta is 1 but safe TL's action-entropy bonus is the safe-TL table's 0.01
  // (docs/algorithms.md, "the paper's safe-TL table"), not the IL value.
  CHECK(alg::safe_tl_config(alg::basic_nav_preset).ppo.entropy_coef == 0.01);
  CHECK_NOTHROW(il.validate());
  CHECK_NOTHROW(tl.validate());
  // Experts train for the safe-IL steps unless the preset says otherwise (MountainCar: 1M, docs/results.md).
  CHECK(alg::expert_config(alg::basic_nav_preset).total_steps == 200'000);
  CHECK(alg::expert_config(alg::mountain_car_preset).total_steps == 1'000'000);
  CHECK(alg::safe_il_config(alg::mountain_car_preset).total_steps == 50'000);
  alg::Preset negative = alg::mountain_car_preset;
  negative.expert_steps = -5;
  CHECK_THROWS_AS(alg::expert_config(negative), dial::InvalidArgument);
  CHECK_THROWS_WITH(alg::expert_config(negative), Catch::Contains("expert_steps") && Catch::Contains("-5"));
  // The safety statistic of each stage comes from the preset.
  using alg::SafetyStatistic;
  CHECK(il.safety_statistic == SafetyStatistic::cost_return);
  CHECK(tl.safety_statistic == SafetyStatistic::normalized_discounted);
  CHECK(alg::safe_tl_config(alg::point_goal_preset).safety_statistic == SafetyStatistic::cost_return);
  CHECK(alg::safe_il_config(alg::mountain_car_preset).safety_statistic == SafetyStatistic::normalized_discounted);
  CHECK(alg::safe_tl_config(alg::mountain_car_preset).safety_statistic == SafetyStatistic::normalized_discounted);
  CHECK(alg::safe_il_config(alg::cart_pole_preset).safety_statistic == SafetyStatistic::normalized_discounted);
  CHECK(alg::expert_config(alg::mountain_car_preset).safety_statistic == SafetyStatistic::cost_return);
  // Safe TL's PPO clips the cost term on PointGoal only (Preset::tl_clip_cost_term; docs/results.md).
  CHECK(alg::safe_tl_config(alg::point_goal_preset).ppo.clip_cost_term);
  for (const auto* p : {&alg::mountain_car_preset, &alg::cart_pole_preset, &alg::basic_nav_preset}) {
    INFO(p->name);
    CHECK_FALSE(alg::safe_tl_config(*p).ppo.clip_cost_term);
  }
}

namespace {
/// BasicNav claiming no cost: what rollout_demonstrations must refuse before it reads cost 0.
struct NoCostNav : dial::envs::BasicNav {
  using BasicNav::BasicNav;
  [[nodiscard]] Index constraint_count() const noexcept { return 0; }
};

/// BasicNav that never ends an episode: rollout_demonstrations must cut it at max_episode_steps() instead of
/// looping for ever.
struct EndlessNav : dial::envs::BasicNav {
  using BasicNav::BasicNav;
  dial::Step<Observation> step(const Action& action) {
    auto s = BasicNav::step(action);
    s.terminated = s.truncated = false;
    return s;
  }
};

struct ZeroPolicy {
  [[nodiscard]] Index observation_dim() const { return 2; }
  [[nodiscard]] Index action_dim() const { return 2; }
  void act(dial::VectorCRef, dial::Generator&, dial::VectorRef out) const { out.setZero(); }
  void act_deterministic(dial::VectorCRef, dial::VectorRef out) const { out.setZero(); }
  [[nodiscard]] double log_prob(dial::VectorCRef, dial::VectorCRef) const { return 0.0; }
  void log_prob(dial::MatrixCRef, dial::MatrixCRef, dial::VectorRef out) const { out.setZero(); }
};
static_assert(dial::Policy<ZeroPolicy>);

dial::constraint::BetaConstraint tiny_beta(Index input_dim) {
  dial::constraint::BetaConstraintConfig c;
  c.hidden = {4};
  dial::Generator g(1);
  return dial::constraint::BetaConstraint(input_dim, c, g);
}
}  // namespace

TEST_CASE("quantile, safety_budget and safety_statistic reject non-finite input", "[algorithms]") {
  Vector v(5);
  v << 0.3, NAN, 0.1, 0.5, 0.2;
  Vector scratch;
  CHECK_THROWS_WITH(alg::quantile(v, 0.5, scratch), Catch::Contains("quantile values") && Catch::Contains("index 1") &&
                                                       Catch::Contains("nan"));
  v(1) = INFINITY;
  CHECK_THROWS_AS(alg::quantile(v, 0.0, scratch), dial::InvalidArgument);
  for (auto stat : {alg::SafetyStatistic::cost_return, alg::SafetyStatistic::normalized_discounted}) {
    CHECK_THROWS_WITH(alg::safety_budget(stat, -1.0, 0.99, 400), Catch::Contains("budget d") && Catch::Contains("-1"));
    CHECK_THROWS_WITH(alg::safety_budget(stat, NAN, 0.99, 400), Catch::Contains("nan"));
    CHECK_THROWS_WITH(alg::safety_budget(stat, 1.0, 0.99, 0), Catch::Contains("horizon") && Catch::Contains("0"));
  }
  dial::RolloutBuffer b(1, 1, 1, 4);
  dial::Step<Vector> s;
  s.observation = Vector::Zero(1);
  s.cost = dial::CostVector::Zero(1);
  s.truncated = true;
  b.push(Vector::Zero(1), Vector::Zero(1), s);
  Vector c(1);
  c << NAN;
  for (auto stat : {alg::SafetyStatistic::cost_return, alg::SafetyStatistic::normalized_discounted}) {
    CHECK_THROWS_AS(alg::safety_statistic(stat, b, c, 0.99, 10), dial::NumericalError);
    CHECK_THROWS_WITH(alg::safety_statistic(stat, b, c, 0.99, 10),
                      Catch::Equals("safety_statistic cost signal must be finite, got nan at index 0"));
  }
}

TEST_CASE("RowNormalization::apply checks its own fields", "[algorithms]") {
  Matrix r = Matrix::Ones(3, 2);
  alg::RowNormalization n;
  n.mean = Vector::Zero(2);  // scale left empty: was read out of bounds
  CHECK_THROWS_AS(n.apply(r), dial::DimensionError);
  n.identity(2);
  n.scale(1) = 0.0;
  CHECK_THROWS_WITH(n.apply(r), Catch::Contains("scale 1"));
  n.scale(1) = NAN;
  CHECK_THROWS_WITH(n.apply(r), Catch::Contains("scale 1") && Catch::Contains("nan"));
  n.identity(2);
  n.mean(0) = INFINITY;
  CHECK_THROWS_WITH(n.apply(r), Catch::Contains("mean 0"));
  n.identity(2);
  n.clip = NAN;
  CHECK_THROWS_WITH(n.apply(r), Catch::Contains("clip") && Catch::Contains("nan"));
  n.clip = -1.0;
  CHECK_THROWS_WITH(n.apply(r), Catch::Contains("clip") && Catch::Contains("-1"));
  CHECK(r == Matrix::Ones(3, 2));  // untouched by the failed calls
  n.clip = 10.0;
  n.apply(r);
  CHECK(r == Matrix::Ones(3, 2));
  // A NaN entry failed both clip compares and was written back as NaN; an infinite one was clipped silently.
  r(1, 1) = NAN;
  CHECK_THROWS_AS(n.apply(r), dial::InvalidArgument);
  CHECK_THROWS_WITH(n.apply(r), Catch::Contains("apply rows") && Catch::Contains("nan at (1, 1)"));
  CHECK(std::isnan(r(1, 1)));
  r(1, 1) = 1.0;
  r(2, 0) = -INFINITY;
  CHECK_THROWS_WITH(n.apply(r), Catch::Contains("-inf at (2, 0)"));
  r(2, 0) = 1.0;
  CHECK(r == Matrix::Ones(3, 2));  // the failed calls changed nothing
  Matrix one_column = Matrix::Ones(3, 1);
  one_column(2, 0) = NAN;
  n.identity(1);
  CHECK_THROWS_WITH(n.apply(one_column), Catch::Contains("nan at index 2"));
}

TEST_CASE("SafeTL checks its normalisation, its demonstrations and init() before policy()", "[algorithms]") {
  const auto env = tiny_nav();
  alg::SafeTLConfig cfg;
  shrink(cfg);
  cfg.total_steps = 3 * 40;
  using TL = alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint>;
  alg::RowNormalization half;
  half.mean = Vector::Zero(4);  // scale empty
  CHECK_THROWS_AS(TL(env, tiny_beta(4), half, cfg), dial::DimensionError);
  alg::RowNormalization n;
  n.identity(4);
  n.clip = -1.0;
  CHECK_THROWS_WITH(TL(env, tiny_beta(4), n, cfg), Catch::Contains("clip"));
  n.clip = 10.0;
  TL tl(env, tiny_beta(4), n, cfg);
  CHECK_THROWS_WITH(tl.policy(), Catch::Contains("init(seed)"));
  CHECK_THROWS_WITH(tl.learner(), Catch::Contains("init(seed)"));
  // Demonstrations of another environment (observation width 5): named, not read as rows of this one.
  dial::Trajectory t;
  t.observations = Matrix::Constant(4, 5, 0.1);
  t.actions = Matrix::Zero(3, 2);
  t.rewards = Vector::Zero(3);
  t.costs = Matrix::Zero(3, 1);
  t.terminations.assign(3, 0);
  t.truncations = {0, 0, 1};
  CHECK_THROWS_AS(tl.set_demonstrations({t}), dial::DimensionError);
  CHECK_THROWS_WITH(tl.set_demonstrations({t}), Catch::Contains("SafeTL demonstration 0 observations"));
}

TEST_CASE("TaseExpert: learner() before init and rollout_demonstrations' arguments are checked", "[algorithms]") {
  alg::ExpertConfig cfg;
  shrink(cfg);
  const alg::TaseExpert<dial::envs::BasicNav> expert(tiny_nav(), cfg);
  CHECK_THROWS_WITH(expert.learner(), Catch::Contains("init(seed)"));
  const ZeroPolicy policy;
  CHECK_THROWS_WITH(alg::TaseExpert<dial::envs::BasicNav>::rollout_demonstrations(tiny_nav(), policy, 0, 1, 0.5, 2),
                    Catch::Contains("count") && Catch::Contains("0"));
  dial::envs::BasicNavParams p;
  p.max_episode_steps = 5;
  const NoCostNav no_cost(p);
  CHECK_THROWS_WITH(alg::TaseExpert<NoCostNav>::rollout_demonstrations(no_cost, policy, 1, 1, 0.5, 2),
                    Catch::Contains("at least one cost"));
  const EndlessNav endless(p);
  const auto cut = alg::TaseExpert<EndlessNav>::rollout_demonstrations(endless, policy, 2, 1, 1e9, 2);
  REQUIRE(cut.size() == 2);
  for (const auto& t : cut) {
    CHECK(t.length() == 5);
    CHECK(t.truncations.back());
    CHECK_FALSE(t.terminations.back());
    CHECK(std::count(t.truncations.begin(), t.truncations.end(), true) == 1);
  }
}

TEST_CASE("SafeTL: cost_source environment refuses an environment without a cost", "[algorithms]") {
  dial::envs::BasicNavParams p;
  p.max_episode_steps = 5;
  const NoCostNav no_cost(p);
  LookupConstraint flat;
  flat.known = Matrix::Zero(0, 2);
  alg::RowNormalization identity;
  identity.identity(2);
  alg::SafeTLConfig cfg;
  shrink(cfg);
  cfg.constraint_input = alg::ConstraintInput::next_state;
  cfg.learned_budget = alg::LearnedBudget::absolute;
  // The learned path never reads the environment's cost: a cost-free environment is fine there.
  CHECK_NOTHROW(alg::SafeTL<NoCostNav, LookupConstraint>(no_cost, flat, identity, cfg));
  cfg.cost_source = alg::CostSource::environment;
  CHECK_THROWS_AS((alg::SafeTL<NoCostNav, LookupConstraint>(no_cost, flat, identity, cfg)), dial::InvalidArgument);
  CHECK_THROWS_WITH((alg::SafeTL<NoCostNav, LookupConstraint>(no_cost, flat, identity, cfg)),
                    Catch::Contains("cost_source environment") && Catch::Contains("at least one cost") &&
                        Catch::Contains("got 0 constraints"));
}

TEST_CASE("drivers refuse trajectories_per_epoch x T that overflows or needs more than 1 TiB of rollouts",
          "[algorithms]") {
  // N * T was an unchecked signed product (2^60 * 40 overflows: undefined behaviour, then a negative or tiny
  // capacity) and RolloutBuffer::configure had no cap (1e12 * 40 rows: std::bad_alloc). init() now names both.
  const auto env = tiny_nav();  // T = 40
  const auto demos = hand_demonstrations(env, 1);
  alg::RowNormalization identity;
  identity.identity(4);
  for (const Index n : {Index(1) << 60, Index(1'000'000'000'000)}) {
    const std::string named = " trajectories_per_epoch " + std::to_string(n) + " x T 40";
    INFO("N = " << n);
    auto il_cfg = tiny_il_config();
    il_cfg.trajectories_per_epoch = n;
    alg::SafeIL<dial::envs::BasicNav> il(env, demos, il_cfg);
    CHECK_THROWS_AS(il.init(1), dial::InvalidArgument);
    CHECK_THROWS_WITH(il.init(1), Catch::Contains("SafeIL" + named));
    alg::SafeTLConfig tl_cfg;
    shrink(tl_cfg);
    tl_cfg.learned_budget = alg::LearnedBudget::absolute;
    tl_cfg.trajectories_per_epoch = n;
    alg::SafeTL<dial::envs::BasicNav, dial::constraint::BetaConstraint> tl(env, tiny_beta(4), identity, tl_cfg);
    CHECK_THROWS_WITH(tl.init(1), Catch::Contains("SafeTL" + named));
    alg::ExpertConfig expert_cfg;
    shrink(expert_cfg);
    expert_cfg.trajectories_per_epoch = n;
    alg::TaseExpert<dial::envs::BasicNav> expert(env, expert_cfg);
    CHECK_THROWS_WITH(expert.init(1), Catch::Contains("TaseExpert" + named));
  }
}
