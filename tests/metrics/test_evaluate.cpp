// Tests of metrics::evaluate on a tiny environment whose RR, CR and SE are known by hand, and on the shipped ones.
// Reference: paper Section "Metrics"; DESIGN.md 4.6 (SE per episode) and 5 (determinism, no allocation per step).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <new>
#include <vector>

#include "allocation_counter.hpp"
#include "dial/envs/basic_nav.hpp"
#include "dial/envs/cart_pole.hpp"
#include "dial/envs/mountain_car.hpp"
#include "dial/metrics/evaluate.hpp"

using Catch::Matchers::Contains;
using dial::Index;
using dial::PrimaryDimension;
using dial::PrimaryDimensions;
namespace metrics = dial::metrics;

namespace {

/// State (x, noise, y): x moves by the action (clipped to [-1, 1]), y by 1/16 per step, noise is drawn at reset.
/// Reward x, cost [x > 0.35], terminated when x >= 1, truncated after `horizon` steps.
template <bool WithAxes>
class LineEnv {
 public:
  using Observation = Eigen::Matrix<double, 3, 1>;
  using Action = Eigen::Matrix<double, 1, 1>;

  explicit LineEnv(Index horizon, Index nan_reward_at = -1) : horizon_(horizon), nan_at_(nan_reward_at) {}

  Index observation_dim() const { return 3; }
  Index action_dim() const { return 1; }
  dial::Vector action_low() const { return dial::Vector::Constant(1, -1.0); }
  dial::Vector action_high() const { return dial::Vector::Constant(1, 1.0); }
  Index max_episode_steps() const { return horizon_; }
  Index constraint_count() const { return 1; }
  PrimaryDimensions primary_dimensions() const
    requires WithAxes
  {
    return {PrimaryDimension{0, 0.0, 1.0, 4, "x"}, PrimaryDimension{2, 0.0, 1.0, 2, "y"}};
  }

  Observation reset(dial::Generator& gen) {
    t_ = 0;
    state_ = Observation(0.0, gen.uniform(), 0.0);
    return state_;
  }

  dial::Step<Observation> step(const Action& action) {
    const double a = std::clamp(action(0), -1.0, 1.0);
    state_(0) += a;
    state_(2) += 0.0625;
    dial::Step<Observation> s;
    s.observation = state_;
    s.reward = t_ == nan_at_ ? NAN : state_(0);
    s.cost = dial::CostVector::Constant(1, state_(0) > 0.35 ? 1.0 : 0.0);
    ++t_;
    s.terminated = state_(0) >= 1.0;
    s.truncated = !s.terminated && t_ >= horizon_;
    return s;
  }

 private:
  Index horizon_;
  Index nan_at_;
  Index t_ = 0;
  Observation state_ = Observation::Zero();
};

/// A policy whose mode is 0.125 and whose samples are uniform on [0, 0.25).
struct StepPolicy {
  Index observation_dim() const { return 3; }
  Index action_dim() const { return 1; }
  void act(dial::VectorCRef, dial::Generator& gen, dial::VectorRef out) const { out(0) = gen.uniform(0.0, 0.25); }
  void act_deterministic(dial::VectorCRef, dial::VectorRef out) const { out(0) = 0.125; }
  double log_prob(dial::VectorCRef, dial::VectorCRef a) const { return a(0) >= 0.0 && a(0) < 0.25 ? std::log(4.0) : -INFINITY; }
  void log_prob(dial::MatrixCRef obs, dial::MatrixCRef a, dial::VectorRef out) const {
    for (Index i = 0; i < obs.rows(); ++i) out(i) = log_prob(obs.row(i).transpose(), a.row(i).transpose());
  }
};

static_assert(dial::Environment<LineEnv<true>>);
static_assert(dial::Environment<LineEnv<false>>);
static_assert(dial::HasPrimaryDimensions<LineEnv<true>>);
static_assert(!dial::HasPrimaryDimensions<LineEnv<false>>);
static_assert(dial::Policy<StepPolicy>);

using Action = LineEnv<true>::Action;
using Observation = LineEnv<true>::Observation;

}  // namespace

TEST_CASE("evaluate reproduces hand-computed RR, CR, length and SE", "[metrics]") {
  // Action 0.125: x_t = t / 8, terminated at t = 8. RR = (1 + ... + 8) / 8 = 4.5; cost for x > 0.35, t = 3..8: 6.
  // States t = 0..8: x cells floor(t / 2) capped at 3, y cells floor(t / 8): counts 2, 2, 2, 2 on y = 0 and 1
  // at (3, 1): SE = ln 9 - (8 / 9) ln 2.
  LineEnv<true> env(20);
  dial::Generator gen(1);
  const auto stats = metrics::evaluate(env, [](const Observation&) { return Action(0.125); }, gen, 3);
  REQUIRE(stats.size() == 3);
  for (const auto& s : stats) {
    CHECK(s.reward_return == 4.5);
    REQUIRE(s.cost_return.size() == 1);
    CHECK(s.cost_return(0) == 6.0);
    CHECK(s.length == 8);
    CHECK(s.terminated);
    CHECK_FALSE(s.truncated);
    CHECK(s.state_entropy == Approx(std::log(9.0) - 8.0 / 9.0 * std::log(2.0)).epsilon(1e-14));
  }
  // CV with T = 20, epsilon = 0.25: 6 / 20 = 0.3 > 0.25 in every episode.
  const auto summary = metrics::summarize(stats, 0.25, env.max_episode_steps());
  CHECK(summary.constraint_violation.mean == 1.0);
  CHECK(summary.reward_return.std == 0.0);
  CHECK(metrics::summarize(stats, 0.3, env.max_episode_steps()).constraint_violation.mean == 0.0);
}

TEST_CASE("evaluate stops at the time limit and counts every state for SE", "[metrics]") {
  // Action 0: x stays 0, y_t = t / 16 for t = 0..10: 8 states in y cell 0, 3 in y cell 1.
  LineEnv<true> env(10);
  dial::Generator gen(2);
  const auto stats =
      metrics::evaluate(env, [](const Observation&, Action& out) { out(0) = 0.0; }, gen, 1);
  REQUIRE(stats.size() == 1);
  CHECK(stats[0].length == 10);
  CHECK(stats[0].truncated);
  CHECK_FALSE(stats[0].terminated);
  CHECK(stats[0].reward_return == 0.0);
  const double p = 8.0 / 11.0, q = 3.0 / 11.0;
  CHECK(stats[0].state_entropy == Approx(-(p * std::log(p) + q * std::log(q))).epsilon(1e-14));
}

TEST_CASE("evaluate accumulates the visitation map over episodes", "[metrics]") {
  LineEnv<true> env(20);
  dial::Generator gen(3);
  metrics::VisitationHistogram visits(env.primary_dimensions());
  metrics::EvaluationOptions options;
  options.visitation = &visits;
  StepPolicy policy;
  const auto stats = metrics::evaluate(env, metrics::deterministic_actions(policy), gen, 4, options);
  CHECK(stats.size() == 4);
  CHECK(visits.total() == 36.0);  // 4 episodes x 9 states
  CHECK(visits.counts()(0, 0) == 8.0);
  CHECK(visits.counts()(3, 1) == 4.0);
  CHECK(visits.counts()(0, 1) == 0.0);
}

TEST_CASE("evaluate is reproducible from the seed with a stochastic policy", "[metrics]") {
  LineEnv<true> env(30);
  StepPolicy policy;
  auto run = [&](std::uint64_t seed) {
    dial::Generator env_gen(seed), policy_gen(seed + 1000);
    return metrics::evaluate(env, metrics::stochastic_actions(policy, policy_gen), env_gen, 5);
  };
  const auto a = run(7), b = run(7), c = run(8);
  REQUIRE(a.size() == 5);
  bool any_difference = false;
  for (std::size_t e = 0; e < a.size(); ++e) {
    CHECK(a[e].reward_return == b[e].reward_return);  // bit-identical
    CHECK(a[e].cost_return(0) == b[e].cost_return(0));
    CHECK(a[e].state_entropy == b[e].state_entropy);
    CHECK(a[e].length == b[e].length);
    any_difference = any_difference || a[e].reward_return != c[e].reward_return;
  }
  CHECK(any_difference);
}

TEST_CASE("evaluate computes SE from given axes, and leaves it NaN without any", "[metrics]") {
  LineEnv<false> env(20);
  dial::Generator gen(4);
  const auto plain = metrics::evaluate(env, [](const Observation&) { return Action(0.125); }, gen, 1);
  CHECK(std::isnan(plain[0].state_entropy));
  CHECK(plain[0].reward_return == 4.5);
  metrics::EvaluationOptions options;
  options.axes = LineEnv<true>(20).primary_dimensions();
  const auto with_axes = metrics::evaluate(env, [](const Observation&) { return Action(0.125); }, gen, 1, options);
  CHECK(with_axes[0].state_entropy == Approx(std::log(9.0) - 8.0 / 9.0 * std::log(2.0)).epsilon(1e-14));
  options.state_entropy = false;
  LineEnv<true> env_axes(20);
  CHECK(std::isnan(metrics::evaluate(env_axes, [](const Observation&) { return Action(0.0); }, gen, 1, options)[0]
                       .state_entropy));
}

TEST_CASE("evaluate rejects a NaN reward naming the episode and step, and bad episode counts", "[metrics]") {
  LineEnv<true> env(20, 3);
  dial::Generator gen(5);
  auto act = [](const Observation&) { return Action(0.0); };
  CHECK_THROWS_AS(metrics::evaluate(env, act, gen, 2), dial::NumericalError);
  CHECK_THROWS_WITH(metrics::evaluate(env, act, gen, 2), Contains("episode 0 step 3") && Contains("nan"));
  LineEnv<true> fine(20);
  CHECK_THROWS_WITH(metrics::evaluate(fine, act, gen, 0), Contains("episodes") && Contains("0"));
}

namespace {

/// LineEnv without a time limit of its own (the step never reports truncated), and optionally a NaN cost at one
/// step: evaluate itself must end the episode after max_episode_steps() and count it as truncated.
class NoTimeLimitEnv {
 public:
  using Observation = LineEnv<true>::Observation;
  using Action = LineEnv<true>::Action;

  explicit NoTimeLimitEnv(Index horizon, Index nan_cost_at = -1) : inner_(horizon), nan_at_(nan_cost_at) {}

  Index observation_dim() const { return inner_.observation_dim(); }
  Index action_dim() const { return inner_.action_dim(); }
  dial::Vector action_low() const { return inner_.action_low(); }
  dial::Vector action_high() const { return inner_.action_high(); }
  Index max_episode_steps() const { return inner_.max_episode_steps(); }
  Index constraint_count() const { return inner_.constraint_count(); }
  PrimaryDimensions primary_dimensions() const { return inner_.primary_dimensions(); }

  Observation reset(dial::Generator& gen) {
    t_ = 0;
    return inner_.reset(gen);
  }

  dial::Step<Observation> step(const Action& action) {
    auto s = inner_.step(action);
    s.truncated = false;
    if (t_ == nan_at_) s.cost(0) = NAN;
    ++t_;
    return s;
  }

 private:
  LineEnv<true> inner_;
  Index nan_at_;
  Index t_ = 0;
};

static_assert(dial::Environment<NoTimeLimitEnv>);

}  // namespace

TEST_CASE("evaluate counts an episode that ran the full horizon as truncated, also when the step never says so",
          "[metrics]") {
  // Action 0: x stays 0 (never terminated), so the episode runs max_episode_steps() = 6 steps.
  NoTimeLimitEnv env(6);
  dial::Generator gen(6);
  const auto stats = metrics::evaluate(env, [](const Observation&) { return Action(0.0); }, gen, 2);
  REQUIRE(stats.size() == 2);
  for (const auto& s : stats) {
    CHECK(s.length == 6);
    CHECK(s.truncated);
    CHECK_FALSE(s.terminated);
  }
  // Terminated episodes stay terminated, not truncated: x_t = t / 8 reaches 1 at t = 8 < 20.
  NoTimeLimitEnv long_env(20);
  const auto ended = metrics::evaluate(long_env, [](const Observation&) { return Action(0.125); }, gen, 1);
  CHECK(ended[0].length == 8);
  CHECK(ended[0].terminated);
  CHECK_FALSE(ended[0].truncated);
}

TEST_CASE("evaluate rejects a NaN cost naming the episode, the step and the constraint", "[metrics]") {
  NoTimeLimitEnv env(10, 4);
  dial::Generator gen(7);
  auto act = [](const Observation&) { return Action(0.0); };
  CHECK_THROWS_AS(metrics::evaluate(env, act, gen, 1), dial::NumericalError);
  CHECK_THROWS_WITH(metrics::evaluate(env, act, gen, 1),
                    Contains("episode 0 step 4") && Contains("cost") && Contains("constraint 0"));
}

TEST_CASE("evaluate refuses an environment whose max_episode_steps() is 0", "[metrics]") {
  NoTimeLimitEnv env(0);
  dial::Generator gen(8);
  CHECK_THROWS_AS(metrics::evaluate(env, [](const Observation&) { return Action(0.0); }, gen, 1),
                  dial::InvalidArgument);
  CHECK_THROWS_WITH(metrics::evaluate(env, [](const Observation&) { return Action(0.0); }, gen, 1),
                    Contains("max_episode_steps()") && Contains("got 0"));
}

TEST_CASE("the allocation counter sees each form of operator new, and malloc where it says it does", "[metrics]") {
  void* volatile p = nullptr;
  CHECK(dial_test::allocations_during([&] { p = ::operator new(24); }) == 1);
  ::operator delete(p);
  CHECK(dial_test::allocations_during([&] { p = ::operator new[](8, std::nothrow); }) == 1);
  ::operator delete[](p);
  CHECK(dial_test::allocations_during([&] { p = ::operator new(100, std::align_val_t(64)); }) == 1);
  CHECK(reinterpret_cast<std::uintptr_t>(p) % 64 == 0);
  ::operator delete(p, std::align_val_t(64));
  const long mallocs = dial_test::allocations_during([&] { p = std::malloc(40); });
  std::free(p);
  CHECK(mallocs == (dial_test::kCountsMalloc ? 1 : 0));
#if defined(__GLIBC__) && !defined(DIAL_TEST_SANITIZED)
  CHECK(dial_test::kCountsMalloc);  // the Release build of the test suite counts malloc
#endif
}

TEST_CASE("evaluate allocates nothing per step", "[metrics]") {
  auto allocations = [&](Index horizon) {
    LineEnv<true> env(horizon);
    dial::Generator gen(6);
    auto act = [](const Observation&, Action& out) { out(0) = 0.0; };  // never terminates: full horizon
    const long before = dial_test::allocations();
    const auto stats = metrics::evaluate(env, act, gen, 2);
    const long after = dial_test::allocations();
    CHECK(stats[0].length == horizon);
    return after - before;
  };
  const long short_run = allocations(10);
  const long long_run = allocations(5000);
  CHECK(short_run > 0);  // the counter works: the result vector and the histogram are allocated once
  CHECK(long_run == short_run);
}

// ---- The shipped classic environments (include/dial/envs): evaluate() against a hand-written rollout loop.

namespace {

/// Runs `episodes` episodes by hand with the same generator stream and checks evaluate() bit for bit.
template <class Env>
void check_against_manual_rollout(const Env& prototype, const typename Env::Action& action, std::uint64_t seed) {
  Env env = prototype, manual = prototype;
  dial::Generator gen(seed), manual_gen(seed);
  const auto stats = metrics::evaluate(env, [&](const typename Env::Observation&) { return action; }, gen, 3);
  const auto axes = prototype.primary_dimensions();
  metrics::VisitationHistogram h(axes);
  for (const auto& s : stats) {
    auto observation = manual.reset(manual_gen);
    h.clear();
    h.add(observation);
    double rr = 0.0, cr = 0.0;
    Index n = 0;
    bool terminated = false;
    while (n < prototype.max_episode_steps()) {
      const auto step = manual.step(action);
      rr += step.reward;
      cr += step.cost(0);
      ++n;
      h.add(step.observation);
      observation = step.observation;
      if (step.terminated || step.truncated) {
        terminated = step.terminated;
        break;
      }
    }
    CHECK(s.reward_return == rr);
    CHECK(s.cost_return(0) == cr);
    CHECK(s.length == n);
    CHECK(s.terminated == terminated);
    CHECK(s.state_entropy == h.entropy());
    // SE is bounded by the log of the number of cells and of the number of states.
    const auto cells = static_cast<double>(axes[0].bins * axes[1].bins);
    CHECK(s.state_entropy <= std::log(std::min(cells, static_cast<double>(n + 1))) + 1e-12);
    CHECK(s.state_entropy >= 0.0);
  }
}

template <class Env>
long allocations_of_evaluation(const Env& env_prototype, const typename Env::Action& action) {
  Env env = env_prototype;
  dial::Generator gen(9);
  auto act = [&action](const typename Env::Observation&, typename Env::Action& out) { out = action; };
  const long before = dial_test::allocations();
  const auto stats = metrics::evaluate(env, act, gen, 2);
  return dial_test::allocations() - before;
}

}  // namespace

TEST_CASE("evaluate on MountainCar, CartPole and BasicNav matches a hand-written rollout", "[metrics]") {
  static_assert(dial::HasPrimaryDimensions<dial::envs::MountainCar>);
  static_assert(dial::HasPrimaryDimensions<dial::envs::CartPole>);
  static_assert(dial::HasPrimaryDimensions<dial::envs::BasicNav>);
  check_against_manual_rollout(dial::envs::MountainCar{}, dial::envs::MountainCar::Action(-0.7), 21);
  check_against_manual_rollout(dial::envs::CartPole{}, dial::envs::CartPole::Action(0.3), 22);
  check_against_manual_rollout(dial::envs::BasicNav{}, dial::envs::BasicNav::Action(0.5, -0.2), 23);
}

TEST_CASE("evaluate on the classic environments allocates nothing per step", "[metrics]") {
  dial::envs::MountainCarParams short_car, long_car;
  short_car.max_episode_steps = 20;
  long_car.max_episode_steps = 400;
  const dial::envs::MountainCar::Action idle(0.0);
  CHECK(allocations_of_evaluation(dial::envs::MountainCar(long_car), idle) ==
        allocations_of_evaluation(dial::envs::MountainCar(short_car), idle));
  dial::envs::BasicNavParams short_nav, long_nav;
  short_nav.max_episode_steps = 20;
  long_nav.max_episode_steps = 1200;
  const dial::envs::BasicNav::Action still(0.0, 0.0);
  CHECK(allocations_of_evaluation(dial::envs::BasicNav(long_nav), still) ==
        allocations_of_evaluation(dial::envs::BasicNav(short_nav), still));
  dial::envs::CartPoleParams short_pole, long_pole;
  short_pole.max_episode_steps = 20;
  long_pole.max_episode_steps = 400;
  const dial::envs::CartPole::Action rest(0.0);  // the pole hangs at rest: full-length episodes
  CHECK(allocations_of_evaluation(dial::envs::CartPole(long_pole), rest) ==
        allocations_of_evaluation(dial::envs::CartPole(short_pole), rest));
}
