// CartPole swing-up with the pole angle observed as (cos theta, sin theta): the same task, an observation a network can use.
// Reference: include/dial/envs/cart_pole.hpp (ENVIRONMENTS.md section 2); docs/learning.md ("CartPole angle features").
#pragma once

#include <cmath>
#include <utility>

#include "dial/concepts.hpp"
#include "dial/core/random.hpp"
#include "dial/core/step.hpp"
#include "dial/core/types.hpp"
#include "dial/envs/cart_pole.hpp"

namespace dial::envs {

/// CartPole with observation (x, x_dot, cos theta, sin theta, theta_dot). CartPole reports theta wrapped to
/// (-pi, pi], and the swing-up starts at theta = pi, exactly on the wrap: a network sees the hanging pole jump
/// between +pi and -pi. The features are continuous there. Dynamics, reward, cost, constraint features and the
/// time limit are the wrapped environment's, step for step (RR and CR are unchanged), and reset draws the same
/// states from the same generator.
///
/// It has no primary_dimensions(): the SE metric's pole-angle axis is theta itself, which is not an entry of
/// this observation. Evaluate SE on the wrapped CartPole, or pass EvaluationOptions::axes on (x, sin theta).
class CartPoleAngleFeatures {
 public:
  using Observation = Eigen::Matrix<double, 5, 1>;
  using Action = CartPole::Action;

  explicit CartPoleAngleFeatures(CartPole env = CartPole{}) : env_(std::move(env)) {}
  explicit CartPoleAngleFeatures(const CartPoleParams& params) : env_(params) {}

  [[nodiscard]] static constexpr Index observation_dim() noexcept { return 5; }
  [[nodiscard]] static constexpr Index action_dim() noexcept { return 1; }
  [[nodiscard]] Vector action_low() const { return env_.action_low(); }
  [[nodiscard]] Vector action_high() const { return env_.action_high(); }
  [[nodiscard]] Index max_episode_steps() const noexcept { return env_.max_episode_steps(); }
  [[nodiscard]] static constexpr Index constraint_count() noexcept { return 1; }

  Observation reset(Generator& gen) { return features(env_.reset(gen)); }

  Step<Observation> step(const Action& action) {
    const auto s = env_.step(action);
    Step<Observation> out;
    out.observation = features(s.observation);
    out.reward = s.reward;
    out.cost = s.cost;
    out.terminated = s.terminated;
    out.truncated = s.truncated;
    out.features = s.features;
    return out;
  }

  /// The per-step true cost of a feature observation (the red lines act on x, entry 0 in both observations).
  [[nodiscard]] double true_cost(const Observation& observation) const noexcept {
    return std::abs(observation(0)) > env_.params().red_line ? 1.0 : 0.0;
  }

  /// CartPole observation (x, x_dot, theta, theta_dot) -> (x, x_dot, cos theta, sin theta, theta_dot).
  [[nodiscard]] static Observation features(const CartPole::Observation& o) noexcept {
    Observation f;
    f << o(0), o(1), std::cos(o(2)), std::sin(o(2)), o(3);
    return f;
  }
  /// The inverse map: theta = atan2(sin, cos) in (-pi, pi] (CartPole's wrapped observation).
  [[nodiscard]] static CartPole::Observation angle_observation(const Observation& f) noexcept {
    CartPole::Observation o;
    o << f(0), f(1), std::atan2(f(3), f(2)), f(4);
    return o;
  }

  /// The wrapped environment (its state, parameters and set_state()).
  [[nodiscard]] CartPole& env() noexcept { return env_; }
  [[nodiscard]] const CartPole& env() const noexcept { return env_; }
  [[nodiscard]] const CartPoleParams& params() const noexcept { return env_.params(); }
  /// The current observation, from the wrapped environment's state.
  [[nodiscard]] Observation observation() const noexcept { return features(env_.observation()); }

 private:
  CartPole env_;
};

static_assert(Environment<CartPoleAngleFeatures>);

}  // namespace dial::envs
