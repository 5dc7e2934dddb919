// PPO-Lagrangian on Eigen: reward and cost critics, GAE, clipped reward surrogate, unclipped cost term, damped kappa.
// Reference: DESIGN 4.4; Ray et al. (2019) "Benchmarking safe exploration" (PPO-Lagrangian); Schulman et al. (2017) PPO; paper Appendix B.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/parallel.hpp"
#include "dial/core/random.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"
#include "dial/nn/adam.hpp"
#include "dial/nn/gaussian_policy.hpp"
#include "dial/nn/value_function.hpp"
#include "dial/rl/gae.hpp"
#include "dial/rl/lagrange.hpp"

namespace dial::rl {

/// Hyper-parameters of PPO-Lagrangian. gamma and the safety weight follow the paper (gamma 0.99, kappa_0 = 1,
/// kappa_d = 10, eta_kappa = 1e-3); clip 0.2 and GAE lambda 0.95 follow DESIGN 4.4; epochs, minibatch, learning
/// rates and the gradient-norm clip are the PPO defaults of Stable-Baselines3 / CleanRL (docs/learning.md).
struct PpoLagrangianConfig {
  double gamma = 0.99;
  double gae_lambda = 0.95;
  double clip = 0.2;
  Index epochs = 10;
  Index minibatch_size = 64;
  nn::AdamConfig policy_optimizer{3e-4};
  nn::AdamConfig value_optimizer{1e-3};
  double max_grad_norm = 0.5;  ///< per network; <= 0 disables clipping
  double entropy_coef = 0.0;   ///< beta of the action-entropy bonus (SafeTL)
  /// Early stop (OmniSafe's kl_early_stop, default on there too): the epochs of one update stop once the mean
  /// approximate KL of an epoch exceeds target_kl (0 = off). Without it the unclipped cost term can drive
  /// the ratio without bound (measured: docs/learning.md).
  double target_kl = 0.02;
  /// Also check each minibatch's mean approximate KL before its step and stop the update there once it
  /// exceeds target_kl (Stable-Baselines3's check); false: only the epoch mean is checked, after the epoch.
  bool kl_stop_per_minibatch = false;
  /// true: the cost term enters PPO's clip with the reward, as one advantage (A_r - kappa~ A_c) / (1 + kappa~)
  /// (OmniSafe's PPO-Lag); false (default, DESIGN 4.4 and the paper's PPO-Lagrangian of Ray et al. 2019): only
  /// the reward surrogate is clipped. See ppo_lagrangian_surrogate.
  bool clip_cost_term = false;
  bool normalize_reward_advantages = true;  ///< (A - mean) / (std + 1e-8) over the whole batch
  /// false: a reward-free task (SafeIL's TASE, whose only objective enters through `extra`). The reward
  /// advantages and returns are then exactly zero (no GAE, no normalisation, so the policy is not driven by
  /// normalised critic noise), the reward critic is neither evaluated nor trained (reward_value_loss = 0), and
  /// the reward signal is only validated (size, finite).
  bool use_reward_advantages = true;
  bool center_cost_advantages = true;       ///< A_c - mean (not scaled: the cost's size matters to kappa)
  /// true: the cost advantages are standardised like the reward's, (A_c - mean) / (std + 1e-8) over the whole
  /// batch (OmniSafe's standardized_cost_adv), so kappa~ alone sets the cost term's weight against the reward
  /// term; false (default, DESIGN 4.4): only center_cost_advantages applies. The safety weight's input, the
  /// batch's normalised discounted cost, is the same either way.
  bool normalize_cost_advantages = false;
  bool use_cost_critic = true;              ///< false: cost advantages are Monte-Carlo cost-to-go (no critic)
  bool update_safety_weight = true;         ///< false: kappa~ stays at its current value (fixed penalty)
  /// When the safety weight is updated (with update_safety_weight): false (default), once per batch, before
  /// the PPO epochs; true, before every minibatch step of the epochs, as Algorithm 2 of the paper updates kappa
  /// in its gradient-step loop. Each of those updates takes the batch's statistic (the expected cost does not
  /// change within the update), so kappa moves by eta_kappa (J - epsilon) per minibatch step instead of per
  /// batch, and the step after it uses the new kappa~. A minibatch that the KL stop skips updates nothing.
  bool safety_update_per_step = false;
  /// Running mean / std normalisation of the observations fed to the three networks (updated once per update()
  /// from the batch, before anything else; clipped to +-10 after normalisation is NOT applied).
  bool normalize_observations = true;
  /// Multiplies the reward signal before the reward critic and GAE (the advantages are normalised anyway).
  double reward_scale = 1.0;
  /// The cost budget on the normalised discounted cost (epsilon = cost_budget_epsilon(d, gamma, T)) and T.
  double cost_budget = 0.0;
  Index horizon = 1000;
  SafetyWeightConfig safety{};
  Index prediction_batch = 256;  ///< rows per chunk when evaluating the whole batch (values, old log pi)

  void validate() const {
    require_in_left_open("PPO gamma", gamma, 0.0, 1.0);
    require_in_closed("PPO gae_lambda", gae_lambda, 0.0, 1.0);
    require(clip > 0.0 && clip < 1.0, "PPO clip must lie in (0, 1), got ", clip);
    require(epochs > 0, "PPO epochs must be positive, got ", epochs);
    require(minibatch_size > 0, "PPO minibatch_size must be positive, got ", minibatch_size);
    policy_optimizer.validate();
    value_optimizer.validate();
    require_finite("PPO max_grad_norm", max_grad_norm);
    require_non_negative("PPO entropy_coef", entropy_coef);
    require_non_negative("PPO target_kl", target_kl);
    require_positive("PPO reward_scale", reward_scale);
    require_non_negative("PPO cost_budget", cost_budget);
    require(horizon > 0, "PPO horizon must be positive, got ", horizon);
    require(prediction_batch > 0, "PPO prediction_batch must be positive, got ", prediction_batch);
    safety.validate();
  }
};

/// What one update() did (means over the minibatches of the epochs that ran).
struct PpoUpdateStats {
  /// mean of the surrogate (A_r-part clipped - kappa~ ratio A_c) / (1 + kappa~), or with clip_cost_term the
  /// clipped surrogate of the one advantage (ppo_lagrangian_surrogate)
  double policy_objective = 0.0;
  double reward_value_loss = 0.0;
  double cost_value_loss = 0.0;
  /// mean of (ratio - 1) - log ratio (Schulman's k3 estimator) over the last epoch; with kl_stop_per_minibatch,
  /// that of the minibatch that stopped the update
  double approx_kl = 0.0;
  double clip_fraction = 0.0;  ///< share of rows whose reward term (with clip_cost_term: whose advantage) was clipped
  double entropy = 0.0;
  double expected_cost = 0.0;  ///< normalised discounted cost of the batch (fed to the safety weight)
  double kappa = 0.0;
  double damped_kappa = 0.0;
  Index epochs_run = 0;
  Index minibatches = 0;
  double seconds = 0.0;
};

/// d/d(log pi_i) of the per-row PPO-Lagrangian surrogate (DESIGN 4.4), with ratio_i = exp(log pi_i - log pi_old_i):
///   L_i = [ min(ratio_i A_r,i, clip(ratio_i, 1 - eps, 1 + eps) A_r,i) - kappa~ ratio_i A_c,i ] / (1 + kappa~).
/// The reward part's derivative is ratio_i A_r,i where the min picks the unclipped term and 0 where it picks the
/// clipped constant; the cost part is never clipped (Ray et al. 2019, the paper's PPO-Lagrangian).
/// With `clip_cost_term` the cost term is clipped too, as one advantage (OmniSafe's PPO-Lag):
///   L_i = min(ratio_i A_i, clip(ratio_i, 1 - eps, 1 + eps) A_i),  A_i = (A_r,i - kappa~ A_c,i) / (1 + kappa~),
/// with derivative ratio_i A_i or 0 in the same way. Writes the derivative into `coef`, returns sum_i L_i and
/// adds the number of clipped rows to `clipped`. DimensionError unless the four vectors have one size;
/// InvalidArgument unless 0 < clip < 1 and damped_kappa is finite and >= 0.
template <class Scalar>
double ppo_lagrangian_surrogate(const Eigen::Ref<const VectorOf<Scalar>>& ratio,
                                const Eigen::Ref<const VectorOf<Scalar>>& reward_advantage,
                                const Eigen::Ref<const VectorOf<Scalar>>& cost_advantage, double damped_kappa,
                                double clip, Eigen::Ref<VectorOf<Scalar>> coef, Index& clipped,
                                bool clip_cost_term = false) {
  require_dimension("ppo_lagrangian_surrogate reward_advantage", reward_advantage.size(), ratio.size());
  require_dimension("ppo_lagrangian_surrogate cost_advantage", cost_advantage.size(), ratio.size());
  require_dimension("ppo_lagrangian_surrogate coef", coef.size(), ratio.size());
  require(clip > 0.0 && clip < 1.0, "ppo_lagrangian_surrogate clip must lie in (0, 1), got ", clip);
  require_non_negative("ppo_lagrangian_surrogate damped_kappa", damped_kappa);
  const double scale = 1.0 / (1.0 + damped_kappa);
  double total = 0.0;
  if (clip_cost_term) {
    for (Index i = 0; i < ratio.size(); ++i) {
      const double r = static_cast<double>(ratio(i));
      const double a = (static_cast<double>(reward_advantage(i)) -
                        damped_kappa * static_cast<double>(cost_advantage(i))) * scale;
      const double unclipped = r * a;
      const double clipped_term = std::clamp(r, 1.0 - clip, 1.0 + clip) * a;
      const bool use_clipped = clipped_term < unclipped;
      if (use_clipped) ++clipped;
      total += use_clipped ? clipped_term : unclipped;
      coef(i) = static_cast<Scalar>(use_clipped ? 0.0 : unclipped);
    }
    return total;
  }
  for (Index i = 0; i < ratio.size(); ++i) {
    const double r = static_cast<double>(ratio(i));
    const double ar = static_cast<double>(reward_advantage(i));
    const double ac = static_cast<double>(cost_advantage(i));
    const double unclipped = r * ar;
    const double clipped_term = std::clamp(r, 1.0 - clip, 1.0 + clip) * ar;
    const bool use_clipped = clipped_term < unclipped;
    if (use_clipped) ++clipped;
    total += ((use_clipped ? clipped_term : unclipped) - damped_kappa * r * ac) * scale;
    coef(i) = static_cast<Scalar>(((use_clipped ? 0.0 : unclipped) - damped_kappa * r * ac) * scale);
  }
  return total;
}

namespace detail {
/// In place: (a - mean) / (sd + 1e-8), sd the sample standard deviation (over n - 1); `a` holds at least 2 entries.
/// The advantages' normalisation of PpoLagrangian::prepare(); allocates nothing.
inline void standardize(Vector& a) {
  const double mean = a.mean();
  const double sd = std::sqrt((a.array() - mean).square().sum() / static_cast<double>(a.size() - 1));
  a.array() = (a.array() - mean) / (sd + 1e-8);
}
}  // namespace detail

/// Running mean and variance of observation rows (Chan et al.'s parallel update), for input normalisation.
class ObservationNormalizer {
 public:
  ObservationNormalizer() = default;
  explicit ObservationNormalizer(Index dim) : mean_(Vector::Zero(checked_dim(dim))), m2_(Vector::Zero(dim)) {}

  /// Adds the rows to the statistics. InvalidArgument naming the entry when a row is not finite, NumericalError
  /// when the statistics would overflow (|x| ~ 1e154 and beyond); the state is unchanged on failure.
  template <class Derived>
  void update(const Eigen::MatrixBase<Derived>& rows) {
    require_dimension("ObservationNormalizer rows", rows.cols(), mean_.size());
    const double nb = static_cast<double>(rows.rows());
    if (nb == 0) return;
    require_all_finite("ObservationNormalizer rows", rows);
    // First pass: the same arithmetic as below, checked before anything is written.
    for (Index j = 0; j < mean_.size(); ++j) {
      const double batch_mean = rows.col(j).mean();
      const double batch_m2 = (rows.col(j).array() - batch_mean).square().sum();
      const double delta = batch_mean - mean_(j);
      const double total = count_ + nb;
      const double mean = mean_(j) + delta * nb / total;
      const double m2 = m2_(j) + (batch_m2 + delta * delta * count_ * nb / total);
      require<NumericalError>(std::isfinite(mean) && std::isfinite(m2) && std::isfinite(m2 / total),
                              "ObservationNormalizer statistics of column ", j, " overflow (mean ", mean, ", m2 ", m2,
                              "): the observations are too large");
    }
    for (Index j = 0; j < mean_.size(); ++j) {
      const double batch_mean = rows.col(j).mean();
      const double batch_m2 = (rows.col(j).array() - batch_mean).square().sum();
      const double delta = batch_mean - mean_(j);
      const double total = count_ + nb;
      mean_(j) += delta * nb / total;
      m2_(j) += batch_m2 + delta * delta * count_ * nb / total;
    }
    count_ += nb;
  }
  [[nodiscard]] const Vector& mean() const noexcept { return mean_; }
  /// sqrt(variance + 1e-8): never zero.
  [[nodiscard]] Vector stddev() const {
    Vector out(mean_.size());
    stddev_to(out);
    return out;
  }
  /// stddev() written into `out` (size = dimension), without allocating. DimensionError on another size.
  void stddev_to(Eigen::Ref<Vector> out) const {
    require_dimension("ObservationNormalizer stddev output", out.size(), mean_.size());
    if (count_ == 0) {
      out.setOnes();
    } else {
      out = (m2_ / count_).array().unaryExpr([](double v) { return std::sqrt(v + 1e-8); }).matrix();
    }
  }
  [[nodiscard]] double count() const noexcept { return count_; }
  /// Sum of squared deviations from the mean per entry (variance = m2 / count): with mean() and count(), the
  /// whole state, which restore() takes back exactly.
  [[nodiscard]] const Vector& m2() const noexcept { return m2_; }

  /// The normalizer whose state is exactly (mean, m2, count), as read from mean(), m2() and count() (a saved
  /// learner's statistics). Throws InvalidArgument naming the value when the sizes differ or are zero, an entry
  /// is not finite, an m2 entry is negative, or count is negative, not finite or not a whole number; count 0
  /// requires mean and m2 to be 0 (the state of a never-updated normalizer).
  [[nodiscard]] static ObservationNormalizer restore(const Vector& mean, const Vector& m2, double count) {
    require(mean.size() > 0, "ObservationNormalizer::restore needs at least one entry, got 0");
    require_dimension("ObservationNormalizer::restore m2", m2.size(), mean.size());
    require(std::isfinite(count) && count >= 0.0 && count == std::floor(count),
            "ObservationNormalizer::restore count must be a non-negative whole number, got ", count);
    for (Index j = 0; j < mean.size(); ++j) {
      require(std::isfinite(mean(j)), "ObservationNormalizer::restore mean(", j, ") is ", mean(j));
      require(std::isfinite(m2(j)) && m2(j) >= 0.0, "ObservationNormalizer::restore m2(", j, ") must be finite and ",
              ">= 0, got ", m2(j));
      require(count > 0.0 || (mean(j) == 0.0 && m2(j) == 0.0), "ObservationNormalizer::restore with count 0 needs ",
              "mean and m2 at 0, got mean(", j, ") = ", mean(j), ", m2(", j, ") = ", m2(j));
    }
    ObservationNormalizer n;
    n.mean_ = mean;
    n.m2_ = m2;
    n.count_ = count;
    return n;
  }

 private:
  static Index checked_dim(Index dim) {
    require(dim >= 0, "ObservationNormalizer dimension must be non-negative, got ", dim);
    return dim;
  }

  Vector mean_, m2_;
  double count_ = 0.0;
};

/// PPO-Lagrangian learner: a Gaussian policy, a reward critic and a cost critic, each with its own Adam, and the
/// safety weight. The cost and reward signals are inputs of update() (one entry per buffer row), so the same
/// learner trains on the environment's true cost (experts, the acceptance runs) or on a learned cost
/// 1 - Gamma (SafeIL / SafeTL), with the task reward or, for a reward-free task, use_reward_advantages = false.
///
/// update() runs, in order: observation statistics; values and bootstrap values; GAE for both signals; old
/// log-probabilities (these four are prepare()); the safety weight (from normalized_discounted_cost of the cost
/// signal); then `epochs` passes over shuffled minibatches, each an Adam step of the policy on the
/// PPO-Lagrangian surrogate (+ entropy bonus + an optional extra per-row coefficient on log pi) and an Adam step
/// of each critic on 0.5 (V - R)^2.
/// The pieces are public (prepare(), the advantage vectors, run_epochs()) so a driver can compose them, e.g.
/// update kappa several times per batch or add the TASE gradient through `extra_log_prob_coef`.
/// Allocation: the epochs (minibatch gathering, forward, backward, clipping, Adam) never allocate. prepare()
/// resizes its per-row and per-trajectory vectors when the batch's row count changes and grows the minibatch
/// buffers when a batch needs larger ones than before; a batch of the same row count as the last one, whatever
/// its trajectory count (it varies where episodes end early), makes update() allocate nothing.
/// Threads: with dial::set_threads(n > 1), the policy's and the critics' steps of each minibatch run as the tasks
/// of one dial::parallel_for, with the same bits as on one thread. A task that throws does not stop the others;
/// the first exception is rethrown after the minibatch (on one thread: the first in policy, critics order).
template <class Scalar = float>
class PpoLagrangian {
 public:
  using MatrixS = MatrixOf<Scalar>;
  using VectorS = VectorOf<Scalar>;
  using PolicyType = nn::GaussianPolicy<Scalar>;
  using CriticType = nn::ValueFunction<Scalar>;

  PpoLagrangian(Index observation_dim, const Vector& action_low, const Vector& action_high,
                const PpoLagrangianConfig& config, std::uint64_t seed, const nn::GaussianPolicyConfig& policy_config = {},
                const nn::ValueFunctionConfig& value_config = {})
      : config_(config), gen_(seed) {
    config.validate();
    Generator init = gen_.split(0);
    policy_ = PolicyType(observation_dim, action_low, action_high, init, policy_config);
    reward_critic_ = CriticType(observation_dim, init, value_config);
    cost_critic_ = CriticType(observation_dim, init, value_config);
    shuffle_gen_ = gen_.split(1);
    policy_adam_.configure(policy_.parameter_count(), config.policy_optimizer);
    reward_adam_.configure(reward_critic_.parameter_count(), config.value_optimizer);
    cost_adam_.configure(cost_critic_.parameter_count(), config.value_optimizer);
    safety_.configure(config.safety, config.cost_budget);
    normalizer_ = ObservationNormalizer(observation_dim);
    // A minibatch never holds more rows than the batch: the minibatch buffers are sized for
    // min(minibatch_size, kPreallocatedMinibatchRows) rows here and grow in prepare() to min(minibatch_size, rows)
    // when a batch needs more, never to the configured size itself (2^40 rows raised std::bad_alloc before).
    configure_minibatch_buffers(std::min(config.minibatch_size, kPreallocatedMinibatchRows));
    // Likewise the prediction chunks: sized for min(prediction_batch, kPreallocatedMinibatchRows) rows, grown in
    // prepare() to min(prediction_batch, rows).
    configure_prediction_buffers(std::min(config.prediction_batch, kPreallocatedMinibatchRows));
    policy_grad_ = VectorS::Zero(policy_.parameter_count());
    reward_grad_ = VectorS::Zero(reward_critic_.parameter_count());
    cost_grad_ = VectorS::Zero(cost_critic_.parameter_count());
  }

  /// Rows the minibatch buffers are sized for at construction (at most minibatch_size); prepare() grows them
  /// to min(minibatch_size, batch rows) when a batch needs more.
  static constexpr Index kPreallocatedMinibatchRows = 4096;

  [[nodiscard]] PolicyType& policy() noexcept { return policy_; }
  [[nodiscard]] const PolicyType& policy() const noexcept { return policy_; }
  [[nodiscard]] CriticType& reward_critic() noexcept { return reward_critic_; }
  [[nodiscard]] CriticType& cost_critic() noexcept { return cost_critic_; }
  [[nodiscard]] SafetyWeight& safety_weight() noexcept { return safety_; }
  [[nodiscard]] const SafetyWeight& safety_weight() const noexcept { return safety_; }
  [[nodiscard]] const PpoLagrangianConfig& config() const noexcept { return config_; }
  [[nodiscard]] ObservationNormalizer& observation_normalizer() noexcept { return normalizer_; }

  // Per-row results of the last prepare() (buffer order).
  [[nodiscard]] const Vector& reward_advantages() const noexcept { return adv_r_; }
  [[nodiscard]] const Vector& cost_advantages() const noexcept { return adv_c_; }
  [[nodiscard]] const Vector& reward_returns() const noexcept { return ret_r_; }
  [[nodiscard]] const Vector& cost_returns() const noexcept { return ret_c_; }
  [[nodiscard]] const Vector& old_log_probs() const noexcept { return old_logp_; }

  /// The whole update of one batch (see the class comment). `extra_log_prob_coef` (size = rows, optional)
  /// adds sum_i extra_i log pi(a_i|s_i) / n to each minibatch objective of n rows.
  PpoUpdateStats update(const RolloutBuffer& buffer, const Eigen::Ref<const Vector>& rewards,
                        const Eigen::Ref<const Vector>& costs, const Vector* extra_log_prob_coef = nullptr) {
    const auto start = std::chrono::steady_clock::now();
    PpoUpdateStats stats;
    stats.expected_cost = prepare(buffer, rewards, costs);
    update_safety_and_run_epochs(buffer, stats.expected_cost, extra_log_prob_coef, stats);
    stats.entropy = policy_.entropy();
    stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return stats;
  }

  /// The checks of prepare() alone: raises dial::Error unless the batch is non-empty, of the policy's
  /// dimensions and made of closed trajectories, its observations, next observations and actions are finite
  /// and within the range of Scalar, and the two signals have one finite entry per row (the reward also once
  /// multiplied by reward_scale). prepare() runs them before it changes anything, so a batch that fails them
  /// leaves the learner as it was.
  void check_batch(const RolloutBuffer& buffer, const Eigen::Ref<const Vector>& rewards,
                   const Eigen::Ref<const Vector>& costs) const {
    const Index n = buffer.size();
    require(n > 0, "PPO-Lagrangian update needs a non-empty buffer");
    require_dimension("PPO reward signal", rewards.size(), n);
    require_dimension("PPO cost signal", costs.size(), n);
    require_all_finite("PPO reward signal", rewards);
    require_all_finite("PPO cost signal", costs);
    require_dimension("buffer observation dimension", buffer.observation_dim(), policy_.observation_dim());
    require_dimension("buffer action dimension", buffer.action_dim(), policy_.action_dim());
    require(buffer.trajectory_count() > 0 &&
                buffer.trajectories().back().begin + buffer.trajectories().back().length == n,
            "PPO-Lagrangian needs every buffer row inside a closed trajectory (call cut_trajectory())");
    check_rows("buffer observations", buffer.observations(), n);
    check_rows("buffer next observations", buffer.next_observations(), n);
    check_rows("buffer actions", buffer.actions(), n);
    if (config_.use_reward_advantages) {
      for (Index i = 0; i < n; ++i) {
        require(std::isfinite(rewards(i) * config_.reward_scale), "PPO reward signal entry ", i, " (", rewards(i),
                ") times reward_scale ", config_.reward_scale, " overflows");
      }
    }
  }

  /// Adds `observations` to the observation statistics and sets the input normalisation of the policy and both
  /// critics from them (what prepare() does first when normalize_observations is on; TASE calls it once per
  /// epoch). Allocates nothing once the learner has seen a batch. Errors as ObservationNormalizer::update.
  template <class Derived>
  void update_observation_statistics(const Eigen::MatrixBase<Derived>& observations) {
    normalizer_.update(observations);
    if (observation_sd_.size() != normalizer_.mean().size()) observation_sd_.resize(normalizer_.mean().size());
    normalizer_.stddev_to(observation_sd_);
    const Vector& mean = normalizer_.mean();
    policy_.input_normalization().set(mean, observation_sd_);
    reward_critic_.input_normalization().set(mean, observation_sd_);
    cost_critic_.input_normalization().set(mean, observation_sd_);
  }

  /// Observation statistics, values, GAE for both signals and old log-probabilities. Returns the batch's
  /// normalised discounted cost (the input of the safety weight).
  double prepare(const RolloutBuffer& buffer, const Eigen::Ref<const Vector>& rewards,
                 const Eigen::Ref<const Vector>& costs) {
    check_batch(buffer, rewards, costs);
    const Index n = buffer.size();
    const Index k = buffer.trajectory_count();
    resize(n);

    if (config_.normalize_observations) update_observation_statistics(buffer.observations());

    if (config_.use_reward_advantages) {
      scaled_rewards_ = rewards * config_.reward_scale;
      predict_values(reward_critic_, buffer, values_r_, bootstrap_r_.head(k));
      compute_gae(buffer, scaled_rewards_, values_r_, bootstrap_r_.head(k), config_.gamma, config_.gae_lambda,
                  adv_r_, ret_r_);
    } else {
      adv_r_.setZero();
      ret_r_.setZero();
    }
    if (config_.use_cost_critic) {
      predict_values(cost_critic_, buffer, values_c_, bootstrap_c_.head(k));
      compute_gae(buffer, costs, values_c_, bootstrap_c_.head(k), config_.gamma, config_.gae_lambda, adv_c_,
                  ret_c_);
    } else {
      // Monte-Carlo discounted cost-to-go (no bootstrap), used directly as the cost advantage.
      values_c_.setZero();
      bootstrap_c_.head(k).setZero();
      compute_gae(buffer, costs, values_c_, bootstrap_c_.head(k), config_.gamma, 1.0, adv_c_, ret_c_);
    }
    if (config_.use_reward_advantages && config_.normalize_reward_advantages && n > 1) detail::standardize(adv_r_);
    if (config_.normalize_cost_advantages && n > 1) {
      detail::standardize(adv_c_);
    } else if (config_.center_cost_advantages) {
      adv_c_.array() -= adv_c_.mean();
    }

    // log pi_old over the batch, in chunks.
    for (Index begin = 0; begin < n; begin += config_.prediction_batch) {
      const Index rows = std::min(config_.prediction_batch, n - begin);
      policy_.evaluate(buffer.observations().middleRows(begin, rows), buffer.actions().middleRows(begin, rows),
                       predict_policy_ws_, predict_logp_.head(rows));
      old_logp_.segment(begin, rows) = predict_logp_.head(rows).template cast<double>();
      for (Index i = begin; i < begin + rows; ++i) {
        require<NumericalError>(std::isfinite(old_logp_(i)), "PPO old log-probability of buffer row ", i, " is ",
                                old_logp_(i), " (its action is too far from the policy's mean)");
      }
    }
    return normalized_discounted_cost(buffer, costs, config_.gamma, config_.horizon);
  }

  /// The safety-weight update(s) from the batch's statistic `expected_cost` and the PPO epochs, as configured
  /// (update_safety_weight, safety_update_per_step): what update() does after prepare(), for drivers that
  /// compute the statistic in their own units. Records kappa and kappa~ after the epochs in `stats`.
  void update_safety_and_run_epochs(const RolloutBuffer& buffer, double expected_cost,
                                    const Vector* extra_log_prob_coef, PpoUpdateStats& stats) {
    const bool per_step = config_.update_safety_weight && config_.safety_update_per_step;
    if (config_.update_safety_weight && !per_step) safety_.update(expected_cost);
    run_epochs(buffer, safety_.damped(), extra_log_prob_coef, stats, per_step ? &expected_cost : nullptr);
    stats.kappa = safety_.kappa();
    stats.damped_kappa = safety_.damped();
  }

  /// The PPO epochs over the batch prepared by prepare(), with the damped safety weight `damped_kappa`; with
  /// `step_expected_cost`, the safety weight is instead updated from that statistic before each minibatch step
  /// and the step uses its new kappa~ (safety_update_per_step). InvalidArgument on an empty buffer.
  void run_epochs(const RolloutBuffer& buffer, double damped_kappa, const Vector* extra_log_prob_coef,
                  PpoUpdateStats& stats, const double* step_expected_cost = nullptr) {
    const Index n = buffer.size();
    require(n > 0, "PPO run_epochs needs a non-empty buffer");
    require_dimension("PPO batch (call prepare first)", adv_r_.size(), n);
    if (extra_log_prob_coef != nullptr) {
      require_dimension("PPO extra log-prob coefficients", extra_log_prob_coef->size(), n);
      require_all_finite("PPO extra log-prob coefficients", *extra_log_prob_coef);
    }
    require_non_negative("damped kappa", damped_kappa);
    // A minibatch larger than the batch is the whole batch (rows = min(mb, n - begin) is the same either way).
    const Index mb = std::min(config_.minibatch_size, n);
    require(minibatch_capacity_ >= mb, "PPO run_epochs: minibatch buffers hold ", minibatch_capacity_, " rows, ",
            mb, " needed (call prepare first)");
    const auto obs = buffer.observations();
    const auto act = buffer.actions();
    double objective_sum = 0.0, value_r_sum = 0.0, value_c_sum = 0.0;
    Index clipped = 0, rows_seen = 0, minibatches = 0;
    bool stopped = false;
    std::array<StepTask, 3> tasks{StepTask::policy, StepTask::policy, StepTask::policy};
    Index task_count = 1;
    if (config_.use_reward_advantages) tasks[static_cast<std::size_t>(task_count++)] = StepTask::reward_critic;
    if (config_.use_cost_critic) tasks[static_cast<std::size_t>(task_count++)] = StepTask::cost_critic;
    for (Index epoch = 0; epoch < config_.epochs; ++epoch) {
      shuffle(n);
      double kl_sum = 0.0;
      for (Index begin = 0; begin < n; begin += mb) {
        const Index rows = std::min(mb, n - begin);
        for (Index r = 0; r < rows; ++r) {
          const Index t = permutation_[static_cast<std::size_t>(begin + r)];
          mb_obs_.row(r) = obs.row(t).template cast<Scalar>();
          mb_act_.row(r) = act.row(t).template cast<Scalar>();
          mb_adv_r_(r) = static_cast<Scalar>(adv_r_(t));
          mb_adv_c_(r) = static_cast<Scalar>(adv_c_(t));
          mb_old_logp_(r) = static_cast<Scalar>(old_logp_(t));
          mb_ret_r_(r) = static_cast<Scalar>(ret_r_(t));
          mb_ret_c_(r) = static_cast<Scalar>(ret_c_(t));
          mb_extra_(r) = extra_log_prob_coef ? static_cast<Scalar>((*extra_log_prob_coef)(t)) : Scalar(0);
        }
        const auto o = mb_obs_.topRows(rows);
        // log pi and the ratio of the minibatch; its approximate KL (Schulman's k3).
        double mb_kl = 0.0;
        auto evaluate_policy = [&] {
          policy_.evaluate(o, mb_act_.topRows(rows), policy_ws_, mb_logp_.head(rows));
          mb_ratio_.head(rows) = (mb_logp_.head(rows) - mb_old_logp_.head(rows)).array().exp().matrix();
          for (Index r = 0; r < rows; ++r) {
            const double ratio = static_cast<double>(mb_ratio_(r));
            const double k3 = (ratio - 1.0) - std::log(ratio);
            kl_sum += k3;
            mb_kl += k3;
          }
        };
        const bool check_minibatch_kl = config_.kl_stop_per_minibatch && config_.target_kl > 0.0;
        if (check_minibatch_kl) {
          evaluate_policy();
          if (mb_kl / static_cast<double>(rows) > config_.target_kl) {
            stats.approx_kl = mb_kl / static_cast<double>(rows);  // this minibatch takes no step (nor do the critics)
            stopped = true;
            break;
          }
        }
        // The networks' steps are independent: each reads the minibatch and writes only its own parameters,
        // gradient, Adam state, workspace and sums. With dial::set_threads(n > 1) they are the tasks of one
        // parallel_for; each task is the same operations on whichever thread runs it, so the result is the
        // same bit for bit as on one thread (where the tasks run in order, on the caller).
        if (step_expected_cost != nullptr) damped_kappa = safety_.update(*step_expected_cost);
        double mb_objective = 0.0, mb_value_r = 0.0, mb_value_c = 0.0;
        Index mb_clipped = 0;
        auto network_step = [&](Index task) {
          switch (tasks[static_cast<std::size_t>(task)]) {
            case StepTask::policy: {  // ascend the surrogate, i.e. descend its negative
              if (!check_minibatch_kl) evaluate_policy();
              mb_objective = ppo_lagrangian_surrogate<Scalar>(
                  mb_ratio_.head(rows), mb_adv_r_.head(rows), mb_adv_c_.head(rows), damped_kappa, config_.clip,
                  mb_coef_.head(rows), mb_clipped, config_.clip_cost_term);
              const Scalar inv_rows = Scalar(1) / static_cast<Scalar>(rows);
              mb_coef_.head(rows) = -(mb_coef_.head(rows) + mb_extra_.head(rows)) * inv_rows;
              policy_grad_.setZero();
              policy_.backward(policy_ws_, mb_coef_.head(rows), static_cast<Scalar>(-config_.entropy_coef),
                               policy_grad_);
              nn::clip_gradient_norm(policy_grad_, config_.max_grad_norm);
              policy_adam_.step(policy_.parameters(), policy_grad_);
              break;
            }
            case StepTask::reward_critic:  // 0.5 * mean (V - R)^2
              mb_value_r = fit_critic(reward_critic_, reward_ws_, reward_adam_, reward_grad_, mb_dvalue_r_, o,
                                      mb_ret_r_.head(rows));
              break;
            case StepTask::cost_critic:
              mb_value_c = fit_critic(cost_critic_, cost_ws_, cost_adam_, cost_grad_, mb_dvalue_c_, o,
                                      mb_ret_c_.head(rows));
              break;
          }
        };
        dial::parallel_for(task_count, network_step);
        objective_sum += mb_objective;
        value_r_sum += mb_value_r;
        value_c_sum += mb_value_c;
        clipped += mb_clipped;
        rows_seen += rows;
        ++minibatches;
      }
      ++stats.epochs_run;
      if (stopped) break;
      stats.approx_kl = kl_sum / static_cast<double>(n);
      if (config_.target_kl > 0.0 && stats.approx_kl > config_.target_kl) break;
    }
    stats.minibatches = minibatches;
    const double seen = static_cast<double>(std::max<Index>(rows_seen, 1));
    const double steps = static_cast<double>(std::max<Index>(minibatches, 1));
    stats.policy_objective = objective_sum / seen;
    stats.reward_value_loss = value_r_sum / steps;
    stats.cost_value_loss = value_c_sum / steps;
    stats.clip_fraction = static_cast<double>(clipped) / seen;
  }

 private:
  /// InvalidArgument naming the first entry of rows [0, n) that is not finite or does not fit Scalar.
  template <class M>
  static void check_rows(const char* name, const M& m, Index n) {
    constexpr double scalar_max = static_cast<double>(std::numeric_limits<Scalar>::max());
    for (Index i = 0; i < n; ++i) {
      for (Index j = 0; j < m.cols(); ++j) {
        const double x = m(i, j);
        require(std::isfinite(x) && std::abs(x) <= scalar_max, "PPO-Lagrangian ", name, " row ", i, " column ", j,
                " is ", x, std::isfinite(x) ? " (outside the range of the learner's scalar type)" : "");
      }
    }
  }

  /// The independent steps of one minibatch (run_epochs).
  enum class StepTask { policy, reward_critic, cost_critic };

  // Sizes the per-row vectors for a batch of n rows. The per-trajectory ones (bootstrap values and their
  // observations) hold n entries, the most trajectories n rows can have, and are used through head(count): a
  // batch of the same size allocates nothing, however many trajectories it has.
  void resize(Index n) {
    for (Vector* v : {&adv_r_, &adv_c_, &ret_r_, &ret_c_, &values_r_, &values_c_, &old_logp_, &scaled_rewards_,
                      &bootstrap_r_, &bootstrap_c_}) {
      if (v->size() != n) v->resize(n);
    }
    const Index chunk = std::min(config_.prediction_batch, n);
    if (prediction_capacity_ < chunk) configure_prediction_buffers(chunk);
    if (bootstrap_obs_.rows() != n || bootstrap_obs_.cols() != buffer_obs_dim()) {
      bootstrap_obs_.resize(n, buffer_obs_dim());
    }
    if (static_cast<Index>(permutation_.size()) != n) permutation_.resize(static_cast<std::size_t>(n));
    const Index mb = std::min(config_.minibatch_size, n);
    if (minibatch_capacity_ < mb) configure_minibatch_buffers(mb);
  }

  /// Sizes the workspaces and gathering buffers of run_epochs for minibatches of `rows` rows (allocates).
  void configure_minibatch_buffers(Index rows) {
    policy_ws_ = policy_.make_workspace(rows);
    reward_ws_ = reward_critic_.make_workspace(rows);
    cost_ws_ = cost_critic_.make_workspace(rows);
    mb_obs_.resize(rows, policy_.observation_dim());
    mb_act_.resize(rows, policy_.action_dim());
    for (auto* v : {&mb_adv_r_, &mb_adv_c_, &mb_old_logp_, &mb_ret_r_, &mb_ret_c_, &mb_logp_, &mb_ratio_, &mb_coef_,
                    &mb_extra_, &mb_dvalue_r_, &mb_dvalue_c_}) {
      v->resize(rows);
    }
    minibatch_capacity_ = rows;
  }
  /// Sizes the workspaces and outputs of the whole-batch predictions for chunks of `rows` rows (allocates).
  void configure_prediction_buffers(Index rows) {
    predict_ws_ = reward_critic_.make_workspace(rows);
    predict_policy_ws_ = policy_.make_workspace(rows);
    predict_values_.resize(rows);
    predict_logp_.resize(rows);
    prediction_capacity_ = rows;
  }
  [[nodiscard]] Index buffer_obs_dim() const { return policy_.observation_dim(); }

  void predict_values(const CriticType& critic, const RolloutBuffer& buffer, Vector& values,
                      Eigen::Ref<Vector> bootstrap) {
    const Index n = buffer.size();
    for (Index begin = 0; begin < n; begin += config_.prediction_batch) {
      const Index rows = std::min(config_.prediction_batch, n - begin);
      critic.predict(buffer.observations().middleRows(begin, rows), predict_ws_, predict_values_.head(rows));
      values.segment(begin, rows) = predict_values_.head(rows).template cast<double>();
    }
    // V of each trajectory's last next-observation (used only where the last step did not terminate).
    const Index k = buffer.trajectory_count();
    for (Index i = 0; i < k; ++i) {
      const auto& v = buffer.trajectories()[static_cast<std::size_t>(i)];
      bootstrap_obs_.row(i) = buffer.next_observations().row(v.begin + v.length - 1).template cast<Scalar>();
    }
    for (Index begin = 0; begin < k; begin += config_.prediction_batch) {
      const Index rows = std::min(config_.prediction_batch, k - begin);
      critic.predict(bootstrap_obs_.middleRows(begin, rows), predict_ws_, predict_values_.head(rows));
      bootstrap.segment(begin, rows) = predict_values_.head(rows).template cast<double>();
    }
  }

  template <class Obs>
  double fit_critic(CriticType& critic, nn::MlpWorkspace<Scalar>& ws, nn::Adam<Scalar>& adam, VectorS& grad,
                    VectorS& dvalue, const Obs& observations, const Eigen::Ref<const VectorS>& targets) {
    const Index rows = observations.rows();
    critic.forward(observations, ws);
    dvalue.head(rows) = ws.output().col(0) - targets;
    const double loss = 0.5 * static_cast<double>(dvalue.head(rows).squaredNorm()) / static_cast<double>(rows);
    dvalue.head(rows) /= static_cast<Scalar>(rows);
    grad.setZero();
    critic.backward(ws, dvalue.head(rows), grad);
    nn::clip_gradient_norm(grad, config_.max_grad_norm);
    adam.step(critic.parameters(), grad);
    return loss;
  }

  void shuffle(Index n) {
    for (Index i = 0; i < n; ++i) permutation_[static_cast<std::size_t>(i)] = i;
    for (Index i = n - 1; i > 0; --i) {  // Fisher-Yates with dial's generator (reproducible everywhere)
      const auto j = static_cast<std::size_t>(shuffle_gen_.uniform_index(static_cast<std::uint64_t>(i + 1)));
      std::swap(permutation_[static_cast<std::size_t>(i)], permutation_[j]);
    }
  }

  PpoLagrangianConfig config_;
  Generator gen_, shuffle_gen_;
  PolicyType policy_;
  CriticType reward_critic_, cost_critic_;
  nn::Adam<Scalar> policy_adam_, reward_adam_, cost_adam_;
  SafetyWeight safety_;
  ObservationNormalizer normalizer_;
  typename PolicyType::Workspace policy_ws_, predict_policy_ws_;
  nn::MlpWorkspace<Scalar> reward_ws_, cost_ws_, predict_ws_;
  VectorS policy_grad_, reward_grad_, cost_grad_;
  MatrixS mb_obs_, mb_act_, bootstrap_obs_;
  VectorS mb_adv_r_, mb_adv_c_, mb_old_logp_, mb_ret_r_, mb_ret_c_, mb_logp_, mb_ratio_, mb_coef_, mb_extra_,
      mb_dvalue_r_, mb_dvalue_c_;
  VectorS predict_values_, predict_logp_;
  Vector adv_r_, adv_c_, ret_r_, ret_c_, values_r_, values_c_, bootstrap_r_, bootstrap_c_, old_logp_, scaled_rewards_;
  Vector observation_sd_;  // the normaliser's stddev, written by update_observation_statistics()
  std::vector<Index> permutation_;
  Index minibatch_capacity_ = 0;   ///< rows of the minibatch buffers (configure_minibatch_buffers)
  Index prediction_capacity_ = 0;  ///< rows of the prediction buffers (configure_prediction_buffers)
};

}  // namespace dial::rl
