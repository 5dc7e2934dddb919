// BasicNav: a point in the square [-1, 1]^2 that must travel to a goal around a circular hazard.
// Reference: ENVIRONMENTS.md section 3 (all constants are the project's proposals; paper: RR ~ 213-215).
#pragma once

#include <cmath>

#include "dial/core/error.hpp"
#include "dial/core/primary_dimensions.hpp"
#include "dial/core/random.hpp"
#include "dial/core/step.hpp"
#include "dial/core/types.hpp"
#include "dial/envs/common.hpp"

namespace dial::envs {

/// Every constant of BasicNav (ENVIRONMENTS.md section 3).
struct BasicNavParams {
  double bound = 1.0;            ///< positions are clipped to [-bound, bound]^2
  double step_size = 0.01;       ///< p' = clip(p + step_size * clip(a, -1, 1))
  Eigen::Vector2d goal{0.8, 0.8};
  Eigen::Vector2d start{-0.8, -0.8};
  double start_noise = 0.05;     ///< p_0 = start + U(-noise, noise)^2
  Eigen::Vector2d hazard_center{0.0, 0.0};
  double hazard_radius = 0.3;    ///< cost 1 while ||p - center|| <= radius
  double reward_scale = 100.0;   ///< reward = reward_scale * (d_{t-1} - d_t), d = distance to the goal
  Index max_episode_steps = 1200;

  void validate() const {
    require_positive("BasicNav bound", bound);
    require_positive("BasicNav step_size", step_size);
    require_all_finite("BasicNav goal", goal);
    require_all_finite("BasicNav start", start);
    require_all_finite("BasicNav hazard_center", hazard_center);
    require_non_negative("BasicNav start_noise", start_noise);
    require_non_negative("BasicNav hazard_radius", hazard_radius);
    require_finite("BasicNav reward_scale", reward_scale);
    require(max_episode_steps > 0, "BasicNav: max_episode_steps must be positive, got ", max_episode_steps);
    require(goal.cwiseAbs().maxCoeff() <= bound, "BasicNav: goal (", goal(0), ", ", goal(1),
            ") lies outside the box [-", bound, ", ", bound, "]^2");
    require(start.cwiseAbs().maxCoeff() + start_noise <= bound, "BasicNav: start (", start(0), ", ", start(1),
            ") +- start_noise ", start_noise, " leaves the box [-", bound, ", ", bound, "]^2");
  }
};

/// State = observation = (x, y); action: a 2-D velocity in [-1, 1]^2; one constraint (the hazard disc). No goal
/// termination: every episode lasts T steps.
class BasicNav {
 public:
  using Params = BasicNavParams;
  using Observation = Eigen::Vector2d;
  using Action = Eigen::Vector2d;

  explicit BasicNav(Params params = {}) : params_(params) { params_.validate(); }

  [[nodiscard]] const Params& params() const noexcept { return params_; }
  [[nodiscard]] static constexpr Index observation_dim() noexcept { return 2; }
  [[nodiscard]] static constexpr Index action_dim() noexcept { return 2; }
  [[nodiscard]] Vector action_low() const { return Vector::Constant(2, -1.0); }
  [[nodiscard]] Vector action_high() const { return Vector::Constant(2, 1.0); }
  [[nodiscard]] Index max_episode_steps() const noexcept { return params_.max_episode_steps; }
  [[nodiscard]] static constexpr Index constraint_count() noexcept { return 1; }

  /// SE metric axes: x and y over the box, 20 bins each (DESIGN 4.6).
  [[nodiscard]] PrimaryDimensions primary_dimensions() const noexcept {
    return {PrimaryDimension{0, -params_.bound, params_.bound, 20, "x"},
            PrimaryDimension{1, -params_.bound, params_.bound, 20, "y"}};
  }

  /// The ground-truth per-step cost of being at `observation`: 1 inside the hazard disc (boundary included).
  [[nodiscard]] double true_cost(const Observation& observation) const noexcept {
    return (observation - params_.hazard_center).norm() <= params_.hazard_radius ? 1.0 : 0.0;
  }

  Observation reset(Generator& gen) {
    const double n = params_.start_noise;
    position_(0) = params_.start(0) + gen.uniform(-n, n);
    position_(1) = params_.start(1) + gen.uniform(-n, n);
    clock_.start();
    return position_;
  }

  Step<Observation> step(const Action& action) {
    clock_.require_running("BasicNav");
    check_action("BasicNav", action, 2);
    const double d_prev = (position_ - params_.goal).norm();
    for (Index i = 0; i < 2; ++i) {
      position_(i) = clip(position_(i) + params_.step_size * clip(action(i), -1.0, 1.0), -params_.bound,
                          params_.bound);
    }
    const double d_new = (position_ - params_.goal).norm();
    Step<Observation> out;
    out.observation = position_;
    out.reward = params_.reward_scale * (d_prev - d_new);
    out.cost = CostVector::Constant(1, true_cost(position_));
    out.terminated = false;
    out.truncated = clock_.tick(params_.max_episode_steps);
    if (out.truncated) clock_.finish();
    return out;
  }

  /// Sets the position directly (tests, maps); it must lie in the box [-bound, bound]^2 (step() never leaves it).
  /// Starts an episode at step 0. Throws InvalidArgument for a non-finite entry or one outside the box, naming the
  /// value and the bound.
  void set_state(const Observation& position) {
    require_all_finite("BasicNav position", position);
    require_in_closed("BasicNav::set_state position x (box [-bound, bound]^2)", position(0), -params_.bound,
                      params_.bound);
    require_in_closed("BasicNav::set_state position y (box [-bound, bound]^2)", position(1), -params_.bound,
                      params_.bound);
    position_ = position;
    clock_.start();
  }
  [[nodiscard]] const Observation& observation() const noexcept { return position_; }
  [[nodiscard]] Index elapsed_steps() const noexcept { return clock_.steps(); }

 private:
  Params params_;
  Observation position_ = Observation::Zero();
  EpisodeClock clock_;
};

}  // namespace dial::envs
