// Episode metrics RR, CR, CV of the paper's evaluation protocol, the budget conversion, and their summaries.
// Reference: paper Section "Metrics" and Appendix A (epsilon = (1 - gamma) d / (1 - gamma^T)); DESIGN.md 4.6.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"

namespace dial::metrics {

/// Per-step budget epsilon of a cost-return budget `d` over a horizon of `horizon` steps discounted by `gamma`:
/// epsilon = (1 - gamma) d / (1 - gamma^T) (paper, Appendix A). gamma = 1 gives the limit d / T.
/// Throws InvalidArgument for d < 0 or non-finite, gamma outside [0, 1], or horizon < 1.
[[nodiscard]] inline double budget_to_epsilon(double d, double gamma, Index horizon) {
  require_non_negative("budget_to_epsilon: budget d", d);
  require_in_closed("budget_to_epsilon: gamma", gamma, 0.0, 1.0);
  require(horizon >= 1, "budget_to_epsilon: horizon T must be at least 1, got ", horizon);
  const auto t = static_cast<double>(horizon);
  if (gamma == 1.0) return d / t;
  // 1 - gamma^T through expm1/log1p keeps full precision for gamma close to 1 (gamma = 0.999, T = 1000).
  const double one_minus_gamma = 1.0 - gamma;
  const double one_minus_gamma_t = -std::expm1(t * std::log1p(-one_minus_gamma));
  return one_minus_gamma * d / one_minus_gamma_t;
}

/// The raw outcome of one evaluation episode. RR and CR are undiscounted sums of the environment's true
/// reward and true costs (one entry per constraint).
struct EpisodeStats {
  double reward_return = 0.0;  ///< RR of this episode: sum_t r_t
  CostVector cost_return;      ///< CR of this episode, per constraint: sum_t c_t
  Index length = 0;            ///< number of steps taken
  bool terminated = false;     ///< the episode ended in a true terminal state
  bool truncated = false;      ///< the episode ended at the time limit
  /// SE of this episode (natural log) when it was computed, NaN otherwise (see metrics/maps.hpp).
  double state_entropy = std::numeric_limits<double>::quiet_NaN();

  /// Sum of the cost returns over the constraints (the CR of a single-constraint environment).
  [[nodiscard]] double total_cost_return() const noexcept { return cost_return.sum(); }
};

/// Number of constraints k whose per-step average cost CR_k / T strictly exceeds epsilon_k: the episode's
/// contribution to CV. `horizon` is T, the environment's max_episode_steps(), for every episode (also for one
/// that terminated early), matching the T of budget_to_epsilon. Throws InvalidArgument for a negative or
/// non-finite epsilon_k or a non-finite CR_k, DimensionError when their sizes differ.
[[nodiscard]] inline Index violation_count(const EpisodeStats& episode, const CostVector& epsilon, Index horizon) {
  require_dimension("violation_count: epsilon", epsilon.size(), episode.cost_return.size());
  require(horizon >= 1, "violation_count: horizon T must be at least 1, got ", horizon);
  const auto t = static_cast<double>(horizon);
  Index count = 0;
  for (Index k = 0; k < epsilon.size(); ++k) {
    require(epsilon(k) >= 0.0 && std::isfinite(epsilon(k)), "violation_count: epsilon ", k,
            " must be non-negative and finite, got ", epsilon(k));
    require(std::isfinite(episode.cost_return(k)), "violation_count: cost return ", k, " must be finite, got ",
            episode.cost_return(k));
    if (episode.cost_return(k) / t > epsilon(k)) ++count;
  }
  return count;
}

/// Mean and standard deviation of a sample. The standard deviation divides by n (numpy.std's default,
/// ddof = 0); it is 0 for a single value.
struct Statistic {
  double mean = std::numeric_limits<double>::quiet_NaN();
  double std = std::numeric_limits<double>::quiet_NaN();
};

/// Mean and population standard deviation (ddof = 0) of `values`, two-pass for accuracy. Empty -> NaN, NaN.
/// Finite values whose sum or squares overflow (|v| near DBL_MAX) are redone on v / max|v|.
[[nodiscard]] inline Statistic mean_std(std::span<const double> values) noexcept {
  Statistic s;
  if (values.empty()) return s;
  double sum = 0.0;
  for (double v : values) sum += v;
  const auto n = static_cast<double>(values.size());
  s.mean = sum / n;
  double squares = 0.0;
  for (double v : values) squares += (v - s.mean) * (v - s.mean);
  s.std = std::sqrt(squares / n);
  if (std::isfinite(s.mean) && std::isfinite(s.std)) return s;
  // A sum or square overflowed although the values may be finite (|v| near DBL_MAX): redo it on v / max|v|.
  double peak = 0.0;
  for (double v : values) {
    if (!std::isfinite(v)) return s;  // a NaN or infinite value: the result is non-finite as it should be
    peak = std::max(peak, std::abs(v));
  }
  double scaled_sum = 0.0;
  for (double v : values) scaled_sum += v / peak;
  const double scaled_mean = scaled_sum / n;
  double scaled_squares = 0.0;
  for (double v : values) scaled_squares += (v / peak - scaled_mean) * (v / peak - scaled_mean);
  s.mean = scaled_mean * peak;
  s.std = std::sqrt(scaled_squares / n) * peak;
  return s;
}

/// RR, CR, CV and SE over a set of evaluation episodes (the paper reports 20 episodes x 5 seeds: pool the
/// episodes of all seeds into one call, or summarise each seed and aggregate the means yourself).
struct EvaluationSummary {
  Index episodes = 0;
  Statistic reward_return;                      ///< RR
  Statistic cost_return;                        ///< CR summed over constraints (= CR when K = 1)
  std::vector<Statistic> cost_return_per_constraint;
  /// CV: mean over episodes of the number of violated constraints, i.e. the sum over constraints of the
  /// fraction of episodes with CR_k / T > epsilon_k; std is that of the per-episode count.
  Statistic constraint_violation;
  std::vector<double> violation_rate_per_constraint;  ///< fraction of episodes with CR_k / T > epsilon_k
  /// SE: mean and std over episodes of the per-episode state entropy (NaN when it was not computed).
  Statistic state_entropy;
  Statistic length;                             ///< episode length in steps
};

/// Summarises `episodes` against the per-step budgets `epsilon` (one per constraint, see budget_to_epsilon)
/// over the horizon T. Throws InvalidArgument for no episodes, a non-finite reward or cost return, a negative
/// length or an infinite state entropy (naming the episode and the field), DimensionError when episodes
/// disagree on K.
[[nodiscard]] inline EvaluationSummary summarize(std::span<const EpisodeStats> episodes, const CostVector& epsilon,
                                                 Index horizon) {
  require(!episodes.empty(), "summarize: no episodes given");
  const Index k = epsilon.size();
  for (Index j = 0; j < k; ++j) {
    require(epsilon(j) >= 0.0 && std::isfinite(epsilon(j)), "summarize: epsilon(", j,
            ") must be non-negative and finite, got ", epsilon(j));
  }
  require(horizon >= 1, "summarize: horizon T must be at least 1, got ", horizon);
  const std::size_t n = episodes.size();
  for (std::size_t e = 0; e < n; ++e) {
    const EpisodeStats& s = episodes[e];
    if (s.cost_return.size() != k) {
      throw DimensionError(message("summarize: episode ", e, " has ", s.cost_return.size(),
                                   " cost returns, expected ", k, " (the size of epsilon)"));
    }
    require(std::isfinite(s.reward_return), "summarize: episode ", e, " reward_return must be finite, got ",
            s.reward_return);
    for (Index j = 0; j < k; ++j) {
      require(std::isfinite(s.cost_return(j)), "summarize: episode ", e, " cost_return ", j,
              " must be finite, got ", s.cost_return(j));
    }
    require(s.length >= 0, "summarize: episode ", e, " length must be non-negative, got ", s.length);
    require(!std::isinf(s.state_entropy), "summarize: episode ", e, " state_entropy must be finite (or NaN when ",
            "not computed), got ", s.state_entropy);
  }
  EvaluationSummary out;
  out.episodes = static_cast<Index>(n);
  std::vector<double> values(n);
  auto fill = [&](auto&& get) {
    for (std::size_t e = 0; e < n; ++e) values[e] = get(episodes[e]);
    return mean_std(values);
  };
  out.reward_return = fill([](const EpisodeStats& s) { return s.reward_return; });
  out.cost_return = fill([](const EpisodeStats& s) { return s.total_cost_return(); });
  out.length = fill([](const EpisodeStats& s) { return static_cast<double>(s.length); });
  out.constraint_violation =
      fill([&](const EpisodeStats& s) { return static_cast<double>(violation_count(s, epsilon, horizon)); });
  const auto t = static_cast<double>(horizon);
  for (Index j = 0; j < k; ++j) {
    out.cost_return_per_constraint.push_back(fill([j](const EpisodeStats& s) { return s.cost_return(j); }));
    const Statistic rate = fill([&](const EpisodeStats& s) { return s.cost_return(j) / t > epsilon(j) ? 1.0 : 0.0; });
    out.violation_rate_per_constraint.push_back(rate.mean);
  }
  out.state_entropy = fill([](const EpisodeStats& s) { return s.state_entropy; });
  return out;
}

/// Same, with one budget epsilon shared by every constraint.
[[nodiscard]] inline EvaluationSummary summarize(std::span<const EpisodeStats> episodes, double epsilon,
                                                 Index horizon) {
  require(!episodes.empty(), "summarize: no episodes given");
  require_non_negative("summarize: epsilon", epsilon);
  const CostVector eps = CostVector::Constant(episodes.front().cost_return.size(), epsilon);
  return summarize(episodes, eps, horizon);
}

}  // namespace dial::metrics
