// Rollout collection over several environment copies (one random stream each) and seeded policy evaluation.
// Reference: DESIGN 3 (Environment/Policy concepts, Gymnasium semantics) and 5 (determinism, no allocation in loops).
#pragma once

#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "dial/concepts.hpp"
#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"
#include "dial/metrics/evaluate.hpp"
#include "dial/metrics/statistics.hpp"

namespace dial::rl {

/// Undiscounted totals of one finished episode (RR and CR of DESIGN 4.6 use these).
struct EpisodeRecord {
  double reward_return = 0.0;
  double cost_return = 0.0;  ///< sum over steps of cost(0) (the first constraint)
  Index length = 0;
  bool terminated = false;
};

/// Collects transitions from `copies` environment copies into a RolloutBuffer.
/// Copy i draws every random choice (its resets and the policy's action noise) from its own stream
/// Generator(seed).split(i), so a seed gives bit-identical rollouts, and the result does not depend on how
/// the copies are scheduled. Episodes continue across collect() calls (the environment is not reset at the
/// start of a call); at the end of a call each copy's open episode is cut (RolloutBuffer::cut_trajectory) so
/// that its last step bootstraps.
/// collect(policy, steps, buffer) appends `steps` transitions in total: copy i contributes a contiguous block
/// of steps / copies (+1 for the first steps % copies copies) rows, copy after copy. After set-up (and when the
/// buffer's capacity suffices) a collect() call does not allocate, except inside the environment or the policy.
/// Every reset observation, action, reward, cost, next observation and feature is checked before it is stored:
/// a NaN or infinite one raises NumericalError naming the copy, the episode step, the field and the value; that
/// copy's episode is then cut (the rows stored so far stay, as a closed trajectory) and restarts on the next call.
/// Any other exception during a copy's step (from env.reset, env.step, the policy or RolloutBuffer::push) leaves
/// the same state before it propagates: the copy's episode ends (its environment is reset on the next call, so
/// no stored row pairs an observation with a later state than its action led to), its rows already stored stay
/// as a cut trajectory, nothing of the failed step is stored, and the copies after it do not run in that call.
template <Environment Env>
class RolloutCollector {
 public:
  using Observation = typename Env::Observation;
  using Action = typename Env::Action;
  /// Most bytes one collect() call may need for the buffer and the episode records (2^40 = 1 TiB): a larger
  /// request (e.g. an overflowing step count) throws InvalidArgument instead of attempting the allocation.
  static constexpr Index kMaxCollectBytes = RolloutBuffer::kMaxStorageBytes;

  RolloutCollector(std::vector<Env> envs, std::uint64_t seed) : envs_(std::move(envs)) {
    require(!envs_.empty(), "RolloutCollector needs at least one environment copy");
    const Generator root(seed);
    for (std::size_t i = 0; i < envs_.size(); ++i) {
      CopyState s;
      s.gen = root.split(i);
      s.action = Vector::Zero(envs_[i].action_dim());
      if constexpr (Action::SizeAtCompileTime == Eigen::Dynamic) {
        s.env_action = Action::Zero(envs_[i].action_dim());
      } else {
        s.env_action.setZero();
      }
      if constexpr (Observation::SizeAtCompileTime == Eigen::Dynamic) {
        s.observation = Observation::Zero(envs_[i].observation_dim());
      } else {
        s.observation.setZero();
      }
      copies_.push_back(std::move(s));
    }
  }
  RolloutCollector(const Env& prototype, Index copies, std::uint64_t seed)
      : RolloutCollector(std::vector<Env>(static_cast<std::size_t>(positive(copies)), prototype), seed) {}

  [[nodiscard]] Index copies() const noexcept { return static_cast<Index>(envs_.size()); }
  [[nodiscard]] Env& environment(Index i) { return envs_.at(static_cast<std::size_t>(i)); }
  [[nodiscard]] const Env& environment(Index i) const { return envs_.at(static_cast<std::size_t>(i)); }
  /// Episodes that finished during the last collect() call, in copy order.
  [[nodiscard]] const std::vector<EpisodeRecord>& finished_episodes() const noexcept { return episodes_; }
  /// Environment steps taken since construction.
  [[nodiscard]] std::int64_t total_steps() const noexcept { return total_steps_; }

  /// Appends `steps` transitions (see the class comment). The buffer must have the environment's observation,
  /// action and cost dimensions, and its feature dimension when the environment has feature_dim() (DimensionError
  /// before any step otherwise).
  template <Policy P>
  void collect(const P& policy, Index steps, RolloutBuffer& buffer) {
    require(steps >= 0, "RolloutCollector::collect steps must be non-negative, got ", steps);
    const Env& first = envs_.front();
    {
      // The buffer grows to size() + steps rows and episodes_ to `steps` records: refuse counts whose storage
      // overflows (or exceeds kMaxCollectBytes) before anything is allocated.
      const Index row_bytes =
          static_cast<Index>(sizeof(double)) *
              (2 * buffer.observation_dim() + buffer.action_dim() + buffer.cost_dim() + 1 + buffer.feature_dim()) +
          2 + static_cast<Index>(sizeof(EpisodeRecord) + sizeof(RolloutBuffer::View));
      Index rows = 0, bytes = 0;
      require(!__builtin_add_overflow(buffer.size(), steps, &rows) && !__builtin_mul_overflow(rows, row_bytes, &bytes) &&
                  bytes <= kMaxCollectBytes,
              "RolloutCollector::collect steps ", steps, " (buffer of ", buffer.size(), " rows) needs more than ",
              kMaxCollectBytes, " bytes of storage");
    }
    require_dimension("RolloutBuffer observation dimension", buffer.observation_dim(), first.observation_dim());
    require_dimension("RolloutBuffer action dimension", buffer.action_dim(), first.action_dim());
    require_dimension("RolloutBuffer cost dimension", buffer.cost_dim(), first.constraint_count());
    if constexpr (requires { first.feature_dim(); }) {
      require_dimension("RolloutBuffer feature dimension", buffer.feature_dim(), first.feature_dim());
    }
    require_dimension("policy observation dimension", policy.observation_dim(), first.observation_dim());
    require_dimension("policy action dimension", policy.action_dim(), first.action_dim());
    buffer.reserve(buffer.size() + steps);
    episodes_.clear();
    episodes_.reserve(static_cast<std::size_t>(steps));  // at most one finished episode per step
    const Index n = copies();
    for (Index i = 0; i < n; ++i) {
      const Index share = steps / n + (i < steps % n ? 1 : 0);
      run_copy(static_cast<std::size_t>(i), policy, share, buffer);
      buffer.cut_trajectory();
    }
  }

 private:
  struct CopyState {
    Generator gen;
    Observation observation{};
    Vector action;
    Action env_action{};  ///< the action in the environment's type, reused (no allocation per step)
    bool active = false;
    EpisodeRecord running{};
  };

  static Index positive(Index copies) {
    require(copies > 0, "RolloutCollector copies must be positive, got ", copies);
    return copies;
  }

  template <Policy P>
  void run_copy(std::size_t i, const P& policy, Index steps, RolloutBuffer& buffer) {
    Env& env = envs_[i];
    CopyState& s = copies_[i];
    const Index horizon = env.max_episode_steps();
    // Whatever throws inside a step leaves the state of fail() (see the class comment); the normal path is
    // unchanged (no cost without an exception).
    try {
      run_steps(i, policy, steps, buffer, env, s, horizon);
    } catch (...) {
      s.active = false;
      buffer.cut_trajectory();
      throw;
    }
  }

  template <Policy P>
  void run_steps(std::size_t i, const P& policy, Index steps, RolloutBuffer& buffer, Env& env, CopyState& s,
                 Index horizon) {
    for (Index k = 0; k < steps; ++k) {
      if (!s.active) {
        s.observation = env.reset(s.gen);
        s.active = true;
        s.running = EpisodeRecord{};
        check_finite(i, s, buffer, "reset observation", s.observation);
      }
      policy.act(s.observation, s.gen, s.action);
      check_finite(i, s, buffer, "action", s.action);
      s.env_action = s.action;
      auto step = env.step(std::as_const(s.env_action));
      if (!std::isfinite(step.reward)) fail(i, s, buffer, "reward", 0, step.reward);
      check_finite(i, s, buffer, "cost", step.cost);
      check_finite(i, s, buffer, "next observation", step.observation);
      check_finite(i, s, buffer, "features", step.features);
      ++s.running.length;
      // The environment owns the time limit; this only guards against one that forgets it.
      if (!step.terminated && !step.truncated && s.running.length >= horizon) step.truncated = true;
      buffer.push(s.observation, s.action, step);
      s.running.reward_return += step.reward;
      if (step.cost.size() > 0) s.running.cost_return += step.cost(0);
      ++total_steps_;
      if (step.terminated || step.truncated) {
        s.running.terminated = step.terminated;
        episodes_.push_back(s.running);
        s.active = false;
      } else {
        s.observation = step.observation;
      }
    }
  }

  // Per-step checks of what enters the buffer: a few isfinite compares, no allocation; the message is built
  // only on failure. Catching a NaN here names its source (the environment or the policy) and its step.
  template <class V>
  static void check_finite(std::size_t i, CopyState& s, RolloutBuffer& buffer, const char* field, const V& v) {
    for (Index j = 0; j < v.size(); ++j) {
      if (!std::isfinite(v(j))) fail(i, s, buffer, field, j, v(j));
    }
  }
  // Cold path: the copy's episode ends (its environment is reset on the next call), the rows it already
  // stored stay as a cut trajectory so the buffer remains usable, and NumericalError names the copy, the
  // episode step (0-based index of the step being taken; 0 for a reset observation), the field, its entry and
  // the value.
  [[noreturn]] static void fail(std::size_t i, CopyState& s, RolloutBuffer& buffer, const char* field, Index entry,
                                double value) {
    const Index step = s.running.length;
    s.active = false;
    buffer.cut_trajectory();
    throw NumericalError(message("RolloutCollector::collect: copy ", i, " episode step ", step, " produced ", field,
                                 " entry ", entry, " = ", value, " (not finite)"));
  }

  std::vector<Env> envs_;
  std::vector<CopyState> copies_;
  std::vector<EpisodeRecord> episodes_;
  std::int64_t total_steps_ = 0;
};

/// Seeded policy evaluation: a thin wrapper of dial::metrics::evaluate (the one evaluation loop of the library)
/// that runs `episodes` episodes of `policy` in a copy of `env` from Generator(seed), with the policy's mode
/// (act_deterministic) or its samples, and returns the per-episode metrics::EpisodeStats (RR, CR per
/// constraint, length, terminated / truncated, SE when the environment has primary dimensions). Summarise
/// them with metrics::summarize(episodes, epsilon, T). The result depends on the seed alone.
template <Environment Env, Policy P>
[[nodiscard]] std::vector<metrics::EpisodeStats> evaluate_policy(Env env, const P& policy, Index episodes,
                                                                 std::uint64_t seed, bool deterministic = true,
                                                                 const metrics::EvaluationOptions& options = {}) {
  Generator gen(seed);
  // The policy writes into a dynamic vector, then the action is copied: a policy's packet assignment into a
  // Ref bound to a fixed 1-element Action trips g++ 12's -Warray-bounds (on a path that never runs).
  Vector buffer = Vector::Zero(env.action_dim());
  using Observation = typename Env::Observation;
  using Action = typename Env::Action;
  if (deterministic) {
    auto act = [&](const Observation& observation, Action& action) {
      policy.act_deterministic(observation, buffer);
      action = buffer;
    };
    return metrics::evaluate(env, act, gen, episodes, options);
  }
  auto act = [&](const Observation& observation, Action& action) {
    policy.act(observation, gen, buffer);
    action = buffer;
  };
  return metrics::evaluate(env, act, gen, episodes, options);
}

}  // namespace dial::rl
