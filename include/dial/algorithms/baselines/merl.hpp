// MERL baseline: maximum-entropy inverse RL (Ziebart et al. 2008) with a neural reward r_psi(s, a) learned from
// each task's demonstrations by the importance-sampled MaxEnt gradient (guided-cost-learning form, Finn et al.
// 2016), a PPO forward step on the learned reward, and transfer by adding the tasks' average inferred reward to
// the new task's reward. Reference: the paper's section "Baselines" (MERL); docs/baselines.md.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <new>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "dial/algorithms/common.hpp"
#include "dial/algorithms/presets.hpp"
#include "dial/concepts.hpp"
#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/tiling.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"
#include "dial/nn/activations.hpp"
#include "dial/nn/adam.hpp"
#include "dial/nn/mlp.hpp"
#include "dial/nn/serialization.hpp"
#include "dial/rl/ppo_lagrangian.hpp"
#include "dial/rl/rollout.hpp"

namespace dial::algorithms::baselines {

/// Hyper-parameters of the MERL reward network r_psi (same sizes and learning rate as DIAL's constraint).
struct RewardModelConfig {
  std::vector<Index> hidden{256, 256};  ///< ReLU hidden layers; the output is one linear unit
  nn::AdamConfig optimizer{1e-2};       ///< the paper's eta_C, shared with the constraint models
  double max_grad_norm = 10.0;          ///< gradient-norm clip before each Adam step (0 disables)
  /// Weight of the output regulariser l2 * (mean_E r^2 + mean_N r^2): MaxEnt IRL with a free neural reward
  /// has no bounded optimum where experts and policy visit different rows; this keeps r finite. Default: the
  /// paper's eta_P = 1e-2 (the weight of DIAL's own regulariser).
  double l2_weight = 1e-2;
  /// Early stop (as ICRL's): the reward updates of an epoch stop once either KL estimate of the normalised
  /// per-trajectory importance weights from uniform exceeds this bound.
  double weight_kl_bound = 10.0;
  Index max_batch = 4096;  ///< rows per network pass (larger batches are processed in chunks)
  /// Orthogonal init with a small output gain: r starts near 0 everywhere.
  nn::Initialization init{nn::Initialization::Scheme::orthogonal, 1.4142135623730951, 0.01};

  void validate() const {
    require(!hidden.empty(), "RewardModelConfig hidden must have at least one layer");
    for (std::size_t i = 0; i < hidden.size(); ++i) {
      require(hidden[i] > 0, "RewardModelConfig hidden width ", i, " must be positive, got ", hidden[i]);
    }
    optimizer.validate();
    require_non_negative("RewardModelConfig max_grad_norm", max_grad_norm);
    require_non_negative("RewardModelConfig l2_weight", l2_weight);
    require_positive("RewardModelConfig weight_kl_bound", weight_kl_bound);
    require(max_batch > 0, "RewardModelConfig max_batch must be positive, got ", max_batch);
    require(std::isfinite(init.hidden_gain) && init.hidden_gain > 0.0,
            "RewardModelConfig init.hidden_gain must be positive and finite, got ", init.hidden_gain);
    require(std::isfinite(init.output_gain) && init.output_gain > 0.0,
            "RewardModelConfig init.output_gain must be positive and finite, got ", init.output_gain);
  }
};

/// What one reward update did.
struct RewardUpdateStats {
  double loss = 0.0;            ///< the MaxEnt IRL loss before the step (see RewardModel)
  double expert_reward = 0.0;   ///< mean r on the expert rows, before the step
  double nominal_reward = 0.0;  ///< mean r on the nominal rows, before the step
  double forward_kl = 0.0;      ///< KL(w || uniform) of the per-trajectory importance weights
  double backward_kl = 0.0;     ///< KL(uniform || w)
  bool early_stopped = false;   ///< a KL estimate exceeded the bound: no step was taken
};

/// The MERL reward network r_psi(x) = MLP(x) (x: a normalised row, e.g. (s, a)), with the importance-sampled
/// maximum-entropy IRL loss over expert rows E and the nominal batch N (trajectories j of lengths L_j, J of
/// them, n rows, mean length Lbar = n / J), relative to the rewards r_old of begin_epoch():
///   L(psi) = - mean_E r + (1 / Lbar) log( (1/J) sum_j exp(Delta_j) ) + l2 (mean_E r^2 + mean_N r^2),
///   Delta_j = sum_{t in j} (r(x_t) - r_old(x_t)).
/// Its negative gradient is E_expert[grad r] - sum_j w_j (1/Lbar) sum_{t in j} grad r(x_t) (minus the
/// regulariser), w_j = exp(Delta_j) / sum_k exp(Delta_k): the MaxEnt gradient E_E[grad r] - E_pi[w grad r] with
/// the self-normalised importance weights of the trajectories under the updated reward; at psi = psi_old the
/// weights are uniform and the nominal term is the plain row mean. Per-step scale: with equal lengths the
/// two terms are row means. Not thread-safe (one internal workspace). Its per-row and per-trajectory buffers
/// only grow, so updates allocate nothing once they hold the largest batch (reserve() sizes them up front).
class RewardModel {
 public:
  RewardModel(Index input_dim, const RewardModelConfig& config, Generator& init_gen) : config_(config) {
    config_.validate();
    require(input_dim > 0, "RewardModel input_dim must be positive, got ", input_dim);
    net_ = nn::Mlp<double>(
        nn::MlpLayout::make(input_dim, config_.hidden, 1, nn::Activation::relu, nn::Activation::identity), init_gen,
        config_.init);
    ws_ = net_.make_workspace(config_.max_batch);
    grad_ = Vector::Zero(net_.parameter_count());
    adam_.configure(net_.parameter_count(), config_.optimizer);
  }

  [[nodiscard]] Index input_dim() const noexcept { return net_.input_dim(); }
  [[nodiscard]] const RewardModelConfig& config() const noexcept { return config_; }
  [[nodiscard]] nn::Mlp<double>& network() noexcept { return net_; }
  [[nodiscard]] const nn::Mlp<double>& network() const noexcept { return net_; }
  [[nodiscard]] const Vector& gradient() const noexcept { return grad_; }

  /// Sizes the update's buffers for up to `expert_rows` expert rows, `nominal_rows` nominal rows and
  /// `trajectories` nominal trajectories, so that later updates within those sizes allocate nothing.
  void reserve(Index expert_rows, Index nominal_rows, Index trajectories) {
    require(expert_rows >= 0 && nominal_rows >= 0 && trajectories >= 0,
            "RewardModel::reserve arguments must be non-negative, got ", expert_rows, ", ", nominal_rows, ", ",
            trajectories);
    resize(expert_rows, nominal_rows, trajectories);
  }

  /// r_psi of every row. Throws NumericalError naming the row when a reward comes out NaN or infinite.
  void reward(MatrixCRef rows, VectorRef out) const {
    require_dimension("RewardModel::reward output", out.size(), rows.rows());
    require_dimension("RewardModel rows", rows.cols(), input_dim());
    for (Index begin = 0; begin < rows.rows(); begin += config_.max_batch) {
      const Index n = std::min(config_.max_batch, rows.rows() - begin);
      net_.forward(rows.middleRows(begin, n), ws_);
      out.segment(begin, n) = ws_.output().col(0);
    }
    require_all_finite<NumericalError>("RewardModel::reward", out);
  }

  /// Captures r_old on the nominal rows of the epoch (the reference of the importance weights).
  void begin_epoch(MatrixCRef nominal_rows) {
    require(nominal_rows.rows() > 0, "RewardModel::begin_epoch needs nominal rows");
    if (old_.size() != nominal_rows.rows()) old_.resize(nominal_rows.rows());
    reward(nominal_rows, old_);
  }

  /// The loss L(psi) of the class comment; writes dL/dpsi into gradient() (not clipped) and fills `stats`
  /// (everything but early_stopped).
  template <class Views>
  double loss_and_gradient(MatrixCRef expert_rows, MatrixCRef nominal_rows, const Views& views,
                           RewardUpdateStats& stats) {
    evaluate(expert_rows, nominal_rows, views, stats);
    const double ne = static_cast<double>(expert_rows.rows()), n = static_cast<double>(nominal_rows.rows());
    const double l2 = config_.l2_weight;
    for (Index i = 0; i < expert_rows.rows(); ++i) d_expert_(i) = (-1.0 + 2.0 * l2 * r_expert_(i)) / ne;
    Index j = 0;
    for (const auto& view : views) {
      const double wj = weights_(j++) / mean_length_;
      for (Index t = view.begin; t < view.begin + view.length; ++t) d_nominal_(t) = wj + 2.0 * l2 * r_nominal_(t) / n;
    }
    grad_.setZero();
    backward(expert_rows, d_expert_);
    backward(nominal_rows, d_nominal_);
    return stats.loss;
  }

  /// One update: the weights under the current reward; if either KL estimate exceeds the bound, no step
  /// (early_stopped); else the gradient, its clip and one Adam step.
  template <class Views>
  RewardUpdateStats update(MatrixCRef expert_rows, MatrixCRef nominal_rows, const Views& views) {
    RewardUpdateStats stats;
    evaluate(expert_rows, nominal_rows, views, stats);
    if (!(stats.forward_kl <= config_.weight_kl_bound && stats.backward_kl <= config_.weight_kl_bound)) {
      stats.early_stopped = true;
      return stats;
    }
    (void)loss_and_gradient(expert_rows, nominal_rows, views, stats);
    nn::clip_gradient_norm(grad_, config_.max_grad_norm);
    adam_.step(net_.parameters(), grad_);
    return stats;
  }

  /// Saves the network and its settings in dial's checksummed parameter format (nn/serialization.hpp):
  /// blocks "reward_model.layout" (widths, then activations), "reward_model.settings" (eta_C, Adam beta1,
  /// beta2, epsilon, weight decay, max_grad_norm, l2_weight, weight_kl_bound, max_batch) and
  /// "reward_model.parameters". The Adam moments and the epoch reference r_old are not saved: a loaded model
  /// is for evaluation (MerlTL) or starts a fresh optimisation.
  void save(const std::string& path) const {
    const auto& o = config_.optimizer;
    nn::write_parameter_file(
        path, {{"reward_model.layout", nn::detail::layout_block(net_.layout())},
               {"reward_model.settings",
                {o.learning_rate, o.beta1, o.beta2, o.epsilon, o.weight_decay, config_.max_grad_norm,
                 config_.l2_weight, config_.weight_kl_bound, static_cast<double>(config_.max_batch)}},
               {"reward_model.parameters", nn::detail::to_block(net_.parameters())}});
  }

  /// Loads a file written by save(); a missing, corrupted or inconsistent file raises IoError naming it.
  [[nodiscard]] static RewardModel load(const std::string& path) {
    const auto blocks = nn::read_parameter_file(path);
    const auto& layout = nn::detail::find_block(blocks, "reward_model.layout", path).values;
    const auto& settings = nn::detail::find_block(blocks, "reward_model.settings", path).values;
    const auto& parameters = nn::detail::find_block(blocks, "reward_model.parameters", path);
    // widths w_0 .. w_L (L + 1 entries) then L activations: 2L + 1 entries, L >= 2 (at least one hidden layer).
    require<IoError>(layout.size() >= 5 && layout.size() % 2 == 1, "parameter file '", path, "' holds a reward ",
                     "layout of ", layout.size(), " entries, expected 2L + 1 with L >= 2");
    require<IoError>(settings.size() == 9, "parameter file '", path, "' holds ", settings.size(),
                     " reward-model settings, expected 9");
    const std::size_t layers = (layout.size() - 1) / 2;
    auto whole = [&](double v, const char* what) {
      require<IoError>(std::isfinite(v) && v >= 1.0 && v == std::floor(v) && v < 1e9, "parameter file '", path,
                       "' holds an invalid reward-model ", what, " ", v);
      return static_cast<Index>(v);
    };
    RewardModelConfig config;
    config.hidden.clear();
    for (std::size_t l = 1; l < layers; ++l) config.hidden.push_back(whole(layout[l], "hidden width"));
    require<IoError>(layout[layers] == 1.0, "parameter file '", path, "' holds a reward model with ", layout[layers],
                     " outputs, expected 1");
    config.optimizer = nn::AdamConfig{settings[0], settings[1], settings[2], settings[3], settings[4]};
    config.max_grad_norm = settings[5];
    config.l2_weight = settings[6];
    config.weight_kl_bound = settings[7];
    config.max_batch = whole(settings[8], "max_batch");
    const Index input_width = whole(layout[0], "input width");
    // Before the model is built: a huge layout with a small block would otherwise allocate gigabytes first.
    nn::detail::check_parameter_count(parameters, layout, path);
    Generator unused(0);
    auto model = [&] {
      try {
        return RewardModel(input_width, config, unused);
      } catch (const InvalidArgument& e) {
        throw IoError(message("parameter file '", path, "' holds an invalid reward-model configuration: ", e.what()));
      } catch (const std::bad_alloc& e) {  // the workspace of max_batch rows the file asks for
        throw IoError(message("parameter file '", path, "' holds a reward model too large to build: ", e.what()));
      } catch (const std::length_error& e) {
        throw IoError(message("parameter file '", path, "' holds a reward model too large to build: ", e.what()));
      }
    }();
    nn::detail::check_block_equals(nn::detail::find_block(blocks, "reward_model.layout", path),
                                   nn::detail::layout_block(model.net_.layout()), path, "reward-model layout");
    nn::detail::from_block(parameters, model.net_.parameters(), path);
    return model;
  }

 private:
  template <class Views>
  void evaluate(MatrixCRef expert_rows, MatrixCRef nominal_rows, const Views& views, RewardUpdateStats& stats) {
    const Index ne = expert_rows.rows(), n = nominal_rows.rows();
    require(ne > 0, "RewardModel needs expert rows");
    require_dimension("RewardModel nominal rows (call begin_epoch on the same batch)", n, old_.size());
    const Index count = check_tiling(views, n, Tiling::non_empty, "RewardModel");
    resize(ne, n, count);
    auto r_expert = r_expert_.head(ne);
    auto r_nominal = r_nominal_.head(n);
    auto delta = delta_.head(count);
    auto weights = weights_.head(count);
    reward(expert_rows, r_expert);
    reward(nominal_rows, r_nominal);
    Index j = 0;
    double peak = -std::numeric_limits<double>::infinity();
    for (const auto& view : views) {
      delta(j) = (r_nominal.segment(view.begin, view.length) - old_.segment(view.begin, view.length)).sum();
      peak = std::max(peak, delta(j));
      ++j;
    }
    require<NumericalError>(std::isfinite(peak), "RewardModel: trajectory log weight is ", peak);
    weights = (delta.array() - peak).exp().matrix();
    const double sum = weights.sum();
    weights /= sum;
    const double jj = static_cast<double>(count);
    const double log_mean_exp = peak + std::log(sum) - std::log(jj);
    mean_length_ = static_cast<double>(n) / jj;
    stats.expert_reward = r_expert.mean();
    stats.nominal_reward = r_nominal.mean();
    stats.loss = -stats.expert_reward + log_mean_exp / mean_length_ +
                 config_.l2_weight * (r_expert.squaredNorm() / static_cast<double>(ne) +
                                      r_nominal.squaredNorm() / static_cast<double>(n));
    double forward = 0.0, backward = 0.0;
    for (Index k = 0; k < count; ++k) {
      const double w = weights_(k);
      if (w > 0.0) forward += w * std::log(jj * w);
      backward += w > 0.0 ? -std::log(jj * w) / jj : std::numeric_limits<double>::infinity();
    }
    stats.forward_kl = forward;
    stats.backward_kl = backward;
  }

  void backward(MatrixCRef rows, const Vector& d_out) {
    for (Index begin = 0; begin < rows.rows(); begin += config_.max_batch) {
      const Index n = std::min(config_.max_batch, rows.rows() - begin);
      net_.forward(rows.middleRows(begin, n), ws_);
      net_.backward(ws_, d_out.segment(begin, n), grad_);
    }
  }

  // Grows only: the update reads the leading entries (heads) of each buffer.
  void resize(Index ne, Index n, Index trajectories) {
    if (r_expert_.size() < ne) {
      r_expert_.resize(ne);
      d_expert_.resize(ne);
    }
    if (r_nominal_.size() < n) {
      r_nominal_.resize(n);
      d_nominal_.resize(n);
    }
    if (delta_.size() < trajectories) {
      delta_.resize(trajectories);
      weights_.resize(trajectories);
    }
  }

  RewardModelConfig config_;
  nn::Mlp<double> net_;
  mutable nn::MlpWorkspace<double> ws_;
  nn::Adam<double> adam_;
  Vector grad_, old_, r_expert_, r_nominal_, d_expert_, d_nominal_, delta_, weights_;
  double mean_length_ = 1.0;
};

/// Saves the running observation statistics of a PPO learner (what MerlTL::init takes with the IL policy):
/// blocks "observation_normalizer.mean", "observation_normalizer.m2" (ObservationNormalizer::m2(), the exact
/// state), "observation_normalizer.count", and "observation_normalizer.stddev" (sqrt(variance + 1e-8), as
/// ObservationNormalizer::stddev(), for readers of the file), in dial's parameter format.
inline void save_observation_normalizer(const std::string& path, const rl::ObservationNormalizer& n) {
  nn::write_parameter_file(path, {{"observation_normalizer.mean", nn::detail::to_block(n.mean())},
                                  {"observation_normalizer.m2", nn::detail::to_block(n.m2())},
                                  {"observation_normalizer.stddev", nn::detail::to_block(n.stddev())},
                                  {"observation_normalizer.count", {n.count()}}});
}

/// Loads a file of save_observation_normalizer(): mean, m2 and count are restored exactly, so the loaded
/// normalizer and the saved learner's give bit-identical results on later updates. A file without the m2 block
/// (written before it existed) is restored from its stddev block, m2 = count (stddev^2 - 1e-8), which agrees up
/// to rounding. Bad files raise IoError naming the path.
[[nodiscard]] inline rl::ObservationNormalizer load_observation_normalizer(const std::string& path) {
  const auto blocks = nn::read_parameter_file(path);
  const auto& mean = nn::detail::find_block(blocks, "observation_normalizer.mean", path).values;
  const auto& sd = nn::detail::find_block(blocks, "observation_normalizer.stddev", path).values;
  const auto& count_block = nn::detail::find_block(blocks, "observation_normalizer.count", path).values;
  const auto m2_block = std::find_if(blocks.begin(), blocks.end(),
                                     [](const nn::ParameterBlock& b) { return b.name == "observation_normalizer.m2"; });
  require<IoError>(!mean.empty() && sd.size() == mean.size() && count_block.size() == 1 &&
                       (m2_block == blocks.end() || m2_block->values.size() == mean.size()),
                   "parameter file '", path, "' holds inconsistent observation-normalizer blocks");
  const double count = count_block[0];
  require<IoError>(std::isfinite(count) && count >= 0.0 && count == std::floor(count) && count < 1e12,
                   "parameter file '", path, "' holds an invalid observation count ", count);
  const Index dim = static_cast<Index>(mean.size());
  Vector mu(dim), m2(dim);
  for (Index j = 0; j < dim; ++j) {
    const auto k = static_cast<std::size_t>(j);
    require<IoError>(std::isfinite(mean[k]) && std::isfinite(sd[k]) && sd[k] > 0.0, "parameter file '", path,
                     "' holds an invalid observation statistic at entry ", j, " (mean ", mean[k], ", stddev ", sd[k],
                     ")");
    mu(j) = mean[k];
    m2(j) = m2_block != blocks.end() ? m2_block->values[k] : count * std::max(sd[k] * sd[k] - 1e-8, 0.0);
  }
  try {
    return rl::ObservationNormalizer::restore(mu, m2, count);
  } catch (const InvalidArgument& e) {
    throw IoError(message("parameter file '", path, "' holds an invalid observation normalizer: ", e.what()));
  }
}

/// The average inferred reward (1/K) sum_k r_k(rows) of several reward models (one per task). `scratch` only
/// grows (an allocation when it is smaller than the rows), so calls on batches of several sizes share it.
inline void average_reward(const std::vector<RewardModel>& models, MatrixCRef rows, VectorRef out, Vector& scratch) {
  require(!models.empty(), "average_reward needs at least one reward model");
  require_dimension("average_reward output", out.size(), rows.rows());
  if (scratch.size() < rows.rows()) scratch.resize(rows.rows());
  auto values = scratch.head(rows.rows());
  out.setZero();
  for (const auto& m : models) {
    m.reward(rows, values);
    out += values;
  }
  out /= static_cast<double>(models.size());
}

/// Per-epoch reward statistics of MERL (means over the task models).
struct MerlRewardProgress {
  double expert_reward = 0.0;   ///< mean learned reward on the demonstration rows
  double nominal_reward = 0.0;  ///< mean learned reward on the epoch's batch
  Index reward_updates = 0;     ///< reward steps taken over all task models (the early stop skips the rest)
  /// With held-out demonstrations (MerlIL::set_held_out_demonstrations): the mean per step, after the epoch's
  /// reward updates, of the average inferred reward (1/K) sum_k r_k (what MerlTL adds to the target reward) on
  /// every training demonstration and on the held-out ones, and held_out_rank = rank_probability of the
  /// training episodes' mean rewards over the held-out episodes' (scale-free: 0.5 when fresh episodes of the
  /// experts are rated as the training ones, 1 when every training episode is rated above every held-out one).
  /// NaN without held-out demonstrations and on the epochs the check skips (its check_every).
  double training_demo_reward = std::numeric_limits<double>::quiet_NaN();
  double held_out_demo_reward = std::numeric_limits<double>::quiet_NaN();
  double held_out_rank = std::numeric_limits<double>::quiet_NaN();
};

/// P(A > B) + P(A = B) / 2 for A drawn uniformly from `a` and B from `b` (the area under the ROC curve, or the
/// Mann-Whitney U statistic over |a| |b|). Throws InvalidArgument for an empty or non-finite input. O(|a| |b|).
[[nodiscard]] inline double rank_probability(const Eigen::Ref<const Vector>& a, const Eigen::Ref<const Vector>& b) {
  require(a.size() > 0 && b.size() > 0, "rank_probability needs two non-empty samples, got ", a.size(), " and ",
          b.size(), " values");
  require_all_finite("rank_probability first sample", a);
  require_all_finite("rank_probability second sample", b);
  double wins = 0.0;
  for (Index i = 0; i < a.size(); ++i) {
    for (Index j = 0; j < b.size(); ++j) wins += a(i) > b(j) ? 1.0 : (a(i) == b(j) ? 0.5 : 0.0);
  }
  return wins / (static_cast<double>(a.size()) * static_cast<double>(b.size()));
}

/// PPO settings of MERL's forward step: the ordinary PPO of SafeTL (10 passes of minibatch 64, the action
/// entropy bonus beta = 0.01 of the paper's safe-TL table, the KL early stop), no cost critic.
[[nodiscard]] inline rl::PpoLagrangianConfig merl_ppo() {
  rl::PpoLagrangianConfig c;
  c.entropy_coef = 0.01;
  c.use_cost_critic = false;
  c.update_safety_weight = false;
  return c;
}

/// Hyper-parameters of MERL's imitation stage.
struct MerlILConfig {
  std::int64_t total_steps = 50'000;
  Index trajectories_per_epoch = 20;  ///< N: each epoch collects N * T steps
  Index reward_steps = 10;            ///< G: reward updates per epoch and task (DIAL's gradient steps)
  Index expert_trajectories_per_step = 20;  ///< sampled with replacement per update (0: all of the task's)
  ConstraintInput reward_input = ConstraintInput::state_action;  ///< what r sees: (s, a) by default
  Index collector_copies = 1;
  rl::PpoLagrangianConfig ppo = merl_ppo();
  nn::GaussianPolicyConfig policy{};
  nn::ValueFunctionConfig value{};
  RewardModelConfig reward{};

  void validate() const {
    require(total_steps > 0, "MERL total_steps must be positive, got ", total_steps);
    require(trajectories_per_epoch > 0, "MERL trajectories_per_epoch must be positive, got ", trajectories_per_epoch);
    require(reward_steps > 0 && reward_steps <= 100, "MERL reward_steps must lie in [1, 100], got ", reward_steps);
    require(expert_trajectories_per_step >= 0, "MERL expert_trajectories_per_step must be non-negative, got ",
            expert_trajectories_per_step);
    require(collector_copies > 0, "MERL collector_copies must be positive, got ", collector_copies);
    check_enumerator(reward_input, "MERL reward_input");
    ppo.validate();
    reward.validate();
  }
};

/// Hyper-parameters of MERL's transfer stage: PPO on r_eval + reward_weight * (1/K) sum_k r_k.
struct MerlTLConfig {
  std::int64_t total_steps = 50'000;
  Index trajectories_per_epoch = 20;
  double reward_weight = 1.0;  ///< weight of the average inferred reward added to the target reward
  ConstraintInput reward_input = ConstraintInput::state_action;
  Index collector_copies = 1;
  rl::PpoLagrangianConfig ppo = merl_ppo();
  nn::GaussianPolicyConfig policy{};
  nn::ValueFunctionConfig value{};

  void validate() const {
    require(total_steps > 0, "MERL TL total_steps must be positive, got ", total_steps);
    require(trajectories_per_epoch > 0, "MERL TL trajectories_per_epoch must be positive, got ",
            trajectories_per_epoch);
    require_non_negative("MERL TL reward_weight", reward_weight);
    require(collector_copies > 0, "MERL TL collector_copies must be positive, got ", collector_copies);
    check_enumerator(reward_input, "MERL TL reward_input");
    ppo.validate();
  }
};

[[nodiscard]] inline MerlILConfig merl_il_config(const Preset& p) {
  MerlILConfig c;
  c.total_steps = p.il_steps;
  c.ppo.entropy_coef = p.tl_entropy_coef;
  return c;
}

[[nodiscard]] inline MerlTLConfig merl_tl_config(const Preset& p) {
  MerlTLConfig c;
  c.total_steps = p.tl_steps;
  c.ppo.entropy_coef = p.tl_entropy_coef;
  return c;
}

namespace detail {

/// Shared by MerlIL and MerlTL: the PPO learner (no cost: damped kappa 0), the collector and the epoch record.
template <Environment Env>
struct MerlForward {
  using Ppo = rl::PpoLagrangian<float>;
  std::optional<Ppo> ppo;
  std::optional<rl::RolloutCollector<Env>> collector;
  RolloutBuffer buffer;
  Vector rewards, zero_costs;
  Index rows_per_epoch = 0;

  void init(const Env& env, const Generator& root, Index trajectories, Index copies, rl::PpoLagrangianConfig config,
            const nn::GaussianPolicyConfig& policy, const nn::ValueFunctionConfig& value) {
    const Index horizon = env.max_episode_steps();
    rows_per_epoch = algorithms::checked_rows_per_epoch("MERL", trajectories, horizon, env);
    config.horizon = horizon;
    config.use_reward_advantages = true;
    ppo.emplace(env.observation_dim(), env.action_low(), env.action_high(), config, root.split(0)(), policy, value);
    collector.emplace(env, copies, root.split(2)());
    buffer.configure(env.observation_dim(), env.action_dim(), env.constraint_count(), rows_per_epoch);
  }

  void collect() {
    buffer.clear();
    collector->collect(ppo->policy(), rows_per_epoch, buffer);
    const Index n = buffer.size();
    if (rewards.size() != n) {
      rewards.resize(n);
      zero_costs = Vector::Zero(n);
    }
  }

  /// PPO on `rewards` with no cost term (damped kappa 0).
  rl::PpoUpdateStats update() {
    rl::PpoUpdateStats stats;
    (void)ppo->prepare(buffer, rewards, zero_costs);
    ppo->run_epochs(buffer, 0.0, nullptr, stats);
    stats.entropy = ppo->policy().entropy();
    return stats;
  }

  void fill(Progress& p, const rl::PpoUpdateStats& stats) const {
    p.entropy = stats.entropy;
    p.kl = stats.approx_kl;
    p.policy_steps = stats.epochs_run;
    const auto& episodes = collector->finished_episodes();
    p.episodes = static_cast<Index>(episodes.size());
    for (const auto& e : episodes) {
      p.reward_return += e.reward_return / static_cast<double>(episodes.size());
      p.cost_return += e.cost_return / static_cast<double>(episodes.size());
    }
  }
};

}  // namespace detail

/// MERL's imitation stage as a state machine: init(seed), step() per epoch until done(), finish().
/// `tasks[k]` holds the demonstrations of task k; one reward network r_k per task learns from them, and one
/// policy is trained by PPO on the average reward (1/K) sum_k r_k (with one task: plain MaxEnt IRL). Each
/// epoch: collect N trajectories; for each of G reward steps and each task, one RewardModel::update on
/// `expert_trajectories_per_step` of its demonstrations against the whole batch (the early stop ends a task's
/// updates for the epoch); then PPO (10 passes) on the updated average reward. The environment's reward and
/// cost are never used for learning, only reported.
template <Environment Env>
class MerlIL {
 public:
  using Ppo = rl::PpoLagrangian<float>;
  using PolicyType = typename Ppo::PolicyType;

  MerlIL(Env env, std::vector<std::vector<Trajectory>> tasks, MerlILConfig config)
      : env_(std::move(env)), tasks_(std::move(tasks)), config_(std::move(config)) {
    config_.validate();
    require(!tasks_.empty(), "MERL needs at least one task of demonstrations");
    for (std::size_t k = 0; k < tasks_.size(); ++k) {
      require(!tasks_[k].empty(), "MERL task ", k, " has no demonstrations");
      check_demonstrations(tasks_[k], env_.observation_dim(), env_.action_dim(),
                           message("MERL task ", k, " demonstration"));
    }
  }
  /// One task.
  MerlIL(Env env, std::vector<Trajectory> demonstrations, MerlILConfig config)
      : MerlIL(std::move(env), std::vector<std::vector<Trajectory>>{std::move(demonstrations)}, std::move(config)) {}

  /// Demonstrations of the same experts that the reward models do not learn from (e.g. the rest of the file).
  /// After every `check_every`-th epoch and after the last one, MerlRewardProgress::training_demo_reward and
  /// held_out_demo_reward hold the mean average inferred reward per step of the training demonstrations (all
  /// tasks) and of these, and held_out_rank how often a training episode is rated above a held-out one (NaN on the
  /// other epochs): a reward that memorises its training episodes rates held-out ones of the same experts below
  /// them (docs/baselines.md, "Held-out check"). Learning is unchanged. Call before init(); throws InvalidArgument
  /// for no demonstrations, an empty one or check_every < 1, DimensionError for the wrong observation or action
  /// size.
  void set_held_out_demonstrations(std::vector<Trajectory> held_out, Index check_every = 1) {
    require(!forward_.ppo.has_value(), "MerlIL::set_held_out_demonstrations must be called before init(seed)");
    require(check_every >= 1, "MERL held-out check_every must be at least 1, got ", check_every);
    require(!held_out.empty(), "MerlIL::set_held_out_demonstrations needs at least one demonstration");
    check_demonstrations(held_out, env_.observation_dim(), env_.action_dim(), "MERL held-out demonstration");
    held_out_ = std::move(held_out);
    check_every_ = check_every;
  }

  void init(std::uint64_t seed) {
    const Generator root(seed);
    forward_.init(env_, root, config_.trajectories_per_epoch, config_.collector_copies, config_.ppo, config_.policy,
                  config_.value);
    const Index width = constraint_input_dim(config_.reward_input, env_.observation_dim(), env_.action_dim());
    std::vector<Trajectory> all;
    for (const auto& t : tasks_) all.insert(all.end(), t.begin(), t.end());
    normalization_.fit(constraint_rows(all, config_.reward_input));
    Generator init_gen = root.split(1);
    models_.clear();
    task_rows_.clear();
    task_begin_.clear();
    expert_values_.clear();
    for (const auto& t : tasks_) {
      models_.emplace_back(width, config_.reward, init_gen);
      Matrix rows = constraint_rows(t, config_.reward_input);
      normalization_.apply(rows);
      expert_values_.emplace_back(rows.rows());
      task_rows_.push_back(std::move(rows));
      std::vector<Index> begin;
      Index row = 0;
      for (const auto& d : t) {
        begin.push_back(row);
        row += d.length();
      }
      task_begin_.push_back(std::move(begin));
    }
    // The draws of sample_expert_rows() vary in length with the demonstrations drawn: size the expert rows and
    // the models' buffers once for the longest possible draw (and one trajectory per batch row at most), so that
    // no reward update allocates.
    const Index m = config_.expert_trajectories_per_step;
    Index most_expert_rows = 0;
    for (std::size_t k = 0; k < tasks_.size(); ++k) {
      Index longest = 0;
      for (const auto& d : tasks_[k]) longest = std::max(longest, d.length());
      const Index most = m == 0 ? task_rows_[k].rows() : checked_expert_rows("MERL", m, longest, width);
      models_[k].reserve(most, forward_.rows_per_epoch, forward_.rows_per_epoch);
      most_expert_rows = std::max(most_expert_rows, most);
    }
    if (m > 0) expert_rows_.resize(most_expert_rows, width);
    if (!held_out_.empty()) {
      held_out_rows_ = constraint_rows(held_out_, config_.reward_input);
      normalization_.apply(held_out_rows_);
      Index training_rows = 0;
      for (const auto& rows : task_rows_) training_rows += rows.rows();
      training_values_.resize(training_rows);
      held_out_values_.resize(held_out_rows_.rows());
      training_lengths_.clear();
      for (const auto& d : all) training_lengths_.push_back(d.length());
      held_out_lengths_.clear();
      for (const auto& d : held_out_) held_out_lengths_.push_back(d.length());
      training_episode_means_.resize(static_cast<Index>(all.size()));
      held_out_episode_means_.resize(static_cast<Index>(held_out_.size()));
    }
    sample_gen_ = root.split(3);
    environment_steps_ = 0;
    epoch_ = 0;
    history_.clear();
    reward_history_.clear();
    const std::size_t lines = reserved_progress_lines(config_.total_steps, forward_.rows_per_epoch);
    history_.reserve(lines);
    reward_history_.reserve(lines);
    stopped_.reserve(models_.size());
  }

  [[nodiscard]] bool done() const noexcept { return forward_.ppo && environment_steps_ >= config_.total_steps; }

  Progress step() {
    require(forward_.ppo.has_value(), "MerlIL::step called before init(seed)");
    require(!done(), "MerlIL::step called after the run finished");
    const auto start = std::chrono::steady_clock::now();
    forward_.collect();
    environment_steps_ += forward_.rows_per_epoch;
    const auto& buffer = forward_.buffer;
    constraint_rows(buffer, config_.reward_input, nominal_rows_);
    normalization_.apply(nominal_rows_);
    MerlRewardProgress r;
    for (auto& m : models_) m.begin_epoch(nominal_rows_);
    std::vector<char>& stopped = stopped_;
    stopped.assign(models_.size(), 0);
    for (Index g = 0; g < config_.reward_steps; ++g) {
      for (std::size_t k = 0; k < models_.size(); ++k) {
        if (stopped[k]) continue;
        const auto stats = models_[k].update(sample_expert_rows(k), nominal_rows_, buffer.trajectories());
        if (stats.early_stopped) {
          stopped[k] = 1;
        } else {
          ++r.reward_updates;
        }
      }
    }
    average_reward(models_, nominal_rows_, forward_.rewards, scratch_);
    r.nominal_reward = forward_.rewards.mean();
    for (std::size_t k = 0; k < models_.size(); ++k) {
      auto& values = expert_values_[k];
      models_[k].reward(task_rows_[k], values);
      r.expert_reward += values.mean() / static_cast<double>(models_.size());
    }
    if (!held_out_.empty() && ((epoch_ + 1) % check_every_ == 0 || done())) {
      Index row = 0;  // the training demonstrations are the tasks' rows, in task order
      for (const auto& rows : task_rows_) {
        average_reward(models_, rows, training_values_.segment(row, rows.rows()), scratch_);
        row += rows.rows();
      }
      average_reward(models_, held_out_rows_, held_out_values_, scratch_);
      r.training_demo_reward = training_values_.mean();
      r.held_out_demo_reward = held_out_values_.mean();
      episode_means(training_values_, training_lengths_, training_episode_means_);
      episode_means(held_out_values_, held_out_lengths_, held_out_episode_means_);
      r.held_out_rank = rank_probability(training_episode_means_, held_out_episode_means_);
    }
    const auto stats = forward_.update();
    Progress p;
    ++epoch_;
    p.epoch = epoch_;
    p.environment_steps = environment_steps_;
    p.total_steps = config_.total_steps;
    p.done = done();
    p.constraint_updates = r.reward_updates;
    forward_.fill(p, stats);
    p.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    p.steps_per_second = p.seconds > 0.0 ? static_cast<double>(forward_.rows_per_epoch) / p.seconds : 0.0;
    history_.push_back(p);
    reward_history_.push_back(r);
    return p;
  }

  const std::vector<Progress>& finish() {
    require(forward_.ppo.has_value(), "MerlIL::finish called before init(seed)");
    return history_;
  }

  [[nodiscard]] const PolicyType& policy() const { return checked().policy(); }
  [[nodiscard]] Ppo& learner() {
    require(forward_.ppo.has_value(), "MerlIL: call init(seed) first");
    return *forward_.ppo;
  }
  /// One reward model per task (what MerlTL averages).
  [[nodiscard]] const std::vector<RewardModel>& reward_models() const noexcept { return models_; }
  /// The map applied to reward rows before the networks (fitted on all demonstrations).
  [[nodiscard]] const RowNormalization& reward_normalization() const noexcept { return normalization_; }
  [[nodiscard]] const MerlILConfig& config() const noexcept { return config_; }
  [[nodiscard]] const std::vector<Progress>& history() const noexcept { return history_; }
  /// Per epoch: the learned rewards on demonstration and batch rows and the reward updates taken.
  [[nodiscard]] const std::vector<MerlRewardProgress>& reward_history() const noexcept { return reward_history_; }
  [[nodiscard]] const RolloutBuffer& last_batch() const noexcept { return forward_.buffer; }

 private:
  const Ppo& checked() const {
    require(forward_.ppo.has_value(), "MerlIL: call init(seed) first");
    return *forward_.ppo;
  }

  static void episode_means(const Vector& values, const std::vector<Index>& lengths, Vector& out) {
    Index row = 0;
    for (std::size_t e = 0; e < lengths.size(); ++e) {
      out(static_cast<Index>(e)) = values.segment(row, lengths[e]).mean();
      row += lengths[e];
    }
  }

  // The expert rows of task k's next update: all of its demonstrations, or a draw of m of them (with
  // replacement) copied into expert_rows_, which init() sized for the longest draw.
  MatrixCRef sample_expert_rows(std::size_t k) {
    const auto& demos = tasks_[k];
    const Index m = config_.expert_trajectories_per_step;
    if (m == 0) return task_rows_[k];
    picks_.resize(static_cast<std::size_t>(m));
    Index rows = 0;
    for (auto& pick : picks_) {
      pick = static_cast<Index>(sample_gen_.uniform_index(static_cast<std::uint64_t>(demos.size())));
      rows += demos[static_cast<std::size_t>(pick)].length();
    }
    Index row = 0;
    for (Index pick : picks_) {
      const Index len = demos[static_cast<std::size_t>(pick)].length();
      expert_rows_.middleRows(row, len) = task_rows_[k].middleRows(task_begin_[k][static_cast<std::size_t>(pick)], len);
      row += len;
    }
    return expert_rows_.topRows(rows);
  }

  Env env_;
  std::vector<std::vector<Trajectory>> tasks_;
  std::vector<Trajectory> held_out_;
  MerlILConfig config_;
  detail::MerlForward<Env> forward_;
  std::vector<RewardModel> models_;
  std::vector<Matrix> task_rows_;
  std::vector<std::vector<Index>> task_begin_;
  RowNormalization normalization_;
  Matrix nominal_rows_, expert_rows_, held_out_rows_;
  Vector scratch_, training_values_, held_out_values_;
  Vector training_episode_means_, held_out_episode_means_;
  std::vector<Index> training_lengths_, held_out_lengths_;
  std::vector<Vector> expert_values_;
  std::vector<Index> picks_;
  std::vector<char> stopped_;
  Generator sample_gen_{0};
  std::int64_t environment_steps_ = 0;
  Index epoch_ = 0;
  Index check_every_ = 1;
  std::vector<Progress> history_;
  std::vector<MerlRewardProgress> reward_history_;
};

/// MERL's transfer stage: PPO on the target reward plus reward_weight times the average inferred reward of the
/// (frozen) task models; no cost term. The target environment's true cost is only reported.
template <Environment Env>
class MerlTL {
 public:
  using Ppo = rl::PpoLagrangian<float>;
  using PolicyType = typename Ppo::PolicyType;

  MerlTL(Env env, std::vector<RewardModel> models, RowNormalization reward_normalization, MerlTLConfig config)
      : env_(std::move(env)), models_(std::move(models)), normalization_(std::move(reward_normalization)),
        config_(std::move(config)) {
    config_.validate();
    require(!models_.empty(), "MERL TL needs at least one reward model");
    const Index width = constraint_input_dim(config_.reward_input, env_.observation_dim(), env_.action_dim());
    for (const auto& m : models_) require_dimension("MERL TL reward model input", m.input_dim(), width);
    require_dimension("MERL TL reward normalisation", normalization_.dim(), width);
    normalization_.validate();
  }

  /// Fresh networks from `seed`, then, when given, the MERL IL policy and its observation statistics.
  void init(std::uint64_t seed, const PolicyType* initial_policy = nullptr,
            const rl::ObservationNormalizer* initial_normalizer = nullptr) {
    const Generator root(seed);
    forward_.init(env_, root, config_.trajectories_per_epoch, config_.collector_copies, config_.ppo, config_.policy,
                  config_.value);
    try {
      if (initial_policy != nullptr) check_initial_policy("MERL TL", *initial_policy, forward_.ppo->policy());
      if (initial_normalizer != nullptr) {
        check_initial_statistics("MERL TL", *initial_normalizer, env_.observation_dim());
      }
    } catch (...) {
      forward_.ppo.reset();  // no half-initialised learner: step() asks for init() again
      throw;
    }
    if (initial_policy != nullptr) forward_.ppo->policy() = *initial_policy;
    if (initial_normalizer != nullptr) forward_.ppo->observation_normalizer() = *initial_normalizer;
    environment_steps_ = 0;
    epoch_ = 0;
    history_.clear();
    learned_reward_.clear();
    const std::size_t lines = reserved_progress_lines(config_.total_steps, forward_.rows_per_epoch);
    history_.reserve(lines);
    learned_reward_.reserve(lines);
  }

  [[nodiscard]] bool done() const noexcept { return forward_.ppo && environment_steps_ >= config_.total_steps; }

  Progress step() {
    require(forward_.ppo.has_value(), "MerlTL::step called before init(seed)");
    require(!done(), "MerlTL::step called after the run finished");
    const auto start = std::chrono::steady_clock::now();
    forward_.collect();
    environment_steps_ += forward_.rows_per_epoch;
    constraint_rows(forward_.buffer, config_.reward_input, rows_);
    normalization_.apply(rows_);
    if (learned_.size() != rows_.rows()) learned_.resize(rows_.rows());
    average_reward(models_, rows_, learned_, scratch_);
    forward_.rewards = forward_.buffer.rewards() + config_.reward_weight * learned_;
    const auto stats = forward_.update();
    Progress p;
    ++epoch_;
    p.epoch = epoch_;
    p.environment_steps = environment_steps_;
    p.total_steps = config_.total_steps;
    p.done = done();
    forward_.fill(p, stats);
    p.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    p.steps_per_second = p.seconds > 0.0 ? static_cast<double>(forward_.rows_per_epoch) / p.seconds : 0.0;
    history_.push_back(p);
    learned_reward_.push_back(learned_.mean());
    return p;
  }

  const std::vector<Progress>& finish() {
    require(forward_.ppo.has_value(), "MerlTL::finish called before init(seed)");
    return history_;
  }

  /// The policy and the learner; throw InvalidArgument before init(seed).
  [[nodiscard]] const PolicyType& policy() const {
    require(forward_.ppo.has_value(), "MerlTL: call init(seed) first");
    return forward_.ppo->policy();
  }
  [[nodiscard]] Ppo& learner() {
    require(forward_.ppo.has_value(), "MerlTL: call init(seed) first");
    return *forward_.ppo;
  }
  [[nodiscard]] const std::vector<RewardModel>& reward_models() const noexcept { return models_; }
  [[nodiscard]] const MerlTLConfig& config() const noexcept { return config_; }
  [[nodiscard]] const std::vector<Progress>& history() const noexcept { return history_; }
  /// Per epoch: the mean average-inferred reward on the batch (before reward_weight).
  [[nodiscard]] const std::vector<double>& learned_reward_history() const noexcept { return learned_reward_; }

 private:
  Env env_;
  std::vector<RewardModel> models_;
  RowNormalization normalization_;
  MerlTLConfig config_;
  detail::MerlForward<Env> forward_;
  Matrix rows_;
  Vector learned_, scratch_;
  std::int64_t environment_steps_ = 0;
  Index epoch_ = 0;
  std::vector<Progress> history_;
  std::vector<double> learned_reward_;
};

}  // namespace dial::algorithms::baselines
