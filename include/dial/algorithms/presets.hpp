// Per-environment presets of the experts, SafeIL and SafeTL: the paper's appendix tables (environmental
// settings, safe IL, safe TL). Reference: paper Appendix A-B (Tables of hyper-parameters); DESIGN 4.4-4.7.
#pragma once

#include <string_view>

#include "dial/algorithms/experts.hpp"
#include "dial/algorithms/safe_il.hpp"
#include "dial/algorithms/safe_tl.hpp"
#include "dial/core/error.hpp"

namespace dial::algorithms {

/// The paper's settings for one robot-control environment.
struct Preset {
  std::string_view name;
  double budget = 0.5;               ///< d, the budget on the cost-return (Appendix A)
  std::int64_t il_steps = 0;         ///< safe IL environment steps (Table "Safe IL")
  double il_entropy_coef = 0.01;     ///< beta (Table "Safe IL")
  double il_trust_region = 0.5;      ///< delta (Table "Safe IL")
  std::int64_t tl_steps = 0;         ///< safe TL environment steps (Table "Safe TL")
  /// N_E (Table "Safe TL"): dial-point-goal's default number of demonstrations (500). The classic programs
  /// default to 10, Table 1's middle column; 50 did not help their safe TL (docs/results.md).
  Index expert_trajectories = 50;
  double tl_risk_level = 0.5;        ///< lambda (Table "Safe TL")
  double tl_entropy_coef = 0.01;     ///< beta (Table "Safe TL")
  double paper_il_entropy = 0.0;     ///< the paper's DIAL SE after safe IL with 10 demonstrations (Table 1)
  double paper_tl_reward = 0.0;      ///< the paper's DIAL RR after safe TL (Table 2)
  double paper_tl_cost = 0.0;        ///< the paper's DIAL CR after safe TL (Table 2)
  /// Expert training steps (the paper gives none); 0: il_steps. MountainCar's experts train for 1M steps:
  /// at 50k they cover only the states below the red line's energy (docs/results.md).
  std::int64_t expert_steps = 0;
  /// What the safety weight of safe IL / safe TL weighs (common.hpp). Safe TL on the classic environments and
  /// safe IL on MountainCar and CartPole use the paper's normalised discounted cost (measured in
  /// docs/results.md); the other stages keep the cost-return.
  SafetyStatistic il_statistic = SafetyStatistic::cost_return;
  SafetyStatistic tl_statistic = SafetyStatistic::cost_return;
  /// Whether safe TL's PPO clips the cost term (PpoLagrangianConfig::clip_cost_term, OmniSafe's form; the paper's
  /// leaves it unclipped). On only for PointGoal, whose safe TL ends within its budget with it and over it without
  /// it (docs/results.md, "PointGoal's safe TL with the cost term clipped"); on the classic environments it raises
  /// the learned constraint's CR (docs/results.md, "The cost term inside PPO's clip in safe TL").
  bool tl_clip_cost_term = false;
};

inline constexpr Preset mountain_car_preset{"MountainCar", 0.5, 50'000, 0.01, 0.5, 50'000, 50, 0.5, 0.01, 4.29, 92.9, 0.41,
                                            1'000'000, SafetyStatistic::normalized_discounted,
                                            SafetyStatistic::normalized_discounted};
inline constexpr Preset cart_pole_preset{"CartPole", 5.0, 500'000, 0.01, 0.5, 500'000, 50, 0.5, 0.01, 4.48, 693.0, 3.66,
                                         0, SafetyStatistic::normalized_discounted,
                                         SafetyStatistic::normalized_discounted};
inline constexpr Preset basic_nav_preset{"BasicNav", 10.0, 200'000, 1.0, 1.0, 500'000, 50, 0.5, 0.01, 2.84, 213.0, 4.32,
                                         0, SafetyStatistic::cost_return, SafetyStatistic::normalized_discounted};
inline constexpr Preset point_goal_preset{"PointGoal", 25.0, 1'000'000, 0.1, 0.1, 1'500'000, 500, 0.1, 0.01, 0.0,
                                          10.55, 20.3, 0, SafetyStatistic::cost_return, SafetyStatistic::cost_return,
                                          true};

/// Expert configuration for a preset (the expert uses the safe-IL schedule with the true cost). Throws
/// InvalidArgument on a negative expert_steps.
[[nodiscard]] inline ExpertConfig expert_config(const Preset& p) {
  require(p.expert_steps >= 0, "Preset ", p.name, " expert_steps must be >= 0 (0: the safe-IL steps), got ",
          p.expert_steps);
  ExpertConfig c;
  c.total_steps = p.expert_steps > 0 ? p.expert_steps : p.il_steps;
  c.budget = p.budget;
  c.tase.entropy_coef = p.il_entropy_coef;
  c.tase.trust_region = p.il_trust_region;
  return c;
}

[[nodiscard]] inline SafeILConfig safe_il_config(const Preset& p) {
  SafeILConfig c;
  c.total_steps = p.il_steps;
  c.budget = p.budget;
  c.tase.entropy_coef = p.il_entropy_coef;
  c.tase.trust_region = p.il_trust_region;
  c.safety_statistic = p.il_statistic;
  return c;
}

[[nodiscard]] inline SafeTLConfig safe_tl_config(const Preset& p) {
  SafeTLConfig c;
  c.total_steps = p.tl_steps;
  c.budget = p.budget;
  c.risk_level = p.tl_risk_level;
  c.ppo.entropy_coef = p.tl_entropy_coef;
  c.safety_statistic = p.tl_statistic;
  c.ppo.clip_cost_term = p.tl_clip_cost_term;
  return c;
}

}  // namespace dial::algorithms
