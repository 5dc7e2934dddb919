// Constrained cross-entropy method: Gaussian search over a parameter vector, elites ranked by constraint violation.
// Reference: Wen & Topcu, "Constrained cross-entropy method for safe reinforcement learning" (2018/2020); DESIGN.md 4.4.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <limits>
#include <numeric>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/types.hpp"

namespace dial::rl {

/// Most constraints one evaluation may report (stored inline, so an evaluation does not allocate).
inline constexpr int kMaxCrossEntropyConstraints = 16;

/// Constraint values g_i of one candidate; the candidate is feasible when every g_i <= 0 (e.g. cost - budget).
using ConstraintValues =
    Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxCrossEntropyConstraints, 1>;

/// What the evaluation callback returns for one candidate.
struct CrossEntropyEvaluation {
  double reward = 0.0;
  ConstraintValues constraints;
};

/// Hyper-parameters (DIAL's appendix table: n_samp 80, n_elite 20, n_iter 5).
struct CrossEntropyMethodConfig {
  Index samples = 80;    ///< n_samp, candidates per iteration
  Index elites = 20;     ///< n_elite, candidates that refit the Gaussian
  Index iterations = 5;  ///< n_iter
  /// The new mean and std are smoothing * old + (1 - smoothing) * elite statistics (0: plain refit).
  double smoothing = 0.0;
  /// Added to every std after each refit, so the search does not collapse early (0: none).
  double extra_std = 0.0;
  /// When true every candidate of one iteration is evaluated with the same generator (common random numbers: the
  /// ranking compares candidates on the same episodes); otherwise candidate j of iteration i gets its own stream.
  bool common_random_numbers = true;

  void validate() const {
    require(samples >= 1, "CrossEntropyMethodConfig::samples must be >= 1, got ", samples);
    require(elites >= 1 && elites <= samples, "CrossEntropyMethodConfig::elites must lie in [1, samples = ", samples,
            "], got ", elites);
    require(iterations >= 1, "CrossEntropyMethodConfig::iterations must be >= 1, got ", iterations);
    require_in_closed("CrossEntropyMethodConfig::smoothing", smoothing, 0.0, 1.0);
    require_non_negative("CrossEntropyMethodConfig::extra_std", extra_std);
  }
};

/// Rank key of a candidate: (number of violated constraints, total positive violation), then higher reward. A feasible
/// candidate (0, 0) is ordered by reward alone.
struct CrossEntropyRank {
  Index violated = 0;
  double violation = 0.0;
  double reward = 0.0;

  [[nodiscard]] bool feasible() const noexcept { return violated == 0; }
  /// Strict "ranks before" order.
  [[nodiscard]] friend bool operator<(const CrossEntropyRank& a, const CrossEntropyRank& b) noexcept {
    if (a.violated != b.violated) return a.violated < b.violated;
    if (a.violation != b.violation) return a.violation < b.violation;
    return a.reward > b.reward;
  }

  [[nodiscard]] static CrossEntropyRank of(const CrossEntropyEvaluation& e) noexcept {
    CrossEntropyRank r;
    r.reward = e.reward;
    for (Index i = 0; i < e.constraints.size(); ++i) {
      if (e.constraints(i) > 0) {
        ++r.violated;
        r.violation += e.constraints(i);
      }
    }
    return r;
  }
};

/// Summary of one iteration (for logs).
struct CrossEntropyIteration {
  Index iteration = 0;
  Index feasible_candidates = 0;
  double best_reward = -std::numeric_limits<double>::infinity();  ///< best feasible reward so far (-inf: none)
  double elite_mean_reward = 0.0;
  double mean_std = 0.0;  ///< average std of the refitted Gaussian
};

/// The result: the best feasible candidate seen (or, when none was feasible, the best-ranked one).
struct CrossEntropyMethodResult {
  Vector best_parameters;
  CrossEntropyEvaluation best_evaluation;
  bool feasible = false;
  Vector mean;  ///< final Gaussian
  Vector std;
  Index evaluations = 0;
  std::vector<CrossEntropyIteration> history;
};

/// An evaluation callback: f(parameters, generator) -> CrossEntropyEvaluation.
template <class F>
concept CrossEntropyObjective = requires(F f, const Vector& parameters, Generator& gen) {
  { f(parameters, gen) } -> std::convertible_to<CrossEntropyEvaluation>;
};

/// The constrained cross-entropy method as a state machine: construct (set-up, allocates), then iterate() until
/// done(), then result(). Each iteration samples `samples` candidates from N(mean, diag(std^2)) clipped to
/// [lower, upper], evaluates them, ranks them by (violated constraints, total violation, -reward), refits the
/// Gaussian on the first `elites` and keeps the best feasible candidate seen. The same generator seed gives the same
/// result; iterations do not allocate after construction (the callback may).
class CrossEntropyMethod {
 public:
  CrossEntropyMethod(const Vector& initial_mean, const Vector& initial_std, const Vector& lower, const Vector& upper,
                     const CrossEntropyMethodConfig& config = {})
      : config_(config), mean_(initial_mean), std_(initial_std), lower_(lower), upper_(upper) {
    config.validate();
    const Index d = initial_mean.size();
    require(d >= 1, "cross_entropy_method: the parameter vector must not be empty");
    require_dimension("cross_entropy_method initial_std", initial_std.size(), d);
    require_dimension("cross_entropy_method lower", lower.size(), d);
    require_dimension("cross_entropy_method upper", upper.size(), d);
    require_all_finite("cross_entropy_method initial_mean", initial_mean);
    require_all_finite("cross_entropy_method initial_std", initial_std);
    for (Index i = 0; i < d; ++i) {
      require(initial_std(i) >= 0, "cross_entropy_method initial_std must be non-negative, got ", initial_std(i),
              " at index ", i);
      require(!std::isnan(lower(i)) && !std::isnan(upper(i)) && lower(i) <= upper(i),
              "cross_entropy_method bounds must satisfy lower <= upper, got [", lower(i), ", ", upper(i),
              "] at index ", i);
      // Infinite bounds leave an entry unbounded, but [-inf, -inf] or [inf, inf] holds no finite value.
      constexpr double inf = std::numeric_limits<double>::infinity();
      require(lower(i) < inf && upper(i) > -inf, "cross_entropy_method bounds must hold a finite value, got [",
              lower(i), ", ", upper(i), "] at index ", i);
    }
    candidates_.resize(config.samples, d);
    evaluations_.resize(static_cast<std::size_t>(config.samples));
    ranks_.resize(static_cast<std::size_t>(config.samples));
    order_.resize(static_cast<std::size_t>(config.samples));
    candidate_.resize(d);
    result_.best_parameters = initial_mean.cwiseMax(lower).cwiseMin(upper);
    result_.history.reserve(static_cast<std::size_t>(config.iterations));
  }

  [[nodiscard]] bool done() const noexcept { return iteration_ >= config_.iterations; }
  [[nodiscard]] const Vector& mean() const noexcept { return mean_; }
  [[nodiscard]] const Vector& std() const noexcept { return std_; }
  /// Candidates of the last iteration, one per row.
  [[nodiscard]] const Matrix& candidates() const noexcept { return candidates_; }

  /// One iteration. `gen` draws the candidates and one seed from which the evaluation streams are split (see config).
  template <CrossEntropyObjective F>
  void iterate(F&& evaluate, Generator& gen) {
    require(!done(), "cross_entropy_method: all ", config_.iterations, " iterations are done");
    const Index n = config_.samples, d = mean_.size();
    for (Index j = 0; j < n; ++j) {
      for (Index k = 0; k < d; ++k) {
        candidates_(j, k) = std::clamp(mean_(k) + std_(k) * gen.normal(), lower_(k), upper_(k));
      }
    }
    const std::uint64_t iteration_seed = gen();
    for (Index j = 0; j < n; ++j) {
      candidate_ = candidates_.row(j).transpose();
      Generator eval_gen =
          Generator(iteration_seed).split(config_.common_random_numbers ? 0 : static_cast<std::uint64_t>(j));
      CrossEntropyEvaluation e = evaluate(static_cast<const Vector&>(candidate_), eval_gen);
      if (!std::isfinite(e.reward)) {
        throw NumericalError(message("cross_entropy_method: candidate ", j, " of iteration ", iteration_,
                                     " has a non-finite reward ", e.reward));
      }
      for (Index c = 0; c < e.constraints.size(); ++c) {
        if (!std::isfinite(e.constraints(c))) {
          throw NumericalError(message("cross_entropy_method: candidate ", j, " of iteration ", iteration_,
                                       " has a non-finite constraint value ", e.constraints(c), " at index ", c));
        }
      }
      if (constraint_count_ < 0) constraint_count_ = e.constraints.size();
      require_dimension("cross_entropy_method constraint values", e.constraints.size(), constraint_count_);
      evaluations_[static_cast<std::size_t>(j)] = e;
      ranks_[static_cast<std::size_t>(j)] = CrossEntropyRank::of(e);
      ++result_.evaluations;
    }
    std::iota(order_.begin(), order_.end(), Index{0});
    // Equal ranks keep the sampling order (index tie-break: deterministic everywhere, and std::sort never
    // allocates, unlike std::stable_sort).
    std::sort(order_.begin(), order_.end(), [this](Index a, Index b) {
      const auto& ra = ranks_[static_cast<std::size_t>(a)];
      const auto& rb = ranks_[static_cast<std::size_t>(b)];
      if (ra < rb) return true;
      if (rb < ra) return false;
      return a < b;
    });

    CrossEntropyIteration log;
    log.iteration = iteration_;
    for (Index j = 0; j < n; ++j) log.feasible_candidates += ranks_[static_cast<std::size_t>(j)].feasible() ? 1 : 0;
    // Keep the best candidate seen: feasible with the highest reward, else the best-ranked infeasible one.
    const Index top = order_.front();
    const CrossEntropyRank& top_rank = ranks_[static_cast<std::size_t>(top)];
    if (!have_best_ || top_rank < best_rank_) {
      have_best_ = true;
      best_rank_ = top_rank;
      result_.best_parameters = candidates_.row(top).transpose();
      result_.best_evaluation = evaluations_[static_cast<std::size_t>(top)];
      result_.feasible = top_rank.feasible();
    }
    // Refit on the elites.
    const Index m = config_.elites;
    const double a = config_.smoothing;
    double elite_reward = 0.0;
    for (Index k = 0; k < d; ++k) {
      double s = 0.0, s2 = 0.0;
      for (Index e = 0; e < m; ++e) {
        const double x = candidates_(order_[static_cast<std::size_t>(e)], k);
        s += x;
        s2 += x * x;
      }
      const double mu = s / static_cast<double>(m);
      const double var = std::max(0.0, s2 / static_cast<double>(m) - mu * mu);
      mean_(k) = a * mean_(k) + (1.0 - a) * mu;
      std_(k) = a * std_(k) + (1.0 - a) * std::sqrt(var) + config_.extra_std;
    }
    for (Index e = 0; e < m; ++e) {
      elite_reward += ranks_[static_cast<std::size_t>(order_[static_cast<std::size_t>(e)])].reward;
    }
    log.elite_mean_reward = elite_reward / static_cast<double>(m);
    log.mean_std = std_.mean();
    log.best_reward = result_.feasible ? result_.best_evaluation.reward : -std::numeric_limits<double>::infinity();
    result_.history.push_back(log);
    ++iteration_;
  }

  /// The result so far (final after done()).
  [[nodiscard]] CrossEntropyMethodResult result() const {
    CrossEntropyMethodResult r = result_;
    r.mean = mean_;
    r.std = std_;
    return r;
  }

 private:
  CrossEntropyMethodConfig config_;
  Vector mean_, std_, lower_, upper_;
  Matrix candidates_;
  Vector candidate_;
  std::vector<CrossEntropyEvaluation> evaluations_;
  std::vector<CrossEntropyRank> ranks_;
  std::vector<Index> order_;
  CrossEntropyMethodResult result_;
  CrossEntropyRank best_rank_;
  bool have_best_ = false;
  Index constraint_count_ = -1;
  Index iteration_ = 0;
};

/// Runs the constrained cross-entropy method to the end (DESIGN 4.4): see CrossEntropyMethod.
template <CrossEntropyObjective F>
[[nodiscard]] CrossEntropyMethodResult cross_entropy_method(F&& evaluate, const Vector& initial_mean,
                                                            const Vector& initial_std, const Vector& lower,
                                                            const Vector& upper, Generator& gen,
                                                            const CrossEntropyMethodConfig& config = {}) {
  CrossEntropyMethod search(initial_mean, initial_std, lower, upper, config);
  while (!search.done()) search.iterate(evaluate, gen);
  return search.result();
}

}  // namespace dial::rl
