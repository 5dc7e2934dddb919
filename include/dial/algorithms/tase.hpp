// Task-agnostic safe exploration (TASE) policy learner: PPO-Lagrangian plus beta x the importance-weighted k-NN
// state entropy under its KL trust region. Reference: paper Eq. 9-11 and Alg. 1 (policy part); DESIGN 4.3, 4.4, 4.7.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <tuple>

#include "dial/algorithms/common.hpp"
#include "dial/concepts.hpp"
#include "dial/core/error.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"
#include "dial/entropy/importance_weights.hpp"
#include "dial/entropy/knn_entropy.hpp"
#include "dial/rl/ppo_lagrangian.hpp"

namespace dial::algorithms {

/// Hyper-parameters of the TASE ascent (paper Table "Safe IL": beta and delta per environment; unified: k = 4).
struct TaseConfig {
  double entropy_coef = 0.01;  ///< beta, weight of the state-entropy term in Eq. 11
  double trust_region = 0.5;   ///< delta: policy steps stop once the k-NN KL estimate of the weights exceeds it
  /// Which observation entries are the entropy particles (empty: all of them). The particles are the
  /// next-states s_1..s_T of every trajectory (DESIGN 4.3).
  std::vector<Index> particle_dims{};
  /// What the safety weight compares with the PPO config's cost_budget (which must be in the same units:
  /// safety_budget()). See common.hpp.
  SafetyStatistic safety_statistic = SafetyStatistic::cost_return;
  /// Divide the entropy term by (1 + kappa~) like the PPO-Lagrangian surrogate (A_r - kappa~ A_c) / (1 + kappa~),
  /// so that Eq. 11's balance beta H vs kappa~ J_kappa holds (true), or add it unscaled (false).
  bool scale_entropy_with_damping = true;
  /// Halvings tried when a policy step leaves the trust region (0: keep the step that crosses delta and stop
  /// the epoch's policy updates after it, the paper's "repeat while KL <= delta" read literally).
  Index backtracking_steps = 6;

  void validate() const {
    require_non_negative("TASE entropy_coef (beta)", entropy_coef);
    require_positive("TASE trust_region (delta)", trust_region);
    require(backtracking_steps >= 0 && backtracking_steps <= 30, "TASE backtracking_steps must lie in [0, 30], got ",
            backtracking_steps);
    for (Index d : particle_dims) require(d >= 0, "TASE particle_dims entries must be non-negative, got ", d);
    check_enumerator(safety_statistic, "TASE safety_statistic");
  }
};

/// What one TASE gradient step did.
struct TaseStepStats {
  double entropy = 0.0;          ///< IW k-NN entropy of the batch under the current policy (Eq. 10), before the step
  double kl = 0.0;               ///< k-NN KL estimate of the weights (trust-region statistic), before the step
  bool policy_updated = false;   ///< false once the trust region was reached (or the estimate was not finite)
  Index backtracks = 0;          ///< halvings of the step needed to stay within the trust region
  double expected_cost = 0.0;    ///< expected cost of the signal in the safety units (J_kappa + budget)
  double kappa = 0.0;
  double damped_kappa = 0.0;
  rl::PpoUpdateStats ppo{};
};

/// The policy side of SafeIL (and of the TASE experts): one PpoLagrangian learner whose every pass over the
/// batch also ascends beta * H(IW k-NN) through per-step coefficients on log pi (DESIGN 4.3: dH/dtheta =
/// sum_t c_t grad log pi(a_t|s_t)). Usage per epoch:
///   begin_epoch(buffer)                      // theta_old = theta: log pi_old, particles, neighbour search (once)
///   for each gradient step: step(buffer, rewards, costs)   // kappa update + (if KL <= delta) one PPO pass
/// Within an epoch the neighbour search is never repeated; only the weights change. Nor is the policy's pass over
/// the batch for the entropy and KL while the policy is unchanged: entropy_and_kl() keeps its last result and
/// gives it again for the same parameters, input normalisation and buffer (once the trust region is reached,
/// the epoch's remaining steps update only the safety weight). A step that will not move the policy skips the
/// PPO preparation (critic values, advantages, log pi_old) too. The results are those of computing everything
/// on every step, bit for bit.
template <EntropyEstimator Estimator = entropy::KnnEntropy, class Scalar = float>
class TaseLearner {
 public:
  using Ppo = rl::PpoLagrangian<Scalar>;

  /// `ppo_config.epochs` is the number of passes over the batch per gradient step (1 is the paper's schedule:
  /// the gradient steps are the repeats). Observation normalisation is handled here, once per epoch, so that
  /// pi_old stays fixed within the epoch.
  TaseLearner(Index observation_dim, const Vector& action_low, const Vector& action_high,
              rl::PpoLagrangianConfig ppo_config, const TaseConfig& config, std::uint64_t seed,
              Estimator estimator = Estimator{}, const nn::GaussianPolicyConfig& policy_config = {},
              const nn::ValueFunctionConfig& value_config = {})
      : config_(config),
        normalize_(ppo_config.normalize_observations),
        ppo_(observation_dim, action_low, action_high, without_normalization(ppo_config), seed, policy_config,
             value_config),
        estimator_(std::move(estimator)) {
    config.validate();
    // Algorithm 1 updates kappa once per gradient step, and a TASE step is one: step() does that itself.
    require(!ppo_config.safety_update_per_step,
            "TASE updates the safety weight once per gradient step (its step()); PpoLagrangianConfig "
            "safety_update_per_step applies to PpoLagrangian::update() and SafeTL, got true");
    for (Index d : config.particle_dims) {
      require(d < observation_dim, "TASE particle_dims entry ", d, " is not below the observation dimension ",
              observation_dim);
    }
  }

  [[nodiscard]] Ppo& ppo() noexcept { return ppo_; }
  [[nodiscard]] const Ppo& ppo() const noexcept { return ppo_; }
  [[nodiscard]] typename Ppo::PolicyType& policy() noexcept { return ppo_.policy(); }
  [[nodiscard]] const typename Ppo::PolicyType& policy() const noexcept { return ppo_.policy(); }
  [[nodiscard]] const TaseConfig& config() const noexcept { return config_; }
  [[nodiscard]] const Estimator& estimator() const noexcept { return estimator_; }
  /// Whether the trust region has stopped the policy updates of the current epoch.
  [[nodiscard]] bool trust_region_reached() const noexcept { return stopped_; }

  /// Starts an epoch on a freshly collected batch: observation statistics (once), log pi_old of every row,
  /// the particles and their neighbour search.
  void begin_epoch(const RolloutBuffer& buffer) {
    const Index n = buffer.size();
    require(n > 0, "TASE begin_epoch needs a non-empty buffer");
    require(buffer.trajectory_count() > 0 &&
                buffer.trajectories().back().begin + buffer.trajectories().back().length == n,
            "TASE needs every buffer row inside a closed trajectory (call cut_trajectory())");
    if (normalize_) ppo_.update_observation_statistics(buffer.observations());
    if (old_log_prob_.size() != n) {
      old_log_prob_.resize(n);
      log_prob_.resize(n);
      weights_.resize(n);
      dh_dlogw_.resize(n);
      coefficients_.resize(n);
      extra_.resize(n);
    }
    ppo_.policy().log_prob(buffer.observations(), buffer.actions(), old_log_prob_);
    if (config_.particle_dims.empty()) {
      estimator_.prepare(buffer.next_observations());
    } else {
      particles_.resize(n, static_cast<Index>(config_.particle_dims.size()));
      for (std::size_t j = 0; j < config_.particle_dims.size(); ++j) {
        particles_.col(static_cast<Index>(j)) = buffer.next_observations().col(config_.particle_dims[j]);
      }
      estimator_.prepare(particles_);
    }
    saved_parameters_ = ppo_.policy().parameters();
    stopped_ = false;
    rows_ = n;
    estimate_buffer_ = nullptr;
  }

  /// The IW entropy and KL of the batch under the current policy (relative to pi_old of begin_epoch()).
  /// Leaves the weights in weights(). When the policy's parameters and input normalisation and the buffer are
  /// those of the last call in this epoch, that call's result is returned without evaluating the policy again.
  std::pair<double, double> entropy_and_kl(const RolloutBuffer& buffer) {
    require_dimension("TASE batch (call begin_epoch first)", buffer.size(), rows_);
    const auto& policy = ppo_.policy();
    if (estimate_buffer_ == &buffer && policy.parameters() == estimate_parameters_ &&
        policy.input_normalization().shift == estimate_normalization_.shift &&
        policy.input_normalization().inv_scale == estimate_normalization_.inv_scale) {
      return estimate_;
    }
    estimate_buffer_ = nullptr;  // until the new result is complete (the evaluation may throw)
    estimate_ = evaluate_entropy_and_kl(buffer);
    estimate_buffer_ = &buffer;
    estimate_parameters_ = policy.parameters();
    estimate_normalization_ = policy.input_normalization();
    return estimate_;
  }

  /// One gradient step (Alg. 1, policy part) with the per-row reward and cost signals: PPO advantages for the
  /// signals, the safety-weight update, then — while the k-NN KL of the weights stays within delta — one PPO
  /// pass whose objective also carries beta * H. When the estimate is not finite the last valid parameters are
  /// restored and the epoch's policy updates stop.
  TaseStepStats step(const RolloutBuffer& buffer, const Eigen::Ref<const Vector>& rewards,
                     const Eigen::Ref<const Vector>& costs) {
    TaseStepStats stats;
    ppo_.check_batch(buffer, rewards, costs);
    stats.expected_cost =
        safety_statistic(config_.safety_statistic, buffer, costs, ppo_.config().gamma, ppo_.config().horizon);
    if (ppo_.config().update_safety_weight) ppo_.safety_weight().update(stats.expected_cost);
    stats.kappa = ppo_.safety_weight().kappa();
    stats.damped_kappa = ppo_.safety_weight().damped();
    const auto [h, kl] = entropy_and_kl(buffer);
    stats.entropy = h;
    stats.kl = kl;
    if (!std::isfinite(h) || !std::isfinite(kl)) {
      ppo_.policy().parameters() = saved_parameters_;
      stopped_ = true;
    }
    if (stopped_ || kl > config_.trust_region) {
      stopped_ = true;
      return stats;
    }
    // Critic values, advantages and log pi_old: read by the PPO pass alone, and independent of the kappa update
    // and of the entropy above, so computing them only here changes no bit.
    (void)ppo_.prepare(buffer, rewards, costs);
    saved_parameters_ = ppo_.policy().parameters();
    // c_t = dH / dlog pi(a_t|s_t); the minibatch objective averages extra_i log pi_i over its rows, so
    // extra = beta * N * c makes each minibatch an unbiased estimate of beta * grad H.
    estimator_.gradient(weights_, dh_dlogw_);
    entropy::log_prob_coefficients(weights_, dh_dlogw_, buffer.trajectories(), coefficients_);
    const double damping = config_.scale_entropy_with_damping ? 1.0 + ppo_.safety_weight().damped() : 1.0;
    extra_ = (config_.entropy_coef * static_cast<double>(rows_) / damping) * coefficients_;
    ppo_.run_epochs(buffer, ppo_.safety_weight().damped(), &extra_, stats.ppo);
    if (config_.backtracking_steps > 0) {
      // Trust region as a constraint on the accepted step (TRPO-style backtracking): halve the step towards the
      // parameters before it until the k-NN KL of the weights is within delta; undo it when no halving is.
      auto [h_new, kl_new] = entropy_and_kl(buffer);
      auto& theta = ppo_.policy().parameters();
      while (!(std::isfinite(h_new) && kl_new <= config_.trust_region) &&
             stats.backtracks < config_.backtracking_steps) {
        theta = (theta + saved_parameters_) * Scalar(0.5);
        ++stats.backtracks;
        std::tie(h_new, kl_new) = entropy_and_kl(buffer);
      }
      if (!(std::isfinite(h_new) && kl_new <= config_.trust_region)) {
        theta = saved_parameters_;
        stopped_ = true;
        stats.ppo.kappa = stats.kappa;
        stats.ppo.damped_kappa = stats.damped_kappa;
        stats.ppo.expected_cost = stats.expected_cost;
        return stats;
      }
    }
    stats.ppo.kappa = stats.kappa;
    stats.ppo.damped_kappa = stats.damped_kappa;
    stats.ppo.expected_cost = stats.expected_cost;
    stats.policy_updated = true;
    return stats;
  }

  /// The normalised particle weights of the last entropy_and_kl() / step().
  [[nodiscard]] const Vector& weights() const noexcept { return weights_; }

 private:
  static rl::PpoLagrangianConfig without_normalization(rl::PpoLagrangianConfig c) {
    c.normalize_observations = false;
    return c;
  }

  // entropy_and_kl() without its memory: one pass of the policy over the batch.
  std::pair<double, double> evaluate_entropy_and_kl(const RolloutBuffer& buffer) {
    ppo_.policy().log_prob(buffer.observations(), buffer.actions(), log_prob_);
    log_prob_ -= old_log_prob_;  // log ratios
    if (!log_prob_.allFinite()) {
      return {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()};
    }
    (void)entropy::importance_weights(log_prob_, buffer.trajectories(), weights_);
    return {estimator_.entropy(weights_), estimator_.kl(weights_)};
  }

  TaseConfig config_;
  bool normalize_ = true;
  Ppo ppo_;
  Estimator estimator_;
  Matrix particles_;
  Vector old_log_prob_, log_prob_, weights_, dh_dlogw_, coefficients_, extra_;
  typename Ppo::VectorS saved_parameters_;
  bool stopped_ = false;
  Index rows_ = 0;
  // entropy_and_kl()'s last result and what it was computed for (no result this epoch: null buffer).
  std::pair<double, double> estimate_{};
  const RolloutBuffer* estimate_buffer_ = nullptr;
  typename Ppo::VectorS estimate_parameters_;
  nn::InputNormalization<Scalar> estimate_normalization_;
};

}  // namespace dial::algorithms
