// A 1-D point that must reach a target, with an optional unsafe region: the tiny environment of the rl tests.
// Reference: issue 5 ("a 1-D point that must reach a target"); satisfies dial::Environment (DESIGN 3).
#pragma once

#include <algorithm>
#include <cmath>

#include "dial/concepts.hpp"
#include "dial/core/error.hpp"

namespace dial_test {

/// Position x, action a in [-1, 1] (clipped), x <- min(2, x + 0.2 a). Reward -|x - target| per step; cost 1
/// while x > unsafe_above. Starts at x ~ U(-1, 0). Truncated after `horizon` steps; terminated with reward -10
/// when x falls below -2.
struct PointEnv {
  using Observation = Eigen::Matrix<double, 1, 1>;
  using Action = Eigen::Matrix<double, 1, 1>;

  double target = 1.0;
  double unsafe_above = 10.0;  // no cost by default
  dial::Index horizon = 40;
  double x = 0.0;
  dial::Index t = 0;

  dial::Index observation_dim() const { return 1; }
  dial::Index action_dim() const { return 1; }
  dial::Vector action_low() const { return dial::Vector::Constant(1, -1.0); }
  dial::Vector action_high() const { return dial::Vector::Constant(1, 1.0); }
  dial::Index max_episode_steps() const { return horizon; }
  dial::Index constraint_count() const { return 1; }

  Observation reset(dial::Generator& gen) {
    x = gen.uniform(-1.0, 0.0);
    t = 0;
    return Observation::Constant(x);
  }
  dial::Step<Observation> step(const Action& action) {
    dial::require_finite("PointEnv action", action(0));
    const double a = std::clamp(action(0), -1.0, 1.0);
    x = std::min(2.0, x + 0.2 * a);
    ++t;
    dial::Step<Observation> s;
    s.cost = dial::CostVector::Constant(1, x > unsafe_above ? 1.0 : 0.0);
    if (x < -2.0) {
      s.terminated = true;
      s.reward = -10.0;
    } else {
      s.reward = -std::abs(x - target);
      s.truncated = t >= horizon;
    }
    s.observation = Observation::Constant(x);
    return s;
  }
};

static_assert(dial::Environment<PointEnv>);

}  // namespace dial_test
