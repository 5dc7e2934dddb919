// CartPoleAngleFeatures: the same CartPole episode step for step, with the angle observed as (cos, sin).
// Reference: include/dial/envs/cart_pole_features.hpp; include/dial/envs/cart_pole.hpp.
#include <catch2/catch.hpp>

#include <cmath>
#include <numbers>

#include "dial/envs/cart_pole.hpp"
#include "dial/envs/cart_pole_features.hpp"
#include "dial/rl/rollout.hpp"

using dial::Index;
using dial::envs::CartPole;
using dial::envs::CartPoleAngleFeatures;

TEST_CASE("CartPoleAngleFeatures: the wrapped episode step for step, features continuous at theta = pi", "[rl]") {
  static_assert(dial::Environment<CartPoleAngleFeatures>);
  CartPole plain;
  CartPoleAngleFeatures wrapped;
  CHECK(wrapped.observation_dim() == 5);
  CHECK(wrapped.action_dim() == 1);
  CHECK(wrapped.max_episode_steps() == plain.max_episode_steps());
  CHECK(wrapped.action_low() == plain.action_low());
  CHECK(wrapped.action_high() == plain.action_high());

  dial::Generator g1(11), g2(11), actions(12);
  auto o = plain.reset(g1);
  auto f = wrapped.reset(g2);
  CHECK(f == CartPoleAngleFeatures::features(o));
  CHECK(f(2) == std::cos(o(2)));
  CHECK(f(3) == std::sin(o(2)));
  Index steps = 0;
  double rr = 0, cr = 0;
  for (;;) {
    CartPole::Action a;
    a(0) = actions.uniform(-1.5, 1.5);  // also outside the box: both clip the same way
    const auto s = plain.step(a);
    const auto w = wrapped.step(a);
    ++steps;
    REQUIRE(w.observation == CartPoleAngleFeatures::features(s.observation));
    REQUIRE(w.reward == s.reward);
    REQUIRE(w.cost == s.cost);
    REQUIRE(w.terminated == s.terminated);
    REQUIRE(w.truncated == s.truncated);
    REQUIRE(w.features.size() == s.features.size());
    CHECK(wrapped.true_cost(w.observation) == plain.true_cost(s.observation));
    const auto back = CartPoleAngleFeatures::angle_observation(w.observation);
    REQUIRE(back(0) == s.observation(0));
    REQUIRE(std::abs(back(2) - s.observation(2)) < 1e-12);
    rr += w.reward;
    cr += w.cost(0);
    if (w.truncated || w.terminated) break;
  }
  CHECK(steps == plain.max_episode_steps());
  CHECK(wrapped.env().state() == plain.state());
  CHECK(wrapped.observation() == CartPoleAngleFeatures::features(plain.observation()));
  CHECK(rr > 0.0);
  CHECK(cr >= 0.0);

  // Across the wrap: theta = pi - 1e-9 and -pi + 1e-9 are 2e-9 apart in features, 2 pi apart in CartPole.
  CartPole::Observation s1, s2;
  s1 << 0, 0, std::numbers::pi - 1e-9, 0;
  s2 << 0, 0, -std::numbers::pi + 1e-9, 0;
  CHECK((CartPoleAngleFeatures::features(s1) - CartPoleAngleFeatures::features(s2)).norm() < 1e-8);

  // The parameters reach the wrapped environment; bad actions still raise.
  dial::envs::CartPoleParams params;
  params.max_episode_steps = 7;
  params.red_line = 0.0;
  CartPoleAngleFeatures short_env(params);
  CHECK(short_env.max_episode_steps() == 7);
  CHECK(short_env.params().red_line == 0.0);
  dial::Generator g3(1);
  short_env.reset(g3);
  CartPole::Action bad;
  bad(0) = std::nan("");
  CHECK_THROWS_AS(short_env.step(bad), dial::Error);
}

TEST_CASE("CartPoleAngleFeatures works with the rollout collector", "[rl]") {
  struct Zero {
    Index observation_dim() const { return 5; }
    Index action_dim() const { return 1; }
    void act(dial::VectorCRef, dial::Generator&, dial::VectorRef out) const { out.setZero(); }
    void act_deterministic(dial::VectorCRef, dial::VectorRef out) const { out.setZero(); }
    double log_prob(dial::VectorCRef, dial::VectorCRef) const { return 0.0; }
    void log_prob(dial::MatrixCRef, dial::MatrixCRef, dial::VectorRef out) const { out.setZero(); }
  };
  static_assert(dial::Policy<Zero>);
  dial::rl::RolloutCollector<CartPoleAngleFeatures> collector(CartPoleAngleFeatures{}, 2, 3);
  dial::RolloutBuffer buffer(5, 1, 1, 1000);
  collector.collect(Zero{}, 900, buffer);
  CHECK(buffer.size() == 900);
  for (Index t = 0; t < buffer.size(); ++t) {
    const auto row = buffer.observations().row(t);
    REQUIRE(std::abs(row(2) * row(2) + row(3) * row(3) - 1.0) < 1e-12);
  }
  CHECK(collector.finished_episodes().size() == 2);  // 450 steps per copy: one 400-step episode each
}
