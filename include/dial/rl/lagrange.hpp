// Safety weight kappa (Lagrange multiplier) with the paper's damped weight, and the cost statistics it is fed.
// Reference: paper Alg. 1 line "kappa <- max(0, kappa + eta_kappa J_kappa)", Appendix A (epsilon) and B (damping); DESIGN 4.4.
#pragma once

#include <algorithm>
#include <cmath>

#include "dial/core/error.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"

namespace dial::rl {

/// The paper's defaults (Table "Hyperparameters unified in all experiments"): kappa_0 = 1, eta_kappa = 1e-3,
/// kappa_d = 10.
struct SafetyWeightConfig {
  double initial = 1.0;          ///< kappa_0
  double learning_rate = 1e-3;   ///< eta_kappa, > 0 (for a fixed kappa use update_safety_weight = false)
  double damping = 10.0;         ///< kappa_d, the damp scaling factor

  void validate() const {
    require_non_negative("safety weight initial (kappa_0)", initial);
    require_positive("safety weight learning_rate (eta_kappa)", learning_rate);
    require_non_negative("safety weight damping (kappa_d)", damping);
  }
};

/// epsilon = (1 - gamma) d / (1 - gamma^T): the budget d on the cost-return over T steps, expressed on the
/// scale of a normalised discounted cost (paper Appendix A). CartPole (d = 5, T = 400): 0.0509.
[[nodiscard]] inline double cost_budget_epsilon(double d, double gamma, Index horizon) {
  require_non_negative("cost budget d", d);
  require_in_left_open("discount gamma", gamma, 0.0, 1.0);
  require(horizon > 0, "horizon T must be positive, got ", horizon);
  if (gamma == 1.0) return d / static_cast<double>(horizon);
  return (1.0 - gamma) * d / (1.0 - std::pow(gamma, static_cast<double>(horizon)));
}

/// E[(1 - gamma) / (1 - gamma^T) * sum_t gamma^t c_t] over the trajectories of `buffer`, the statistic that
/// epsilon is compared with (J_kappa = this - epsilon). A trajectory that ended (terminated or truncated) is
/// normalised with T (steps after a termination cost nothing); one cut by the end of the rollout is normalised
/// with its own length L, i.e. its discounted average cost so far. Each trajectory counts once.
[[nodiscard]] inline double normalized_discounted_cost(const RolloutBuffer& buffer,
                                                       const Eigen::Ref<const Vector>& costs, double gamma,
                                                       Index horizon) {
  require_dimension("cost signal", costs.size(), buffer.size());
  require_in_left_open("discount gamma", gamma, 0.0, 1.0);
  require(horizon > 0, "horizon T must be positive, got ", horizon);
  require(buffer.trajectory_count() > 0, "normalized_discounted_cost needs at least one closed trajectory");
  auto weight_sum = [gamma](Index n) {
    return gamma == 1.0 ? static_cast<double>(n) : (1.0 - std::pow(gamma, static_cast<double>(n))) / (1.0 - gamma);
  };
  double total = 0.0;
  for (const auto& view : buffer.trajectories()) {
    double discounted = 0.0, g = 1.0;
    for (Index t = view.begin; t < view.begin + view.length; ++t) {
      discounted += g * costs(t);
      g *= gamma;
    }
    total += discounted / weight_sum(view.complete ? std::max(horizon, view.length) : view.length);
  }
  if (!std::isfinite(total)) {  // cold path: name the culprit
    for (const auto& view : buffer.trajectories()) {
      for (Index t = view.begin; t < view.begin + view.length; ++t) {
        require(std::isfinite(costs(t)), "normalized_discounted_cost: cost signal entry ", t, " is ", costs(t));
      }
    }
    throw NumericalError(message("normalized_discounted_cost overflowed (", total, ") on a finite cost signal"));
  }
  return total / static_cast<double>(buffer.trajectory_count());
}

/// The safety weight kappa and the damped weight kappa~ used in the policy objective:
///   J_kappa = E[normalised cost] - epsilon
///   kappa   <- max(0, kappa + eta_kappa * J_kappa)                          (Alg. 1 / Alg. 2)
///   kappa~   = max(0, kappa - kappa_d (epsilon - E[normalised cost]))        (Appendix B)
/// kappa~ is computed from the kappa after the update; the floor at 0 keeps the Lagrangian's sign (the paper's
/// formula can go negative when the policy is far inside the budget, which would reward cost).
class SafetyWeight {
 public:
  SafetyWeight() = default;
  SafetyWeight(const SafetyWeightConfig& config, double epsilon) { configure(config, epsilon); }

  void configure(const SafetyWeightConfig& config, double epsilon) {
    config.validate();
    require_non_negative("cost budget epsilon", epsilon);
    config_ = config;
    epsilon_ = epsilon;
    kappa_ = config.initial;
    damped_ = config.initial;
    violation_ = 0.0;
  }

  /// One update from the expected normalised cost of the current policy; returns kappa~.
  /// InvalidArgument on a NaN or infinite input; NumericalError when J_kappa, kappa or kappa~ would overflow
  /// (e.g. an expected cost above about DBL_MAX / kappa_d). Either way nothing changes.
  double update(double expected_cost) {
    require_finite("expected cost", expected_cost);
    const double violation = expected_cost - epsilon_;
    const double kappa = std::max(0.0, kappa_ + config_.learning_rate * violation);
    const double damped = std::max(0.0, kappa + config_.damping * violation);
    if (!(std::isfinite(violation) && std::isfinite(kappa) && std::isfinite(damped))) {  // cold path
      throw NumericalError(message("SafetyWeight::update: expected cost ", expected_cost, " overflows (J_kappa ",
                                   violation, ", kappa ", kappa, ", damped kappa ", damped,
                                   "); the safety weight is left unchanged"));
    }
    violation_ = violation;
    kappa_ = kappa;
    damped_ = damped;
    return damped_;
  }

  [[nodiscard]] double kappa() const noexcept { return kappa_; }
  /// kappa~ of the last update (kappa_0 before the first).
  [[nodiscard]] double damped() const noexcept { return damped_; }
  /// J_kappa of the last update.
  [[nodiscard]] double violation() const noexcept { return violation_; }
  [[nodiscard]] double epsilon() const noexcept { return epsilon_; }
  [[nodiscard]] const SafetyWeightConfig& config() const noexcept { return config_; }
  void set_kappa(double kappa) {
    require_non_negative("kappa", kappa);
    kappa_ = kappa;
  }

 private:
  SafetyWeightConfig config_{};
  double epsilon_ = 0.0;
  double kappa_ = 1.0;
  double damped_ = 1.0;
  double violation_ = 0.0;
};

}  // namespace dial::rl
