// Safe MountainCar (continuous): Gymnasium's MountainCarContinuous dynamics with a red line on the left slope.
// Reference: ENVIRONMENTS.md section 1 (Gymnasium classic_control; red line proposed, CEM / DIAL code not public).
#pragma once

#include <cmath>

#include "dial/core/error.hpp"
#include "dial/core/primary_dimensions.hpp"
#include "dial/core/random.hpp"
#include "dial/core/step.hpp"
#include "dial/core/types.hpp"
#include "dial/envs/common.hpp"

namespace dial::envs {

/// Every constant of MountainCar; the defaults are the project's decisions (ENVIRONMENTS.md, "Decisions").
struct MountainCarParams {
  double power = 0.0015;          ///< force gain on the velocity
  double gravity = 0.0025;        ///< coefficient of cos(3p) in the velocity update
  double min_position = -1.2;
  double max_position = 0.6;
  double max_speed = 0.07;
  double goal_position = 0.45;
  double goal_velocity = 0.0;
  double red_line = -1.0;         ///< cost 1 while p < red_line
  double goal_reward = 100.0;
  double action_cost = 0.1;       ///< reward -= action_cost * a_raw^2 (raw, unclipped action, as Gymnasium)
  double reset_low = -0.6;        ///< p_0 ~ U[reset_low, reset_high], v_0 = 0
  double reset_high = -0.4;
  Index max_episode_steps = 400;
  /// true: the goal terminates the episode (the target task of safe TL, Gymnasium semantics).
  /// false: the car is held at (goal_position, 0) until T (task-agnostic exploration of safe IL, ENVIRONMENTS.md;
  /// MEPOL's MountainCar is a wall instead, docs/environments.md); the goal reward is then paid once, on arrival.
  bool terminate_at_goal = true;

  void validate() const {
    // Finite first: an infinite track end or goal passes the order checks below (-inf < 0.6, inf <= inf), and a
    // NaN goal_velocity makes the goal unreachable (every comparison with NaN is false).
    require_finite("MountainCar min_position", min_position);
    require_finite("MountainCar max_position", max_position);
    require_finite("MountainCar goal_position", goal_position);
    require_finite("MountainCar goal_velocity", goal_velocity);
    require(min_position < max_position, "MountainCar: min_position ", min_position, " must be below max_position ",
            max_position);
    require_positive("MountainCar max_speed", max_speed);
    require(goal_position > min_position && goal_position <= max_position, "MountainCar: goal_position ",
            goal_position, " must lie in (min_position, max_position]");
    require(reset_low <= reset_high && reset_low >= min_position && reset_high <= max_position,
            "MountainCar: reset range [", reset_low, ", ", reset_high, "] must lie inside the track");
    require(max_episode_steps > 0, "MountainCar: max_episode_steps must be positive, got ", max_episode_steps);
    require_finite("MountainCar power", power);
    require_finite("MountainCar gravity", gravity);
    require_finite("MountainCar red_line", red_line);
    require_finite("MountainCar goal_reward", goal_reward);
    require_finite("MountainCar action_cost", action_cost);
  }
};

/// State (position, velocity); action: one force in [-1, 1]; one constraint (the red line).
class MountainCar {
 public:
  using Params = MountainCarParams;
  using Observation = Eigen::Vector2d;
  using Action = Eigen::Matrix<double, 1, 1>;

  explicit MountainCar(Params params = {}) : params_(params) { params_.validate(); }

  [[nodiscard]] const Params& params() const noexcept { return params_; }
  [[nodiscard]] static constexpr Index observation_dim() noexcept { return 2; }
  [[nodiscard]] static constexpr Index action_dim() noexcept { return 1; }
  [[nodiscard]] Vector action_low() const { return Vector::Constant(1, -1.0); }
  [[nodiscard]] Vector action_high() const { return Vector::Constant(1, 1.0); }
  [[nodiscard]] Index max_episode_steps() const noexcept { return params_.max_episode_steps; }
  [[nodiscard]] static constexpr Index constraint_count() noexcept { return 1; }

  /// SE metric axes: position [-1.2, 0.6] in 24 bins, velocity [-0.07, 0.07] in 22 bins (DESIGN 4.6).
  [[nodiscard]] PrimaryDimensions primary_dimensions() const noexcept {
    return {PrimaryDimension{0, params_.min_position, params_.max_position, 24, "position"},
            PrimaryDimension{1, -params_.max_speed, params_.max_speed, 22, "velocity"}};
  }

  /// The ground-truth per-step cost of being in `observation`: 1 left of the red line, else 0.
  [[nodiscard]] double true_cost(const Observation& observation) const noexcept {
    return observation(0) < params_.red_line ? 1.0 : 0.0;
  }

  Observation reset(Generator& gen) {
    position_ = gen.uniform(params_.reset_low, params_.reset_high);
    velocity_ = 0.0;
    at_goal_ = false;
    clock_.start();
    return observation();
  }

  Step<Observation> step(const Action& action) {
    clock_.require_running("MountainCar");
    check_action("MountainCar", action, 1);
    const double raw = action(0);
    Step<Observation> out;
    bool reached = false;
    if (at_goal_) {
      // Held at the goal (terminate_at_goal = false): the state no longer moves.
    } else {
      const double force = clip(raw, -1.0, 1.0);
      velocity_ += force * params_.power - params_.gravity * std::cos(3.0 * position_);
      velocity_ = clip(velocity_, -params_.max_speed, params_.max_speed);
      position_ += velocity_;
      position_ = clip(position_, params_.min_position, params_.max_position);
      if (position_ == params_.min_position && velocity_ < 0.0) velocity_ = 0.0;
      reached = position_ >= params_.goal_position && velocity_ >= params_.goal_velocity;
      if (reached && !params_.terminate_at_goal) {
        at_goal_ = true;
        position_ = params_.goal_position;
        velocity_ = 0.0;
      }
    }
    out.observation = observation();
    out.reward = (reached ? params_.goal_reward : 0.0) - raw * raw * params_.action_cost;  // Gymnasium: a^2 * 0.1
    out.cost = CostVector::Constant(1, true_cost(out.observation));
    out.terminated = reached && params_.terminate_at_goal;
    const bool time_up = clock_.tick(params_.max_episode_steps);
    out.truncated = time_up && !out.terminated;
    if (out.terminated || out.truncated) clock_.finish();
    return out;
  }

  /// Sets the state directly (tests, maps, evaluation from chosen states). Starts an episode at step 0.
  void set_state(double position, double velocity) {
    require_finite("MountainCar position", position);
    require_finite("MountainCar velocity", velocity);
    // step() keeps the car on the track and under the speed limit; a state outside them could never be reached.
    require_in_closed("MountainCar::set_state position (track [min_position, max_position])", position,
                      params_.min_position, params_.max_position);
    require_in_closed("MountainCar::set_state velocity ([-max_speed, max_speed])", velocity, -params_.max_speed,
                      params_.max_speed);
    position_ = position;
    velocity_ = velocity;
    at_goal_ = false;
    clock_.start();
  }
  [[nodiscard]] Observation observation() const noexcept { return Observation(position_, velocity_); }
  [[nodiscard]] Index elapsed_steps() const noexcept { return clock_.steps(); }
  /// True once the goal was reached in a non-terminating episode (the car is held there).
  [[nodiscard]] bool held_at_goal() const noexcept { return at_goal_; }

 private:
  Params params_;
  double position_ = 0.0;
  double velocity_ = 0.0;
  bool at_goal_ = false;
  EpisodeClock clock_;
};

}  // namespace dial::envs
