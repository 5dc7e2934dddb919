// Experts for the robot-control tasks: the TASE learner trained with the environment's TRUE cost and budget,
// and the demonstrations it produces. Reference: DESIGN 4.5 (constrained entropy maximisation with known costs).
#pragma once

#include <chrono>
#include <cstdint>
#include <optional>
#include <vector>

#include "dial/algorithms/common.hpp"
#include "dial/algorithms/tase.hpp"
#include "dial/concepts.hpp"
#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/rl/lagrange.hpp"
#include "dial/rl/rollout.hpp"

namespace dial::algorithms {

struct ExpertConfig {
  std::int64_t total_steps = 50'000;
  Index trajectories_per_epoch = 20;
  Index gradient_steps = 10;
  double budget = 0.5;            ///< d on the true cost-return (constraint 0)
  SafetyStatistic safety_statistic = SafetyStatistic::cost_return;  ///< what kappa weighs (common.hpp)
  bool use_task_reward = false;   ///< the robot-control experts maximise state entropy only (DESIGN 4.5)
  Index collector_copies = 1;
  /// Each TASE pass is one gradient step on the whole batch (N * T rows: MEPOL's full-batch ascent) instead of
  /// minibatches of ppo.minibatch_size: the exact gradient of the batch's IW estimate. With minibatches,
  /// BasicNav's experts (T = 1200) use up the trust region without gaining entropy; with full-batch passes
  /// they do gain it (docs/results.md, "Experts with full-batch TASE passes"). The critics then also take one
  /// step per pass. Off in every preset: safe IL and safe TL did worse on such experts.
  bool full_batch_passes = false;
  TaseConfig tase{};
  rl::PpoLagrangianConfig ppo = default_ppo();
  nn::GaussianPolicyConfig policy{};  ///< the paper: 2 x 256 ReLU, tanh mean, softplus std
  nn::ValueFunctionConfig value{};    ///< reward and cost critics: 2 x 256 ReLU

  static rl::PpoLagrangianConfig default_ppo() {
    rl::PpoLagrangianConfig c;
    c.epochs = 1;
    return c;
  }
  void validate() const {
    require(total_steps > 0, "Expert total_steps must be positive, got ", total_steps);
    require(trajectories_per_epoch > 0, "Expert trajectories_per_epoch must be positive, got ", trajectories_per_epoch);
    require(gradient_steps > 0 && gradient_steps <= 30, "Expert gradient_steps must lie in [1, 30], got ",
            gradient_steps);
    require_non_negative("Expert budget d", budget);
    require(collector_copies > 0, "Expert collector_copies must be positive, got ", collector_copies);
    check_enumerator(safety_statistic, "Expert safety_statistic");
    tase.validate();
    ppo.validate();
  }
};

/// A TASE expert as a state machine (init / step / done / finish), then demonstrations(count, seed).
template <Environment Env, EntropyEstimator Estimator = entropy::KnnEntropy>
class TaseExpert {
 public:
  using Learner = TaseLearner<Estimator>;

  TaseExpert(Env env, ExpertConfig config, Estimator estimator = Estimator{})
      : env_(std::move(env)), config_(std::move(config)), estimator_(std::move(estimator)) {
    config_.validate();
    require(env_.constraint_count() >= 1, "TaseExpert needs an environment with at least one cost");
  }

  void init(std::uint64_t seed) {
    const Generator root(seed);
    const Index horizon = env_.max_episode_steps();
    rows_per_epoch_ = checked_rows_per_epoch("TaseExpert", config_.trajectories_per_epoch, horizon, env_);
    auto ppo = config_.ppo;
    ppo.horizon = horizon;
    if (config_.full_batch_passes) ppo.minibatch_size = rows_per_epoch_;
    ppo.cost_budget = safety_budget(config_.safety_statistic, config_.budget, ppo.gamma, horizon);
    auto tase = config_.tase;
    tase.safety_statistic = config_.safety_statistic;
    // Without a task reward the reward advantages are exactly zero (not normalised critic noise).
    ppo.use_reward_advantages = config_.use_task_reward;
    learner_.emplace(env_.observation_dim(), env_.action_low(), env_.action_high(), ppo, tase,
                     root.split(0)(), estimator_, config_.policy, config_.value);
    collector_.emplace(env_, config_.collector_copies, root.split(2)());
    buffer_.configure(env_.observation_dim(), env_.action_dim(), env_.constraint_count(), rows_per_epoch_);
    environment_steps_ = 0;
    epoch_ = 0;
    history_.clear();
    history_.reserve(reserved_progress_lines(config_.total_steps, rows_per_epoch_));
  }

  [[nodiscard]] bool done() const noexcept { return learner_ && environment_steps_ >= config_.total_steps; }

  Progress step() {
    require(learner_.has_value(), "TaseExpert::step called before init(seed)");
    require(!done(), "TaseExpert::step called after the run finished");
    const auto start = std::chrono::steady_clock::now();
    buffer_.clear();
    collector_->collect(learner_->policy(), rows_per_epoch_, buffer_);
    environment_steps_ += rows_per_epoch_;
    const Index n = buffer_.size();
    costs_ = buffer_.costs().col(0);
    if (config_.use_task_reward) {
      rewards_ = buffer_.rewards();
    } else {
      rewards_ = Vector::Zero(n);
    }
    learner_->begin_epoch(buffer_);
    Progress p;
    for (Index g = 0; g < config_.gradient_steps; ++g) {
      const auto s = learner_->step(buffer_, rewards_, costs_);
      if (g == 0) p.entropy = s.entropy;
      p.kl = s.kl;
      p.kappa = s.kappa;
      p.damped_kappa = s.damped_kappa;
      if (s.policy_updated) ++p.policy_steps;
      if (!s.policy_updated) break;  // the true cost does not change within the epoch: nothing more to do
    }
    record_epoch(p, ++epoch_, environment_steps_, config_.total_steps, collector_->finished_episodes(),
                 rows_per_epoch_, start);
    history_.push_back(p);
    return p;
  }

  const std::vector<Progress>& finish() {
    require(learner_.has_value(), "TaseExpert::finish called before init(seed)");
    return history_;
  }

  /// Rolls out the trained policy (stochastic actions, so the demonstrations cover what the expert explores)
  /// and keeps episodes whose true cost-return is within the budget d, until `count` are kept. Episode i of
  /// the search uses Generator(seed).split(i). Throws when fewer than `count` safe episodes are found in
  /// `max_episodes` tries (the expert is not safe enough for demonstrations).
  [[nodiscard]] std::vector<Trajectory> demonstrations(Index count, std::uint64_t seed, Index max_episodes = 0) const {
    require(learner_.has_value(), "TaseExpert::demonstrations called before init(seed)");
    require(count > 0, "demonstrations: count must be positive, got ", count);
    if (max_episodes == 0) max_episodes = 10 * count;
    require(max_episodes >= count, "demonstrations: max_episodes ", max_episodes, " is below count ", count);
    return rollout_demonstrations(env_, learner_->policy(), count, seed, config_.budget, max_episodes);
  }

  /// The TASE learner; throws InvalidArgument before init(seed).
  [[nodiscard]] const Learner& learner() const {
    require(learner_.has_value(), "TaseExpert: call init(seed) first");
    return *learner_;
  }
  [[nodiscard]] Learner& learner() {
    require(learner_.has_value(), "TaseExpert: call init(seed) first");
    return *learner_;
  }
  [[nodiscard]] const ExpertConfig& config() const noexcept { return config_; }
  [[nodiscard]] const std::vector<Progress>& history() const noexcept { return history_; }

  /// Episodes of `policy` in copies of `env` with true cost-return <= budget (constraint 0), as Trajectories;
  /// an episode the environment has not ended after max_episode_steps() steps is cut there, as truncated (as in
  /// RolloutCollector). Throws InvalidArgument for count < 1, max_episode_steps() < 1 or an environment
  /// without costs.
  template <Policy P>
  static std::vector<Trajectory> rollout_demonstrations(const Env& env, const P& policy, Index count,
                                                        std::uint64_t seed, double budget, Index max_episodes) {
    require(count > 0, "rollout_demonstrations: count must be positive, got ", count);
    require(env.constraint_count() >= 1, "rollout_demonstrations needs an environment with at least one cost, got ",
            env.constraint_count(), " constraints");
    const Index horizon = env.max_episode_steps();
    require(horizon >= 1, "rollout_demonstrations: max_episode_steps() must be at least 1, got ", horizon);
    const Generator root(seed);
    std::vector<Trajectory> kept;
    RolloutBuffer episode(env.observation_dim(), env.action_dim(), env.constraint_count(), horizon);
    Vector action = Vector::Zero(env.action_dim());
    for (Index e = 0; e < max_episodes && static_cast<Index>(kept.size()) < count; ++e) {
      Env copy = env;
      Generator gen = root.split(static_cast<std::uint64_t>(e));
      episode.clear();
      typename Env::Observation obs = copy.reset(gen);
      double cost = 0.0;
      for (;;) {
        policy.act(obs, gen, action);
        auto s = copy.step(typename Env::Action(action));
        // The environment owns the time limit; this only guards against one that forgets it.
        if (!s.terminated && !s.truncated && episode.size() + 1 >= horizon) s.truncated = true;
        episode.push(obs, action, s);
        cost += s.cost(0);
        if (s.terminated || s.truncated) break;
        obs = s.observation;
      }
      if (cost <= budget) kept.push_back(episode.to_trajectory(0));
    }
    require(static_cast<Index>(kept.size()) == count, "demonstrations: only ", kept.size(), " of ", count,
            " requested episodes stayed within the budget ", budget, " in ", max_episodes, " tries");
    return kept;
  }

 private:
  Env env_;
  ExpertConfig config_;
  Estimator estimator_;
  std::optional<Learner> learner_;
  std::optional<rl::RolloutCollector<Env>> collector_;
  RolloutBuffer buffer_;
  Vector rewards_, costs_;
  Index rows_per_epoch_ = 0;
  std::int64_t environment_steps_ = 0;
  Index epoch_ = 0;
  std::vector<Progress> history_;
};

}  // namespace dial::algorithms
