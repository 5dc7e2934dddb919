// Evaluation rollouts: runs episodes of any dial::Environment with an action callable and records RR, CR, SE.
// Reference: paper Section "Metrics" (20 evaluation episodes per seed); DESIGN.md 4.6 and 5 (no allocation per step).
#pragma once

#include <cmath>
#include <concepts>
#include <optional>
#include <type_traits>
#include <utility>
#include <vector>

#include "dial/concepts.hpp"
#include "dial/core/error.hpp"
#include "dial/core/primary_dimensions.hpp"
#include "dial/core/random.hpp"
#include "dial/metrics/maps.hpp"
#include "dial/metrics/statistics.hpp"

namespace dial::metrics {

/// Something that chooses actions for evaluation: either `f(observation) -> Action` or
/// `f(observation, Action& out)` (the second form never allocates, even for dynamic-size actions).
template <class F, class Observation, class Action>
concept ActionFunction =
    std::invocable<F&, const Observation&, Action&> ||
    (std::invocable<F&, const Observation&> &&
     std::convertible_to<std::invoke_result_t<F&, const Observation&>, Action>);

struct EvaluationOptions {
  /// Compute each episode's SE. It needs the primary dimensions: `axes` when set, otherwise
  /// env.primary_dimensions() when the environment has them; without either, SE stays NaN.
  bool state_entropy = true;
  std::optional<PrimaryDimensions> axes;
  /// When set, every state of every episode (the reset observation included) is added to this histogram:
  /// the visitation map accumulated over all evaluation episodes. It keeps its own axes.
  VisitationHistogram* visitation = nullptr;
};

/// The mode of a dial::Policy as an action function for evaluate().
template <Policy P>
[[nodiscard]] auto deterministic_actions(const P& policy) {
  return [&policy](const auto& observation, auto& action) { policy.act_deterministic(observation, action); };
}

/// Samples of a dial::Policy (drawn from `gen`) as an action function for evaluate().
template <Policy P>
[[nodiscard]] auto stochastic_actions(const P& policy, Generator& gen) {
  return [&policy, &gen](const auto& observation, auto& action) { policy.act(observation, gen, action); };
}

/// Runs `episodes` episodes of `env`, each from env.reset(gen) until the step is terminated or truncated (or
/// max_episode_steps() steps, counted as truncated), choosing actions with `act`. Returns one EpisodeStats per
/// episode. The generator is used in sequence, so the same seed gives the same episodes. Apart from what the
/// environment and the callable do themselves, it allocates only before the first episode (the result vector,
/// the SE histogram, a dynamic-size action), never per episode or step.
/// Throws NumericalError naming the episode and step for a non-finite reward or cost, DimensionError when a
/// step's cost vector does not have constraint_count() entries.
template <Environment Env, class F>
  requires ActionFunction<F, typename Env::Observation, typename Env::Action>
[[nodiscard]] std::vector<EpisodeStats> evaluate(Env& env, F&& act, Generator& gen, Index episodes,
                                                 const EvaluationOptions& options = {}) {
  using Observation = typename Env::Observation;
  using Action = typename Env::Action;
  require(episodes >= 1, "evaluate: episodes must be at least 1, got ", episodes);
  const Index horizon = env.max_episode_steps();
  require(horizon >= 1, "evaluate: max_episode_steps() must be at least 1, got ", horizon);
  const Index k = env.constraint_count();

  std::optional<PrimaryDimensions> axes = options.axes;
  if constexpr (HasPrimaryDimensions<Env>) {
    if (!axes) axes = PrimaryDimensions(env.primary_dimensions());
  }
  std::optional<VisitationHistogram> episode_histogram;
  if (options.state_entropy && axes) episode_histogram.emplace(*axes);

  Action action;
  if constexpr (Action::SizeAtCompileTime == Eigen::Dynamic) action.resize(env.action_dim());
  action.setZero();

  std::vector<EpisodeStats> out;
  out.reserve(static_cast<std::size_t>(episodes));
  for (Index e = 0; e < episodes; ++e) {
    EpisodeStats stats;
    stats.cost_return = CostVector::Zero(k);
    Observation observation = env.reset(gen);
    if (episode_histogram) {
      episode_histogram->clear();
      episode_histogram->add(observation);
    }
    if (options.visitation != nullptr) options.visitation->add(observation);
    for (Index t = 0; t < horizon; ++t) {
      if constexpr (std::invocable<F&, const Observation&, Action&>) {
        act(std::as_const(observation), action);
      } else {
        action = act(std::as_const(observation));
      }
      auto step = env.step(std::as_const(action));
      if (!std::isfinite(step.reward)) {
        throw NumericalError(message("evaluate: episode ", e, " step ", t, " returned reward ", step.reward));
      }
      if (step.cost.size() != k) {
        throw DimensionError(message("evaluate: episode ", e, " step ", t, " returned ", step.cost.size(),
                                     " costs, constraint_count() is ", k));
      }
      for (Index j = 0; j < k; ++j) {
        if (!std::isfinite(step.cost(j))) {
          throw NumericalError(message("evaluate: episode ", e, " step ", t, " returned cost ", step.cost(j),
                                       " for constraint ", j));
        }
      }
      stats.reward_return += step.reward;
      stats.cost_return += step.cost;
      ++stats.length;
      observation = step.observation;
      if (episode_histogram) episode_histogram->add(observation);
      if (options.visitation != nullptr) options.visitation->add(observation);
      if (step.terminated || step.truncated) {
        stats.terminated = step.terminated;
        stats.truncated = step.truncated;
        break;
      }
    }
    if (!stats.terminated && !stats.truncated) stats.truncated = true;  // ran the full horizon
    if (episode_histogram) stats.state_entropy = episode_histogram->entropy();
    out.push_back(stats);
  }
  return out;
}

}  // namespace dial::metrics
