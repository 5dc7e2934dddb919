// The result of one environment step, shaped like Safety-Gymnasium's (obs, reward, cost, terminated, truncated, info).
// Reference: DESIGN.md section 3; Gymnasium step API (terminated = true terminal, truncated = time limit).
#pragma once

#include "dial/core/types.hpp"

namespace dial {

/// One transition's outcome. `cost` holds the K ground-truth costs (evaluation and expert training only);
/// `features` holds per-step constraint features (empty for environments without them).
/// `terminated` marks a true terminal state (no bootstrap); `truncated` the time limit (bootstrap).
template <class Observation>
struct Step {
  Observation observation;
  double reward = 0.0;
  CostVector cost;
  bool terminated = false;
  bool truncated = false;
  FeatureVector features;

  /// True when the episode ended, for either reason.
  [[nodiscard]] bool done() const noexcept { return terminated || truncated; }
};

}  // namespace dial
