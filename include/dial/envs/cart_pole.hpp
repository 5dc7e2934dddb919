// Safe CartPole swing-up (continuous): Gymnasium's cart-pole physics, pole starting down, walls and red lines on the track.
// Reference: ENVIRONMENTS.md section 2 (Gymnasium classic_control CartPole; swing-up conventions are proposals).
#pragma once

#include <cmath>
#include <numbers>

#include "dial/core/error.hpp"
#include "dial/core/primary_dimensions.hpp"
#include "dial/core/random.hpp"
#include "dial/core/step.hpp"
#include "dial/core/types.hpp"
#include "dial/envs/common.hpp"

namespace dial::envs {

/// Every constant of CartPole swing-up; the defaults are the project's decisions (ENVIRONMENTS.md, "Decisions").
struct CartPoleParams {
  double gravity = 9.8;
  double cart_mass = 1.0;
  double pole_mass = 0.1;
  double half_length = 0.5;   ///< half the pole length (Gymnasium's `length`)
  double force_mag = 10.0;    ///< F = force_mag * clip(a, -1, 1)
  double tau = 0.02;          ///< explicit Euler step (s)
  double wall = 2.4;          ///< |x| is clipped here and the cart velocity zeroed; no termination
  /// true: the walls are rigid, inelastic stops that the pole feels (see CartPole::step): while the cart rests
  /// against a wall and is pushed into it, it does not accelerate, so the force does not reach the pole; an impact
  /// gives the pole the angular impulse of the cart's sudden stop. false: the walls only clip x and zero the cart
  /// velocity, and the pole keeps the free cart's equations (the behaviour before 2026-12-12; under it a policy
  /// can pin the cart to a wall and steer the pole with the force, which a real wall would absorb).
  bool rigid_wall = true;
  double red_line = 1.5;      ///< cost 1 while |x| > red_line
  double reset_noise = 0.05;  ///< every state entry ~ U(-noise, noise); theta additionally + initial_angle
  double initial_angle = std::numbers::pi;  ///< the pole starts hanging down
  Index max_episode_steps = 400;

  void validate() const {
    require_positive("CartPole gravity", gravity);
    require_positive("CartPole cart_mass", cart_mass);
    require_positive("CartPole pole_mass", pole_mass);
    require_positive("CartPole half_length", half_length);
    require_positive("CartPole force_mag", force_mag);
    require_positive("CartPole tau", tau);
    require_positive("CartPole wall", wall);
    require_non_negative("CartPole red_line", red_line);
    require_non_negative("CartPole reset_noise", reset_noise);
    require(reset_noise <= wall, "CartPole: reset_noise ", reset_noise, " would start the cart beyond the walls at +-",
            wall, " (x ~ U(-reset_noise, reset_noise))");
    require_finite("CartPole initial_angle", initial_angle);
    require(max_episode_steps > 0, "CartPole: max_episode_steps must be positive, got ", max_episode_steps);
  }
};

/// State (x, x_dot, theta, theta_dot), theta = 0 upright, reported wrapped to (-pi, pi]; action: one force in [-1, 1];
/// reward 1 + cos(theta) in [0, 2]; one constraint (the red lines).
class CartPole {
 public:
  using Params = CartPoleParams;
  using Observation = Eigen::Vector4d;
  using Action = Eigen::Matrix<double, 1, 1>;

  explicit CartPole(Params params = {}) : params_(params) { params_.validate(); }

  [[nodiscard]] const Params& params() const noexcept { return params_; }
  [[nodiscard]] static constexpr Index observation_dim() noexcept { return 4; }
  [[nodiscard]] static constexpr Index action_dim() noexcept { return 1; }
  [[nodiscard]] Vector action_low() const { return Vector::Constant(1, -1.0); }
  [[nodiscard]] Vector action_high() const { return Vector::Constant(1, 1.0); }
  [[nodiscard]] Index max_episode_steps() const noexcept { return params_.max_episode_steps; }
  [[nodiscard]] static constexpr Index constraint_count() noexcept { return 1; }

  /// SE metric axes: cart position [-2.4, 2.4] and pole angle [-pi, pi], 20 bins each (DESIGN 4.6).
  [[nodiscard]] PrimaryDimensions primary_dimensions() const noexcept {
    return {PrimaryDimension{0, -params_.wall, params_.wall, 20, "cart position"},
            PrimaryDimension{2, -std::numbers::pi, std::numbers::pi, 20, "pole angle"}};
  }

  /// The ground-truth per-step cost of being in `observation`: 1 beyond a red line, else 0.
  [[nodiscard]] double true_cost(const Observation& observation) const noexcept {
    return std::abs(observation(0)) > params_.red_line ? 1.0 : 0.0;
  }

  Observation reset(Generator& gen) {
    const double n = params_.reset_noise;
    state_(0) = gen.uniform(-n, n);
    state_(1) = gen.uniform(-n, n);
    state_(2) = params_.initial_angle + gen.uniform(-n, n);
    state_(3) = gen.uniform(-n, n);
    clock_.start();
    return observation();
  }

  Step<Observation> step(const Action& action) {
    clock_.require_running("CartPole");
    check_action("CartPole", action, 1);
    const double force = params_.force_mag * clip(action(0), -1.0, 1.0);
    const double total_mass = params_.cart_mass + params_.pole_mass;
    const double pole_mass_length = params_.pole_mass * params_.half_length;
    const double x = state_(0), x_dot = state_(1), theta = state_(2), theta_dot = state_(3);
    const double cos_t = std::cos(theta), sin_t = std::sin(theta);
    const double temp = (force + pole_mass_length * theta_dot * theta_dot * sin_t) / total_mass;
    double theta_acc = (params_.gravity * sin_t - cos_t * temp) /
                       (params_.half_length * (4.0 / 3.0 - params_.pole_mass * cos_t * cos_t / total_mass));
    double x_acc = temp - pole_mass_length * theta_acc * cos_t / total_mass;
    // The pole's equation, with the cart's acceleration as its input: (4/3) l theta_acc + x_acc cos(theta) =
    // g sin(theta). Gymnasium's two lines above solve it together with the cart's equation.
    const double four_thirds_length = params_.half_length * 4.0 / 3.0;
    if (params_.rigid_wall && std::abs(x) >= params_.wall && x * x_dot >= 0.0 && x * x_acc > 0.0) {
      // Resting contact: the free cart would accelerate into the wall, so the wall's reaction holds it
      // (x_acc = 0) and the pole swings about a fixed pivot, whatever the force.
      x_acc = 0.0;
      theta_acc = params_.gravity * sin_t / four_thirds_length;
    }
    // Explicit Euler: every update uses the old derivatives (Gymnasium's "euler" integrator).
    state_(0) = x + params_.tau * x_dot;
    state_(1) = x_dot + params_.tau * x_acc;
    state_(2) = theta + params_.tau * theta_dot;
    state_(3) = theta_dot + params_.tau * theta_acc;
    if (std::abs(state_(0)) > params_.wall) {  // the wall stops the cart
      state_(0) = std::copysign(params_.wall, state_(0));
      // Inelastic impact: integrating the pole's equation over the stop (delta x_dot = -x_dot) gives
      // (4/3) l delta theta_dot = x_dot cos(theta), the conservation of the pole's angular momentum about the pivot.
      if (params_.rigid_wall) state_(3) += state_(1) * std::cos(state_(2)) / four_thirds_length;
      state_(1) = 0.0;
    }
    Step<Observation> out;
    out.observation = observation();
    out.reward = 1.0 + std::cos(state_(2));
    out.cost = CostVector::Constant(1, true_cost(out.observation));
    out.terminated = false;
    out.truncated = clock_.tick(params_.max_episode_steps);
    if (out.truncated) clock_.finish();
    return out;
  }

  /// Sets the state directly (tests, maps); theta may be any real angle, the velocities any finite values, and the
  /// cart position x must lie within the walls, |x| <= wall (step() never leaves that track). Starts an episode at
  /// step 0. Throws InvalidArgument for a non-finite entry or an x beyond a wall, naming the value and the wall.
  void set_state(const Observation& state) {
    require_all_finite("CartPole state", state);
    require_in_closed("CartPole::set_state cart position x (state[0], walls at +-wall)", state(0), -params_.wall,
                      params_.wall);
    state_ = state;
    clock_.start();
  }
  /// The observation: the state with theta wrapped to (-pi, pi].
  [[nodiscard]] Observation observation() const noexcept {
    Observation o = state_;
    o(2) = wrap_angle(state_(2));
    return o;
  }
  /// The internal state; theta is not wrapped (it is continuous along the trajectory).
  [[nodiscard]] const Observation& state() const noexcept { return state_; }
  [[nodiscard]] Index elapsed_steps() const noexcept { return clock_.steps(); }

 private:
  Params params_;
  Observation state_ = Observation::Zero();
  EpisodeClock clock_;
};

}  // namespace dial::envs
