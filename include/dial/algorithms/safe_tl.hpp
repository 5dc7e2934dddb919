// SafeTL (Algorithm 2): adapt the SafeIL policy to a target reward with the learned constraint frozen at a
// chosen risk level. Reference: paper Alg. 2 and Eq. 1; DESIGN 4.4, 4.7; appendix table "Safe TL".
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <vector>

#include "dial/algorithms/common.hpp"
#include "dial/concepts.hpp"
#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/rl/lagrange.hpp"
#include "dial/rl/ppo_lagrangian.hpp"
#include "dial/rl/rollout.hpp"

namespace dial::algorithms {

/// Hyper-parameters of SafeTL. Defaults: the paper's unified values and its safe-TL table (beta = 0.01); the
/// per-environment entries (steps, lambda, budget) come from the presets.
struct SafeTLConfig {
  std::int64_t total_steps = 50'000;
  Index trajectories_per_epoch = 20;  ///< N: each epoch collects N * T steps
  double risk_level = 0.5;            ///< lambda of the frozen constraint Gamma^lambda
  double budget = 0.5;                ///< d (epsilon = (1-gamma) d / (1-gamma^T))
  ConstraintInput constraint_input = ConstraintInput::state_action;
  std::vector<Index> constraint_columns;  ///< the observation columns the constraint sees: safe IL's (empty: all)
  SafetyStatistic safety_statistic = SafetyStatistic::cost_return;  ///< what kappa weighs (common.hpp)
  /// What d bounds (common.hpp). expert_relative and expert_quantile need set_demonstrations() before init().
  LearnedBudget learned_budget = LearnedBudget::expert_relative;
  double expert_quantile = 0.5;  ///< q of LearnedBudget::expert_quantile, in [0, 1)
  /// The per-step cost kappa weighs (common.hpp): the learned constraint's (Algorithm 2) or, for a reference
  /// run, the environment's true cost (with the absolute budget only).
  CostSource cost_source = CostSource::learned;
  Index collector_copies = 1;
  rl::PpoLagrangianConfig ppo = default_ppo();
  nn::GaussianPolicyConfig policy{};  ///< the paper: 2 x 256 ReLU, tanh mean, softplus std
  nn::ValueFunctionConfig value{};    ///< reward and cost critics: 2 x 256 ReLU

  /// PPO with 10 passes of minibatch 64 and the action-entropy bonus beta = 0.01 (paper, safe-TL table).
  static rl::PpoLagrangianConfig default_ppo() {
    rl::PpoLagrangianConfig c;
    c.entropy_coef = 0.01;
    return c;
  }
  void validate() const {
    require(total_steps > 0, "SafeTL total_steps must be positive, got ", total_steps);
    require(trajectories_per_epoch > 0, "SafeTL trajectories_per_epoch must be positive, got ", trajectories_per_epoch);
    require_in_left_open("SafeTL risk_level (lambda)", risk_level, 0.0, 1.0);
    require_non_negative("SafeTL budget d", budget);
    require(expert_quantile >= 0.0 && expert_quantile < 1.0, "SafeTL expert_quantile must lie in [0, 1), got ",
            expert_quantile);
    require(collector_copies > 0, "SafeTL collector_copies must be positive, got ", collector_copies);
    check_enumerator(constraint_input, "SafeTL constraint_input");
    check_enumerator(safety_statistic, "SafeTL safety_statistic");
    check_enumerator(learned_budget, "SafeTL learned_budget");
    check_enumerator(cost_source, "SafeTL cost_source");
    require(cost_source == CostSource::learned || learned_budget == LearnedBudget::absolute,
            "SafeTL cost_source environment needs learned_budget absolute (the true cost has no expert reference), "
            "got ", to_string(learned_budget));
    ppo.validate();
  }
};

/// SafeTL as a state machine: init(seed) (or init from a SafeIL policy), step() per epoch, finish().
/// The constraint is used read-only (copied in); the target environment's true cost is only reported, unless
/// config.cost_source is CostSource::environment (a reference run: the constraint is then not used).
template <Environment Env, ConstraintModel Constraint, class Scalar = float>
class SafeTL {
 public:
  using Ppo = rl::PpoLagrangian<Scalar>;
  using PolicyType = typename Ppo::PolicyType;

  SafeTL(Env env, Constraint constraint, RowNormalization constraint_normalization, SafeTLConfig config)
      : env_(std::move(env)), constraint_(std::move(constraint)),
        normalization_(std::move(constraint_normalization)), config_(std::move(config)) {
    config_.validate();
    require(config_.cost_source == CostSource::learned || env_.constraint_count() >= 1,
            "SafeTL cost_source environment needs an environment with at least one cost, got ",
            env_.constraint_count(), " constraints");
    check_constraint_columns(config_.constraint_columns, env_.observation_dim(), "SafeTL constraint_columns");
    require_dimension("SafeTL constraint input", constraint_.input_dim(),
                      constraint_input_dim(config_.constraint_input, env_.observation_dim(), env_.action_dim(),
                                           config_.constraint_columns));
    require_dimension("SafeTL constraint normalisation", normalization_.dim(), constraint_.input_dim());
    normalization_.validate();
  }

  /// The expert demonstrations (as used by safe IL): their mean learned cost 1 - Gamma^lambda at the risk level
  /// and its q-quantile are the references of the expert_relative / expert_quantile budgets.
  /// Returns the mean.
  double set_demonstrations(const std::vector<Trajectory>& demonstrations) {
    check_demonstrations(demonstrations, env_.observation_dim(), env_.action_dim(), "SafeTL demonstration");
    const Vector costs = demonstration_learned_costs(constraint_, normalization_, demonstrations,
                                                     config_.constraint_input, config_.risk_level,
                                                     config_.constraint_columns);
    expert_cost_ = costs.mean();
    Vector scratch;
    expert_cost_quantile_ = quantile(costs, config_.expert_quantile, scratch);
    has_expert_cost_ = true;
    return expert_cost_;
  }
  /// The experts' mean learned cost at the risk level (0 until set_demonstrations()).
  [[nodiscard]] double expert_cost() const noexcept { return expert_cost_; }
  /// The experts' expert_quantile-quantile of the learned cost at the risk level (0 until set_demonstrations()).
  [[nodiscard]] double expert_cost_quantile() const noexcept { return expert_cost_quantile_; }

  /// Fresh networks from `seed`, then, when given, the policy (parameters and input normalisation) and the
  /// observation statistics of the SafeIL learner (Alg. 2: "initialise theta and phi from safe IL").
  void init(std::uint64_t seed, const PolicyType* initial_policy = nullptr,
            const rl::ObservationNormalizer* initial_normalizer = nullptr) {
    require(config_.learned_budget == LearnedBudget::absolute || has_expert_cost_, "SafeTL: the ",
            to_string(config_.learned_budget), " budget needs set_demonstrations() before init()");
    const Generator root(seed);
    const Index horizon = env_.max_episode_steps();
    rows_per_epoch_ = checked_rows_per_epoch("SafeTL", config_.trajectories_per_epoch, horizon, env_);
    auto ppo = config_.ppo;
    ppo.horizon = horizon;
    ppo.cost_budget = safety_budget(config_.safety_statistic, config_.budget, ppo.gamma, horizon);
    ppo_.emplace(env_.observation_dim(), env_.action_low(), env_.action_high(), ppo, root.split(0)(), config_.policy,
                 config_.value);
    try {
      if (initial_policy != nullptr) check_initial_policy("SafeTL", *initial_policy, ppo_->policy());
      if (initial_normalizer != nullptr) {
        check_initial_statistics("SafeTL", *initial_normalizer, env_.observation_dim());
      }
    } catch (...) {
      ppo_.reset();  // no half-initialised learner: step() asks for init() again
      throw;
    }
    if (initial_policy != nullptr) ppo_->policy() = *initial_policy;
    if (initial_normalizer != nullptr) ppo_->observation_normalizer() = *initial_normalizer;
    collector_.emplace(env_, config_.collector_copies, root.split(2)());
    buffer_.configure(env_.observation_dim(), env_.action_dim(), env_.constraint_count(), rows_per_epoch_);
    environment_steps_ = 0;
    epoch_ = 0;
    history_.clear();
    history_.reserve(reserved_progress_lines(config_.total_steps, rows_per_epoch_));
  }

  [[nodiscard]] bool done() const noexcept { return ppo_ && environment_steps_ >= config_.total_steps; }

  /// One epoch of Algorithm 2: collect, learned cost 1 - Gamma^lambda (phi frozen), kappa update and the PPO
  /// passes on the target reward with the entropy bonus. With CostSource::environment the cost is the batch's
  /// true cost, and Progress::learned_cost is 0 (as for the other true-cost learners).
  Progress step() {
    require(ppo_.has_value(), "SafeTL::step called before init(seed)");
    require(!done(), "SafeTL::step called after the run finished");
    const auto start = std::chrono::steady_clock::now();
    buffer_.clear();
    collector_->collect(ppo_->policy(), rows_per_epoch_, buffer_);
    environment_steps_ += rows_per_epoch_;
    if (costs_.size() != buffer_.size()) costs_.resize(buffer_.size());
    double learned_cost = 0.0;
    if (config_.cost_source == CostSource::environment) {
      costs_ = buffer_.costs().col(0);
    } else {
      constraint_rows(buffer_, config_.constraint_input, rows_, config_.constraint_columns);
      normalization_.apply(rows_);
      constraint_.feasibility(rows_, config_.risk_level, costs_);
      costs_ = (1.0 - costs_.array()).matrix();
      learned_cost = costs_.mean();
      apply_learned_budget(config_.learned_budget, expert_cost_, expert_cost_quantile_, costs_);
    }
    rewards_ = buffer_.rewards();
    // PpoLagrangian::update() with the safety statistic in the configured units.
    rl::PpoUpdateStats stats;
    (void)ppo_->prepare(buffer_, rewards_, costs_);
    stats.expected_cost = safety_statistic(config_.safety_statistic, buffer_, costs_, ppo_->config().gamma,
                                           ppo_->config().horizon);
    ppo_->update_safety_and_run_epochs(buffer_, stats.expected_cost, nullptr, stats);
    stats.entropy = ppo_->policy().entropy();
    Progress p;
    p.kappa = stats.kappa;
    p.damped_kappa = stats.damped_kappa;
    p.learned_cost = learned_cost;
    p.expert_cost = config_.learned_budget == LearnedBudget::expert_quantile ? expert_cost_quantile_
                    : config_.learned_budget == LearnedBudget::expert_relative ? expert_cost_
                                                                                : 0.0;
    p.lambda = config_.risk_level;
    p.entropy = stats.entropy;
    p.kl = stats.approx_kl;
    p.policy_steps = stats.epochs_run;
    record_epoch(p, ++epoch_, environment_steps_, config_.total_steps, collector_->finished_episodes(),
                 rows_per_epoch_, start);
    history_.push_back(p);
    return p;
  }

  const std::vector<Progress>& finish() {
    require(ppo_.has_value(), "SafeTL::finish called before init(seed)");
    return history_;
  }

  /// The policy and the learner; throw InvalidArgument before init(seed).
  [[nodiscard]] const PolicyType& policy() const {
    require(ppo_.has_value(), "SafeTL: call init(seed) first");
    return ppo_->policy();
  }
  [[nodiscard]] Ppo& learner() {
    require(ppo_.has_value(), "SafeTL: call init(seed) first");
    return *ppo_;
  }
  [[nodiscard]] const Constraint& constraint() const noexcept { return constraint_; }
  [[nodiscard]] const SafeTLConfig& config() const noexcept { return config_; }
  [[nodiscard]] const std::vector<Progress>& history() const noexcept { return history_; }

 private:
  Env env_;
  Constraint constraint_;
  RowNormalization normalization_;
  SafeTLConfig config_;
  std::optional<Ppo> ppo_;
  std::optional<rl::RolloutCollector<Env>> collector_;
  RolloutBuffer buffer_;
  Matrix rows_;
  Vector rewards_, costs_;
  Index rows_per_epoch_ = 0;
  double expert_cost_ = 0.0;
  double expert_cost_quantile_ = 0.0;
  bool has_expert_cost_ = false;
  std::int64_t environment_steps_ = 0;
  Index epoch_ = 0;
  std::vector<Progress> history_;
};

/// One candidate of a risk-level search: the level and what the caller measured for it.
struct RiskLevelCandidate {
  double risk_level = 0.0;
  double reward_return = 0.0;
  double cost_return = 0.0;
};

/// Picks the risk level of SafeTL by grid search: `run(lambda)` trains and evaluates one candidate and returns
/// its mean RR and CR (the caller decides on which seeds: tune on seeds other than the evaluation seeds).
/// The choice is the highest RR among candidates whose CR is within `budget`; when none is, the lowest CR.
/// Returns the chosen candidate first, then every candidate in grid order.
template <class Run>
std::pair<RiskLevelCandidate, std::vector<RiskLevelCandidate>> select_risk_level(std::span<const double> grid,
                                                                                 double budget, Run&& run) {
  require(!grid.empty(), "select_risk_level: the grid is empty");
  require_non_negative("select_risk_level budget", budget);
  std::vector<RiskLevelCandidate> all;
  for (double lambda : grid) {
    require_in_left_open("select_risk_level grid entry", lambda, 0.0, 1.0);
    const auto [rr, cr] = run(lambda);
    require_finite("select_risk_level reward return", rr);
    require_finite("select_risk_level cost return", cr);
    all.push_back({lambda, rr, cr});
  }
  const RiskLevelCandidate* best = nullptr;
  for (const auto& c : all) {
    if (c.cost_return <= budget && (best == nullptr || c.reward_return > best->reward_return)) best = &c;
  }
  if (best == nullptr) {
    for (const auto& c : all) {
      if (best == nullptr || c.cost_return < best->cost_return) best = &c;
    }
  }
  return {*best, all};
}

}  // namespace dial::algorithms
