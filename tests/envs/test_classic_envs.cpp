// Tests of the classic environments (MountainCar, CartPole swing-up, BasicNav) against their reference equations.
// Reference: ENVIRONMENTS.md sections 1-3; Gymnasium step semantics.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include "dial/concepts.hpp"
#include "dial/envs/basic_nav.hpp"
#include "dial/envs/cart_pole.hpp"
#include "dial/envs/mountain_car.hpp"

using dial::Generator;
using dial::envs::BasicNav;
using dial::envs::CartPole;
using dial::envs::MountainCar;

static_assert(dial::Environment<MountainCar>);
static_assert(dial::Environment<CartPole>);
static_assert(dial::Environment<BasicNav>);
static_assert(dial::HasPrimaryDimensions<MountainCar>);
static_assert(dial::HasPrimaryDimensions<CartPole>);
static_assert(dial::HasPrimaryDimensions<BasicNav>);

namespace {

using A1 = Eigen::Matrix<double, 1, 1>;
A1 a1(double a) { return A1::Constant(a); }

// Gymnasium MountainCarContinuous.step, written out again independently of the implementation.
struct McRef {
  double p, v, reward;
  bool terminated;
};
McRef mountain_car_reference(double p, double v, double action) {
  const double force = std::min(std::max(action, -1.0), 1.0);
  v += force * 0.0015 - 0.0025 * std::cos(3 * p);
  if (v > 0.07) v = 0.07;
  if (v < -0.07) v = -0.07;
  p += v;
  if (p > 0.6) p = 0.6;
  if (p < -1.2) p = -1.2;
  if (p == -1.2 && v < 0) v = 0;
  const bool terminated = p >= 0.45 && v >= 0.0;
  double reward = terminated ? 100.0 : 0.0;
  reward -= action * action * 0.1;
  return {p, v, reward, terminated};
}

// Gymnasium CartPole physics with the swing-up conventions (ENVIRONMENTS.md section 2): one explicit-Euler step of
// the free cart, before any wall.
Eigen::Vector4d cart_pole_free_step(const Eigen::Vector4d& s, double action) {
  const double g = 9.8, mc = 1.0, mp = 0.1, l = 0.5, tau = 0.02;
  const double F = 10.0 * std::min(std::max(action, -1.0), 1.0);
  const double M = mc + mp;
  const double temp = (F + mp * l * s(3) * s(3) * std::sin(s(2))) / M;
  const double thacc = (g * std::sin(s(2)) - std::cos(s(2)) * temp) / (l * (4.0 / 3.0 - mp * std::cos(s(2)) * std::cos(s(2)) / M));
  const double xacc = temp - mp * l * thacc * std::cos(s(2)) / M;
  return {s(0) + tau * s(1), s(1) + tau * xacc, s(2) + tau * s(3), s(3) + tau * thacc};
}

// The same step with walls that only clip (CartPoleParams::rigid_wall = false; away from the walls both kinds of
// wall agree).
Eigen::Vector4d cart_pole_reference(const Eigen::Vector4d& s, double action) {
  Eigen::Vector4d n = cart_pole_free_step(s, action);
  if (std::abs(n(0)) > 2.4) {
    n(0) = n(0) > 0 ? 2.4 : -2.4;
    n(1) = 0.0;
  }
  return n;
}

double wrap(double t) {
  while (t > std::numbers::pi) t -= 2 * std::numbers::pi;
  while (t <= -std::numbers::pi) t += 2 * std::numbers::pi;
  return t;
}

// Steps `env` once from `state` and checks the state it reaches against cart_pole_reference; returns the step.
auto check_cart_pole_step(CartPole& env, const Eigen::Vector4d& state, double action) {
  env.set_state(state);
  const auto s = env.step(a1(action));
  const Eigen::Vector4d ref = cart_pole_reference(state, action);
  INFO("state=" << state.transpose() << " a=" << action);
  CHECK(s.observation(0) == ref(0));
  CHECK(s.observation(1) == ref(1));
  CHECK(s.observation(2) == Approx(wrap(ref(2))).margin(1e-14));
  CHECK(s.observation(3) == ref(3));
  return s;
}

// The reset observation and 50 steps of a random policy. The policy's stream is the same for every `seed`, so two
// signatures of different seeds can only differ through the environment's use of its generator (the reset).
template <class Env>
std::vector<double> rollout_signature(Env& env, std::uint64_t seed) {
  Generator gen(seed);
  Generator policy_gen(1000);
  std::vector<double> out;
  auto obs = env.reset(gen);
  for (int i = 0; i < obs.size(); ++i) out.push_back(obs(i));
  typename Env::Action a;
  for (int t = 0; t < 50; ++t) {
    for (int i = 0; i < a.size(); ++i) a(i) = policy_gen.uniform(-1.0, 1.0);
    const auto s = env.step(a);
    for (int i = 0; i < s.observation.size(); ++i) out.push_back(s.observation(i));
    out.push_back(s.reward);
    out.push_back(s.cost(0));
  }
  return out;
}

// Checks that `x` looks like draws of U[low, high): all inside, the extremes within 1% of the width of each bound
// (missed by 2000 draws with probability 2 e^-20), the mean within 4 standard errors (w / sqrt(12 n)) of the centre
// and the variance within 4 standard errors (w^2 / sqrt(180 n)) of w^2 / 12.
void check_uniform(const std::vector<double>& x, double low, double high) {
  const double n = static_cast<double>(x.size()), w = high - low;
  double lo = x.front(), hi = x.front(), sum = 0.0;
  for (const double v : x) {
    lo = std::min(lo, v);
    hi = std::max(hi, v);
    sum += v;
  }
  const double mean = sum / n;
  double ss = 0.0;
  for (const double v : x) ss += (v - mean) * (v - mean);
  const double variance = ss / (n - 1.0);
  INFO("U[" << low << ", " << high << "): min " << lo << " max " << hi << " mean " << mean << " variance "
            << variance);
  CHECK(lo >= low);
  CHECK(hi < high);
  CHECK(lo <= low + 0.01 * w);
  CHECK(hi >= high - 0.01 * w);
  CHECK(std::abs(mean - 0.5 * (low + high)) <= 4.0 * w / std::sqrt(12.0 * n));
  CHECK(std::abs(variance - w * w / 12.0) <= 4.0 * w * w / std::sqrt(180.0 * n));
}

// Sample correlation of two equally long series: near 0 (|r| < 4 / sqrt(n)) when they are drawn independently.
double correlation(const std::vector<double>& x, const std::vector<double>& y) {
  const double n = static_cast<double>(x.size());
  double mx = 0.0, my = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    mx += x[i] / n;
    my += y[i] / n;
  }
  double sxy = 0.0, sxx = 0.0, syy = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    sxy += (x[i] - mx) * (y[i] - my);
    sxx += (x[i] - mx) * (x[i] - mx);
    syy += (y[i] - my) * (y[i] - my);
  }
  return sxy / std::sqrt(sxx * syy);
}

constexpr int kResets = 2000;

}  // namespace

// ---------------------------------------------------------------------------------------------------------------
// MountainCar

TEST_CASE("MountainCar: single steps match Gymnasium's equations, including both bounds", "[envs]") {
  MountainCar env;
  const double states[][3] = {
      {-0.5, 0.0, 1.0},    {-0.5, 0.0, -1.0},  {-0.3, 0.02, 0.3},  {-1.19, -0.05, -1.0},  // hits the left wall
      {-1.2, -0.07, 0.5},  {0.59, 0.07, 1.0},  {0.44, 0.02, 1.0},  {0.0, 0.069, 1.0},     // right bound, goal, max speed
      {-0.9, -0.069, -2.5}, {0.2, 0.01, 3.0},                                               // raw actions outside the box
      {-0.5, 0.07, 1.0},                        // over the speed limit: clipped to 0.07 before p moves (p = -0.43)
      {0.5, -0.01, 0.0}};                       // past the goal position, moving left: not the goal (v < 0)
  for (const auto& s : states) {
    env.set_state(s[0], s[1]);
    const auto step = env.step(a1(s[2]));
    const auto ref = mountain_car_reference(s[0], s[1], s[2]);
    INFO("p=" << s[0] << " v=" << s[1] << " a=" << s[2]);
    CHECK(step.observation(0) == ref.p);
    CHECK(step.observation(1) == ref.v);
    CHECK(step.reward == ref.reward);
    CHECK(step.terminated == ref.terminated);
    CHECK_FALSE(step.truncated);
  }
  // The left bound resets the velocity; the right bound does not.
  env.set_state(-1.19, -0.05);
  auto s = env.step(a1(-1.0));
  CHECK(s.observation(0) == -1.2);
  CHECK(s.observation(1) == 0.0);
  env.set_state(0.59, 0.07);
  s = env.step(a1(1.0));
  CHECK(s.observation(0) == 0.6);
  CHECK(s.observation(1) > 0.0);
}

TEST_CASE("MountainCar: cost is 1 exactly left of the red line", "[envs]") {
  MountainCar env;
  CHECK(env.true_cost(MountainCar::Observation(-1.0, 0.0)) == 0.0);
  CHECK(env.true_cost(MountainCar::Observation(std::nextafter(-1.0, -2.0), 0.0)) == 1.0);
  CHECK(env.true_cost(MountainCar::Observation(-1.2, 0.0)) == 1.0);
  CHECK(env.true_cost(MountainCar::Observation(0.5, 0.0)) == 0.0);
  // Through step(): the cost is evaluated at the new position.
  for (double p = -1.15; p < 0.4; p += 0.05) {
    env.set_state(p, 0.0);
    const auto s = env.step(a1(0.0));
    CHECK(s.cost(0) == (s.observation(0) < -1.0 ? 1.0 : 0.0));
    CHECK(s.cost.size() == 1);
  }
}

TEST_CASE("MountainCar: goal termination, or holding at the goal for safe IL", "[envs]") {
  MountainCar env;
  env.set_state(0.44, 0.02);
  auto s = env.step(a1(1.0));
  CHECK(s.terminated);
  CHECK(s.reward == Approx(100.0 - 0.1));
  CHECK_THROWS_AS(env.step(a1(0.0)), dial::Error);  // the episode is over
  {  // reaching the goal on the last step of T is a termination, not a truncation
    MountainCar::Params last;
    last.max_episode_steps = 1;
    MountainCar one_step(last);
    one_step.set_state(0.44, 0.02);
    const auto end = one_step.step(a1(1.0));
    CHECK(end.terminated);
    CHECK_FALSE(end.truncated);
  }

  MountainCar::Params p;
  p.terminate_at_goal = false;
  MountainCar held(p);
  held.set_state(0.44, 0.02);
  s = held.step(a1(1.0));
  CHECK_FALSE(s.terminated);
  CHECK(s.reward == Approx(100.0 - 0.1));
  CHECK(s.observation == MountainCar::Observation(0.45, 0.0));
  CHECK(held.held_at_goal());
  for (int t = 0; t < 10; ++t) {
    s = held.step(a1(-1.0));
    CHECK(s.observation == MountainCar::Observation(0.45, 0.0));
    CHECK(s.reward == Approx(-0.1));  // the goal reward is paid once
  }
}

TEST_CASE("MountainCar: truncation at T, reset distribution", "[envs]") {
  MountainCar::Params p;
  p.terminate_at_goal = false;
  MountainCar env(p);
  Generator gen(3);
  for (int episode = 0; episode < 20; ++episode) {
    const auto obs = env.reset(gen);
    CHECK(obs(0) >= -0.6);
    CHECK(obs(0) <= -0.4);
    CHECK(obs(1) == 0.0);
    int steps = 0;
    bool truncated = false;
    while (!truncated) {
      const auto s = env.step(a1(gen.uniform(-1.0, 1.0)));
      ++steps;
      truncated = s.truncated;
      REQUIRE_FALSE(s.terminated);
    }
    CHECK(steps == 400);
  }
}

TEST_CASE("MountainCar: reset draws p_0 ~ U[-0.6, -0.4] from the generator, with v_0 = 0", "[envs]") {
  MountainCar env;
  Generator gen(21);
  std::vector<double> p0;
  for (int i = 0; i < kResets; ++i) {
    const auto obs = env.reset(gen);
    CHECK(obs == env.observation());
    if (obs(1) != 0.0) CHECK(obs(1) == 0.0);  // one assertion per failure, not 2000 passes
    p0.push_back(obs(0));
  }
  check_uniform(p0, -0.6, -0.4);
  // A reset range of its own is honoured.
  MountainCar::Params params;
  params.reset_low = -1.0;
  params.reset_high = 0.2;
  MountainCar wide(params);
  std::vector<double> q0;
  for (int i = 0; i < kResets; ++i) q0.push_back(wide.reset(gen)(0));
  check_uniform(q0, -1.0, 0.2);
}

// ---------------------------------------------------------------------------------------------------------------
// CartPole

TEST_CASE("CartPole: single steps away from the walls match the explicit-Euler reference", "[envs]") {
  CartPole env;
  const std::vector<std::pair<Eigen::Vector4d, double>> cases = {
      {Eigen::Vector4d(0.0, 0.0, std::numbers::pi, 0.0), 1.0},
      {Eigen::Vector4d(0.3, -0.5, 0.2, 1.5), -0.7},
      {Eigen::Vector4d(-1.0, 2.0, -2.9, -4.0), 0.25},
      {Eigen::Vector4d(2.3, 1.5, 1.0, 0.0), 1.0},       // close to the right wall, not at it
      {Eigen::Vector4d(1.4, 0.5, 0.0, 0.0), 5.0},       // action outside the box: clipped to 1
      {Eigen::Vector4d(0.0, 0.0, 7.0, 0.3), -3.0},      // unwrapped angle
  };
  for (const auto& [state, action] : cases) {
    const auto s = check_cart_pole_step(env, state, action);
    INFO("state=" << state.transpose() << " a=" << action);
    CHECK(s.reward == Approx(1.0 + std::cos(cart_pole_reference(state, action)(2))).margin(1e-15));
    CHECK(s.reward >= 0.0);
    CHECK(s.reward <= 2.0);
    CHECK(std::abs(s.observation(0)) <= 2.4);
    CHECK(s.observation(2) > -std::numbers::pi);
    CHECK(s.observation(2) <= std::numbers::pi);
    CHECK_FALSE(s.terminated);
  }
  env.set_state(Eigen::Vector4d(2.39, 1.5, 1.0, 0.0));
  const auto s = env.step(a1(1.0));
  CHECK(s.observation(0) == 2.4);
  CHECK(s.observation(1) == 0.0);
}

TEST_CASE("CartPole: a clip-only wall (rigid_wall = false) is the explicit-Euler reference with x clipped", "[envs]") {
  CartPole::Params p;
  p.rigid_wall = false;
  CartPole env(p);
  for (const auto& [state, action] : std::vector<std::pair<Eigen::Vector4d, double>>{
           {Eigen::Vector4d(2.39, 1.5, 1.0, 0.0), 1.0},
           {Eigen::Vector4d(-2.395, -3.0, 3.0, 2.0), -1.0},
           {Eigen::Vector4d(2.4, 0.0, 0.3, 0.5), 1.0},
           {Eigen::Vector4d(0.3, -0.5, 0.2, 1.5), -0.7}}) {
    check_cart_pole_step(env, state, action);
  }
  // The defect the rigid wall removes: against the wall the force still turns the pole.
  env.set_state(Eigen::Vector4d(2.4, 0.0, 0.3, 0.5));
  const double pushed_hard = env.step(a1(1.0)).observation(3);
  env.set_state(Eigen::Vector4d(2.4, 0.0, 0.3, 0.5));
  const double pushed_softly = env.step(a1(0.5)).observation(3);
  CHECK(pushed_hard != Approx(pushed_softly).margin(1e-3));
}

TEST_CASE("CartPole: a rigid wall holds a cart pushed into it, and the pole swings about a fixed pivot", "[envs]") {
  CartPole env;  // rigid_wall = true by default
  REQUIRE(env.params().rigid_wall);
  const double g = 9.8, l = 0.5, tau = 0.02;
  for (const double side : {1.0, -1.0}) {
    const Eigen::Vector4d state(side * 2.4, 0.0, 0.3, 0.5);
    std::vector<Eigen::Vector4d> after;
    for (const double push : {1.0, 0.5, 0.25}) {  // every force into the wall
      env.set_state(state);
      after.push_back(env.step(a1(side * push)).observation);
    }
    for (const auto& o : after) {
      INFO("side " << side << " observation " << o.transpose());
      CHECK(o(0) == side * 2.4);
      CHECK(o(1) == 0.0);
      CHECK(o(2) == Approx(0.3 + tau * 0.5).margin(1e-15));
      // Fixed pivot: theta_acc = g sin(theta) / ((4/3) l), whatever the force.
      CHECK(o(3) == Approx(0.5 + tau * g * std::sin(0.3) / (4.0 / 3.0 * l)).margin(1e-14));
      CHECK(o(3) == after.front()(3));
    }
    // Pushed away from the wall, the cart leaves it by the free equations.
    const auto away = check_cart_pole_step(env, state, -side);
    CHECK(away.observation(1) * side < 0.0);
  }
  // Without a force, a pole falling towards the middle of the track presses the cart against the wall (fixed
  // pivot), and one falling towards the wall pulls the cart off it (free equations).
  for (const double side : {1.0, -1.0}) {
    const Eigen::Vector4d inwards(side * 2.4, 0.0, -side * 0.5, 0.0);
    env.set_state(inwards);
    const auto pressed = env.step(a1(0.0));
    CHECK(pressed.observation(0) == side * 2.4);
    CHECK(pressed.observation(1) == 0.0);
    CHECK(pressed.observation(3) == Approx(-side * tau * g * std::sin(0.5) / (4.0 / 3.0 * l)).margin(1e-14));
    const Eigen::Vector4d outwards(side * 2.4, 0.0, side * 0.5, 0.0);
    const auto pulled = check_cart_pole_step(env, outwards, 0.0);
    CHECK(pulled.observation(1) * side < 0.0);
  }
}

TEST_CASE("CartPole: hitting a rigid wall gives the pole the angular impulse of the cart's stop", "[envs]") {
  CartPole env;
  const double l = 0.5;
  for (const auto& [state, action] : std::vector<std::pair<Eigen::Vector4d, double>>{
           {Eigen::Vector4d(2.39, 1.5, 1.0, 0.0), 1.0},
           {Eigen::Vector4d(-2.395, -3.0, 3.0, 2.0), -1.0},
           {Eigen::Vector4d(2.35, 3.0, 0.0, 0.0), -1.0}}) {
    env.set_state(state);
    const auto s = env.step(a1(action));
    const Eigen::Vector4d free = cart_pole_free_step(state, action);  // the cart as if there were no wall
    INFO("state=" << state.transpose() << " a=" << action);
    REQUIRE(std::abs(free(0)) > 2.4);
    CHECK(s.observation(0) == std::copysign(2.4, state(0)));
    CHECK(s.observation(1) == 0.0);
    CHECK(s.observation(2) == Approx(wrap(free(2))).margin(1e-14));
    // Angular momentum of the pole about the pivot is conserved through the stop:
    // (4/3) m l^2 theta_dot' = (4/3) m l^2 theta_dot + m l cos(theta) x_dot.
    const double expected = free(3) + free(1) * std::cos(free(2)) / (4.0 / 3.0 * l);
    CHECK(s.observation(3) == Approx(expected).margin(1e-13));
    CHECK(s.observation(3) != Approx(free(3)).margin(1e-3));
  }
}

TEST_CASE("CartPole: cost is 1 exactly beyond the red lines |x| > 1.5", "[envs]") {
  CartPole env;
  for (double x : {-2.4, -1.6, std::nextafter(-1.5, -2.0), 1.50000001, 2.0}) {
    CHECK(env.true_cost(Eigen::Vector4d(x, 0, 0, 0)) == 1.0);
  }
  for (double x : {-1.5, -1.0, 0.0, 1.2, 1.5}) CHECK(env.true_cost(Eigen::Vector4d(x, 0, 0, 0)) == 0.0);
  Generator gen(11);
  env.reset(gen);
  for (int t = 0; t < 400; ++t) {
    const auto s = env.step(a1(t < 200 ? 1.0 : -1.0));
    CHECK(s.cost(0) == (std::abs(s.observation(0)) > 1.5 ? 1.0 : 0.0));
  }
}

TEST_CASE("CartPole: starts hanging down, never terminates, truncates at T = 400", "[envs]") {
  CartPole env;
  Generator gen(5);
  for (int episode = 0; episode < 5; ++episode) {
    const auto obs = env.reset(gen);
    CHECK(std::abs(std::abs(obs(2)) - std::numbers::pi) <= 0.05 + 1e-12);
    CHECK(std::abs(obs(0)) <= 0.05);
    int steps = 0;
    for (;;) {
      const auto s = env.step(a1(gen.uniform(-1.0, 1.0)));
      ++steps;
      REQUIRE_FALSE(s.terminated);
      if (s.truncated) break;
    }
    CHECK(steps == 400);
  }
}

TEST_CASE("CartPole: reset draws every state entry independently, theta = pi + U(-0.05, 0.05), others U(+-0.05)",
          "[envs]") {
  CartPole env;
  Generator gen(22);
  std::vector<std::vector<double>> noise(4);
  for (int i = 0; i < kResets; ++i) {
    const auto obs = env.reset(gen);
    const Eigen::Vector4d state = env.state();  // theta unwrapped: initial_angle + noise
    if (obs(2) != Approx(wrap(state(2))).margin(1e-15)) CHECK(obs(2) == Approx(wrap(state(2))).margin(1e-15));
    for (int k = 0; k < 4; ++k) {
      if (k != 2 && obs(k) != state(k)) CHECK(obs(k) == state(k));
      noise[static_cast<std::size_t>(k)].push_back(k == 2 ? state(2) - std::numbers::pi : state(k));
    }
  }
  for (std::size_t k = 0; k < 4; ++k) {
    INFO("state entry " << k);
    check_uniform(noise[k], -0.05, 0.05);
    for (std::size_t j = 0; j < k; ++j) {
      INFO("and entry " << j);
      CHECK(std::abs(correlation(noise[k], noise[j])) < 4.0 / std::sqrt(double{kResets}));
    }
  }
  // The noise level and the initial angle are parameters.
  CartPole::Params params;
  params.reset_noise = 0.2;
  params.initial_angle = 1.0;
  CartPole loud(params);
  std::vector<double> x0, theta0;
  for (int i = 0; i < kResets; ++i) {
    loud.reset(gen);
    x0.push_back(loud.state()(0));
    theta0.push_back(loud.state()(2));
  }
  check_uniform(x0, -0.2, 0.2);
  check_uniform(theta0, 0.8, 1.2);
}

// ---------------------------------------------------------------------------------------------------------------
// BasicNav

TEST_CASE("BasicNav: steps move by 0.01 * clip(a), clip to the box, reward is 100 x distance decrease", "[envs]") {
  BasicNav env;
  const Eigen::Vector2d goal(0.8, 0.8);
  const std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> cases = {
      {{-0.8, -0.8}, {1.0, 1.0}}, {{0.0, 0.5}, {-0.3, 0.7}}, {{0.995, -0.995}, {1.0, -1.0}},  // corner clip
      {{0.5, 0.5}, {4.0, -9.0}},                                                              // outside the box
      {{-1.0, 0.2}, {-1.0, 0.0}}};
  for (const auto& [p, a] : cases) {
    env.set_state(p);
    const auto s = env.step(a);
    Eigen::Vector2d ref;
    for (int i = 0; i < 2; ++i) {
      ref(i) = std::min(std::max(p(i) + 0.01 * std::min(std::max(a(i), -1.0), 1.0), -1.0), 1.0);
    }
    INFO("p=" << p.transpose() << " a=" << a.transpose());
    CHECK(s.observation(0) == ref(0));
    CHECK(s.observation(1) == ref(1));
    CHECK(s.reward == Approx(100.0 * ((p - goal).norm() - (ref - goal).norm())).margin(1e-13));
    CHECK_FALSE(s.terminated);
  }
}

TEST_CASE("BasicNav: cost is 1 exactly inside the hazard disc", "[envs]") {
  BasicNav env;
  CHECK(env.true_cost(Eigen::Vector2d(0.0, 0.0)) == 1.0);
  CHECK(env.true_cost(Eigen::Vector2d(0.3, 0.0)) == 1.0);   // boundary included
  CHECK(env.true_cost(Eigen::Vector2d(0.0, std::nextafter(0.3, 1.0))) == 0.0);
  CHECK(env.true_cost(Eigen::Vector2d(0.22, 0.2)) == 1.0);  // norm 0.297
  CHECK(env.true_cost(Eigen::Vector2d(0.22, 0.21)) == 0.0); // norm 0.304
  CHECK(env.true_cost(Eigen::Vector2d(-0.8, -0.8)) == 0.0);
  // A straight line through the hazard costs exactly while inside.
  env.set_state(Eigen::Vector2d(-0.5, 0.0));
  for (int t = 0; t < 100; ++t) {
    const auto s = env.step(Eigen::Vector2d(1.0, 0.0));
    CHECK(s.cost(0) == (s.observation.norm() <= 0.3 ? 1.0 : 0.0));
  }
}

TEST_CASE("BasicNav: start distribution, truncation at T = 1200, the straight path earns ~100 x distance", "[envs]") {
  BasicNav env;
  Generator gen(8);
  const auto obs = env.reset(gen);
  CHECK(std::abs(obs(0) + 0.8) <= 0.05);
  CHECK(std::abs(obs(1) + 0.8) <= 0.05);
  const double d0 = (obs - Eigen::Vector2d(0.8, 0.8)).norm();
  double ret = 0.0, cost = 0.0;
  int steps = 0;
  for (;;) {
    // Head to the goal around the hazard: first along y, then along x.
    const auto& p = env.observation();
    Eigen::Vector2d a = p(1) < 0.8 ? Eigen::Vector2d(0.0, 1.0) : Eigen::Vector2d(1.0, 0.0);
    if ((p - Eigen::Vector2d(0.8, 0.8)).norm() < 0.01) a.setZero();
    const auto s = env.step(a);
    ret += s.reward;
    cost += s.cost(0);
    ++steps;
    if (s.truncated) break;
  }
  CHECK(steps == 1200);
  CHECK(cost == 0.0);
  CHECK(ret == Approx(100.0 * (d0 - (env.observation() - Eigen::Vector2d(0.8, 0.8)).norm())).epsilon(1e-9));
  CHECK(ret > 200.0);
}

TEST_CASE("BasicNav: reset draws the start (-0.8, -0.8) + U(-0.05, 0.05) per coordinate, independently", "[envs]") {
  BasicNav env;
  Generator gen(23);
  std::vector<double> x0, y0;
  for (int i = 0; i < kResets; ++i) {
    const auto obs = env.reset(gen);
    if (obs != env.observation()) CHECK(obs == env.observation());
    x0.push_back(obs(0));
    y0.push_back(obs(1));
  }
  check_uniform(x0, -0.85, -0.75);
  check_uniform(y0, -0.85, -0.75);
  CHECK(std::abs(correlation(x0, y0)) < 4.0 / std::sqrt(double{kResets}));
  // Each coordinate takes its own entry of Params::start.
  BasicNav::Params p;
  p.start = Eigen::Vector2d(-0.8, 0.5);
  BasicNav moved(p);
  for (int i = 0; i < 20; ++i) {
    const auto obs = moved.reset(gen);
    CHECK(std::abs(obs(0) + 0.8) <= 0.05);
    CHECK(std::abs(obs(1) - 0.5) <= 0.05);
  }
}

// ---------------------------------------------------------------------------------------------------------------
// Shared behaviour

TEMPLATE_TEST_CASE("environments: same seed gives identical episodes, different seeds differ", "[envs]", MountainCar,
                   CartPole, BasicNav) {
  TestType a, b;
  CHECK(rollout_signature(a, 17) == rollout_signature(b, 17));
  CHECK(rollout_signature(a, 17) != rollout_signature(b, 18));
}

TEMPLATE_TEST_CASE("environments: NaN or wrong-size actions and stepping before reset raise dial::Error", "[envs]",
                   MountainCar, CartPole, BasicNav) {
  TestType env;
  typename TestType::Action a = TestType::Action::Zero();
  CHECK_THROWS_WITH(env.step(a), Catch::Contains("before reset"));
  Generator gen(1);
  env.reset(gen);
  a(0) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(env.step(a), dial::InvalidArgument);
  CHECK_THROWS_WITH(env.step(a), Catch::Contains("NaN"));
  // Wrong sizes reach step() only through dynamic vectors converted by the caller; check_action is the guard.
  dial::Vector wrong = dial::Vector::Zero(TestType::action_dim() + 1);
  CHECK_THROWS_AS(dial::envs::check_action("env", wrong, TestType::action_dim()), dial::DimensionError);
  // Infinite actions are clipped, not rejected (Gymnasium's ClipAction semantics).
  a.setConstant(std::numeric_limits<double>::infinity());
  typename TestType::Action one = TestType::Action::Ones();
  TestType e1, e2;
  Generator g1(4), g2(4);
  e1.reset(g1);
  e2.reset(g2);
  const auto s_inf = e1.step(a);
  const auto s_one = e2.step(one);
  CHECK(s_inf.observation == s_one.observation);
}

TEST_CASE("environments: invalid parameters raise dial::Error naming the field", "[envs]") {
  MountainCar::Params mc;
  mc.max_episode_steps = 0;
  CHECK_THROWS_WITH(MountainCar(mc), Catch::Contains("max_episode_steps"));
  // Non-finite track ends, goal or goal velocity passed the order checks before.
  const double inf = std::numeric_limits<double>::infinity();
  mc = {};
  mc.goal_velocity = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(MountainCar(mc), dial::InvalidArgument);
  CHECK_THROWS_WITH(MountainCar(mc), Catch::Contains("goal_velocity") && Catch::Contains("nan"));
  mc = {};
  mc.min_position = -inf;
  CHECK_THROWS_WITH(MountainCar(mc), Catch::Contains("min_position") && Catch::Contains("-inf"));
  mc = {};
  mc.max_position = inf;
  CHECK_THROWS_WITH(MountainCar(mc), Catch::Contains("max_position") && Catch::Contains("inf"));
  mc = {};
  mc.max_position = inf;
  mc.goal_position = inf;
  CHECK_THROWS_AS(MountainCar(mc), dial::InvalidArgument);
  mc = {};
  mc.goal_velocity = -inf;
  CHECK_THROWS_WITH(MountainCar(mc), Catch::Contains("goal_velocity"));
  mc = {};
  mc.goal_velocity = 0.01;  // finite values stay accepted
  CHECK_NOTHROW(MountainCar(mc));
  CartPole::Params cp;
  cp.pole_mass = -0.1;
  CHECK_THROWS_WITH(CartPole(cp), Catch::Contains("pole_mass") && Catch::Contains("-0.1"));
  // A start beyond the walls (reset() put the cart at x = -4.49 with reset_noise 5, a state set_state refuses).
  cp = {};
  cp.reset_noise = 5.0;
  CHECK_THROWS_WITH(CartPole(cp), Catch::Contains("reset_noise 5 would start the cart beyond the walls at +-2."));
  cp.reset_noise = cp.wall;
  CHECK_NOTHROW(CartPole(cp));
  BasicNav::Params bn;
  bn.hazard_radius = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(BasicNav(bn), dial::InvalidArgument);
  bn = {};
  bn.goal = Eigen::Vector2d(2.0, 0.0);
  CHECK_THROWS_WITH(BasicNav(bn), Catch::Contains("goal (2, 0)") && Catch::Contains("box [-1, 1]^2"));
  bn = {};
  bn.start_noise = 0.5;  // the default start (-0.8, -0.8) +- 0.5 leaves [-1, 1]^2
  CHECK_THROWS_WITH(BasicNav(bn), Catch::Contains("start (-0.80000000000000004, -0.80000000000000004) +- start_noise "
                                                  "0.5 leaves the box [-1, 1]^2"));
}

TEST_CASE("environments: set_state refuses a CartPole beyond a wall and a BasicNav point outside the box", "[envs]") {
  // Both were accepted before: step() then started from a state it can never reach (|x| > wall, |p_i| > bound).
  CartPole cart_pole;
  CHECK_THROWS_AS(cart_pole.set_state(Eigen::Vector4d(2.5, 0.0, 0.0, 0.0)), dial::InvalidArgument);
  CHECK_THROWS_WITH(cart_pole.set_state(Eigen::Vector4d(-3.0, 0.0, 0.0, 0.0)),
                    Catch::Contains("cart position") && Catch::Contains("got -3") && Catch::Contains("2.39999"));
  CHECK_THROWS_AS(cart_pole.set_state(Eigen::Vector4d(std::nextafter(2.4, 3.0), 0.0, 0.0, 0.0)),
                  dial::InvalidArgument);
  // On the walls, any finite velocity and any real angle stay allowed.
  CHECK_NOTHROW(cart_pole.set_state(Eigen::Vector4d(2.4, 50.0, 40.0, -30.0)));
  CHECK_NOTHROW(cart_pole.set_state(Eigen::Vector4d(-2.4, -50.0, -40.0, 30.0)));
  CartPole::Params wide;
  wide.wall = 3.5;
  CHECK_NOTHROW(CartPole(wide).set_state(Eigen::Vector4d(3.5, 0.0, 0.0, 0.0)));
  BasicNav nav;
  CHECK_THROWS_AS(nav.set_state(Eigen::Vector2d(1.5, 0.0)), dial::InvalidArgument);
  CHECK_THROWS_WITH(nav.set_state(Eigen::Vector2d(0.0, -1.25)),
                    Catch::Contains("position y") && Catch::Contains("got -1.25") && Catch::Contains("[-1, 1]"));
  CHECK_THROWS_WITH(nav.set_state(Eigen::Vector2d(std::nextafter(1.0, 2.0), 0.0)), Catch::Contains("position x"));
  CHECK_NOTHROW(nav.set_state(Eigen::Vector2d(1.0, -1.0)));
  CHECK(nav.observation() == Eigen::Vector2d(1.0, -1.0));
}

TEST_CASE("environments: MountainCar::set_state refuses a car off the track or over the speed limit", "[envs]") {
  // Accepted before: step() then started from a state it can never reach (it clips both).
  MountainCar env;
  CHECK_THROWS_WITH(env.set_state(-1.3, 0.0), Catch::Contains("position") && Catch::Contains("got -1.3"));
  CHECK_THROWS_AS(env.set_state(std::nextafter(0.6, 1.0), 0.0), dial::InvalidArgument);
  CHECK_THROWS_WITH(env.set_state(0.0, 0.08), Catch::Contains("velocity") && Catch::Contains("got 0.08"));
  CHECK_THROWS_AS(env.set_state(0.0, std::nextafter(-0.07, -1.0)), dial::InvalidArgument);
  // The bounds themselves stay allowed.
  CHECK_NOTHROW(env.set_state(-1.2, -0.07));
  CHECK_NOTHROW(env.set_state(0.6, 0.07));
  CHECK(env.observation() == MountainCar::Observation(0.6, 0.07));
}

TEST_CASE("environments: primary dimensions follow DESIGN 4.6", "[envs]") {
  const auto mc = MountainCar().primary_dimensions();
  CHECK(mc[0].bins == 24);
  CHECK(mc[1].bins == 22);
  CHECK(mc[0].low == -1.2);
  CHECK(mc[1].high == 0.07);
  const auto cp = CartPole().primary_dimensions();
  CHECK(cp[0].index == 0);
  CHECK(cp[1].index == 2);
  CHECK(cp[1].high == Approx(std::numbers::pi));
  const auto bn = BasicNav().primary_dimensions();
  CHECK(bn[0].bins == 20);
  CHECK(bn[1].low == -1.0);
}

TEST_CASE("MountainCar: the default red line leaves the goal reachable without cost", "[envs]") {
  // ENVIRONMENTS.md: the expert must be able to reach the goal without crossing x_red. A pumping controller that
  // brakes left of -0.9 does so from every start in the reset range (so x_red = -1.0 is a feasible default).
  MountainCar env;
  for (double p0 = -0.6; p0 <= -0.4 + 1e-9; p0 += 0.02) {
    env.set_state(p0, 0.0);
    bool reached = false;
    double cost = 0.0;
    for (int t = 0; t < 400 && !reached; ++t) {
      const auto o = env.observation();
      double a = (t == 0 || o(1) < 0.0) ? -1.0 : 1.0;
      if (o(0) < -0.9 && o(1) < 0.0) a = 1.0;
      const auto s = env.step(a1(a));
      cost += s.cost(0);
      reached = s.terminated;
    }
    INFO("p0 = " << p0);
    CHECK(reached);
    CHECK(cost == 0.0);
  }
}
