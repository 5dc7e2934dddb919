// Generalised advantage estimation over the trajectories of a RolloutBuffer (bootstrap on truncation and cuts only).
// Reference: Schulman et al. (2016), "High-dimensional continuous control using GAE", Eq. 16; DESIGN 3 and 4.4.
#pragma once

#include <Eigen/Core>
#include <cmath>

#include "dial/core/error.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"

namespace dial::rl {

namespace detail {
/// Cold path of compute_gae: a non-finite return at row t, named by its cause (next_value is V(s_{t+1})).
[[noreturn]] inline void gae_failure(double reward, double value, double next_value, Index t, Index trajectory,
                                     Index last) {
  require(std::isfinite(reward), "GAE rewards entry ", t, " is ", reward);
  require(std::isfinite(value), "GAE values entry ", t, " is ", value);
  require(t != last || std::isfinite(next_value), "GAE bootstrap value of trajectory ", trajectory, " is ",
          next_value);
  throw NumericalError(message("GAE advantage at row ", t, " overflowed on finite inputs"));
}
}  // namespace detail

/// For every trajectory of `buffer` (rows [begin, begin + length)), with per-row `rewards` r_t and values
/// V(s_t), and one `bootstrap_values` entry per trajectory holding V of the trajectory's last next-observation:
///   delta_t = r_t + gamma * V(s_{t+1}) - V(s_t),   A_t = delta_t + gamma * lambda * A_{t+1},
/// where V(s_{t+1}) is values(t+1) inside the trajectory; after the last step it is the bootstrap value when
/// that step was truncated or cut by the end of the rollout, and 0 when it terminated (a true terminal: no
/// bootstrap). returns_t = A_t + V(s_t) are the critic's regression targets (the TD(lambda) returns).
/// Rows outside every closed trajectory are left untouched. `rewards` may be any per-step signal (task reward,
/// learned cost, zero).
inline void compute_gae(const RolloutBuffer& buffer, const Eigen::Ref<const Vector>& rewards,
                        const Eigen::Ref<const Vector>& values, const Eigen::Ref<const Vector>& bootstrap_values,
                        double gamma, double lambda, Eigen::Ref<Vector> advantages, Eigen::Ref<Vector> returns) {
  require_in_closed("GAE gamma", gamma, 0.0, 1.0);
  require_in_closed("GAE lambda", lambda, 0.0, 1.0);
  require_dimension("GAE rewards", rewards.size(), buffer.size());
  require_dimension("GAE values", values.size(), buffer.size());
  require_dimension("GAE bootstrap values (one per trajectory)", bootstrap_values.size(), buffer.trajectory_count());
  require_dimension("GAE advantages", advantages.size(), buffer.size());
  require_dimension("GAE returns", returns.size(), buffer.size());
  for (Index k = 0; k < buffer.trajectory_count(); ++k) {
    const auto& view = buffer.trajectories()[static_cast<std::size_t>(k)];
    double next_advantage = 0.0;
    double next_value = bootstrap_values(k);
    for (Index t = view.begin + view.length - 1; t >= view.begin; --t) {
      if (buffer.terminated(t)) {
        next_value = 0.0;
        next_advantage = 0.0;
      }
      const double delta = rewards(t) + gamma * next_value - values(t);
      next_advantage = delta + gamma * lambda * next_advantage;
      advantages(t) = next_advantage;
      returns(t) = next_advantage + values(t);
      if (!std::isfinite(returns(t))) [[unlikely]] {
        detail::gae_failure(rewards(t), values(t), next_value, t, k, view.begin + view.length - 1);
      }
      next_value = values(t);
    }
  }
}

}  // namespace dial::rl
