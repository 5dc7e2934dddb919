// SafeIL (Algorithm 1): learn a Beta constraint distribution from expert demonstrations together with a
// task-agnostic safe exploration (TASE) policy. Reference: paper Alg. 1, Eq. 7-11; DESIGN 4.2, 4.3, 4.7.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "dial/algorithms/common.hpp"
#include "dial/algorithms/tase.hpp"
#include "dial/concepts.hpp"
#include "dial/constraint/beta_constraint.hpp"
#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/entropy/knn_entropy.hpp"
#include "dial/rl/lagrange.hpp"
#include "dial/rl/ppo_lagrangian.hpp"
#include "dial/rl/rollout.hpp"

namespace dial::algorithms {

/// A constraint model SafeIL can train: a dial::ConstraintModel with the ICRL inverse step of DESIGN 4.2.
template <class C>
concept LearnableConstraint =
    ConstraintModel<C> && requires(C model, const C cmodel, MatrixCRef rows, double lambda, VectorRef out,
                                   const std::vector<RolloutBuffer::View>& views) {
      { cmodel.cost(rows, lambda, out) } -> std::same_as<void>;
      { model.snapshot() } -> std::same_as<void>;
      { model.inverse_step(rows, rows, views, lambda).early_stopped } -> std::convertible_to<bool>;
    };

/// A LearnableConstraint whose inverse step also takes labelled negative rows (SafeILConfig::negatives), as
/// the shipped models' six-argument inverse_step.
template <class C>
concept NegativeRowConstraint =
    LearnableConstraint<C> && requires(C model, MatrixCRef rows, double lambda,
                                       const std::vector<RolloutBuffer::View>& views) {
      { model.inverse_step(rows, rows, views, lambda, rows, lambda).early_stopped } -> std::convertible_to<bool>;
    };

/// A LearnableConstraint whose parameters can be read and replaced (SafeILConfig::constraint_average).
template <class C>
concept AveragableConstraint = LearnableConstraint<C> && requires(C model) {
  { model.parameters() } -> std::same_as<Vector&>;
};

/// A LearnableConstraint that can evaluate its network once and its head at many risk levels (the shipped
/// models' network_outputs / cost_from_outputs). SafeIL draws a new lambda for each of an epoch's G cost
/// evaluations, while the rows and, once the inverse step has stopped, the parameters stay the same; with such a
/// model it then runs the network only when the rows or the parameters changed. The costs are bit-identical.
template <class C>
concept OutputCachingConstraint =
    LearnableConstraint<C> &&
    requires(const C cmodel, MatrixCRef rows, MatrixRef outputs, double lambda, VectorRef out) {
      { C::output_count() } -> std::convertible_to<Index>;
      { cmodel.network_outputs(rows, outputs) } -> std::same_as<void>;
      { cmodel.cost_from_outputs(outputs, lambda, out) } -> std::same_as<void>;
    };

/// Negative rows away from the demonstrations (docs/algorithms.md, "Negative rows away from the
/// demonstrations"). Eq. 7 lowers Gamma only where the safe-IL batches go more often than the experts; in the
/// states that neither visits, the constraint keeps its initial value, and safe TL, which explores them, finds
/// them feasible. With rows > 0, every epoch draws candidates, each an expert row (in the normalised space of
/// the constraint's input) with sigma * N(0, I) added to its observation columns (the action of a state_action
/// row is kept), and keeps the first `rows` candidates farther than `radius` from every expert row in those
/// columns (drawn in chunks of 64 until rows are kept or 50 * rows are reached). Each inverse step then
/// ascends weight * mean log(1 - Gamma) over them too (the constraint's six-argument inverse_step). Not in the
/// paper: off by default. Each chunk of 64 candidates costs one product with the expert rows (N_E rows x the
/// observation columns), in blocks of 4096 rows; the buffers are sized in init().
struct NegativeRowsConfig {
  Index rows = 0;        ///< negatives per epoch (0: none, Eq. 7 alone)
  double sigma = 1.0;    ///< standard deviation of the perturbation, in units of the experts' standard deviation
  double radius = 0.5;   ///< the smallest distance to every expert row a kept candidate has
  double weight = 1.0;   ///< the term's weight in the inverse step

  void validate() const {
    require(rows >= 0, "SafeIL negatives.rows must be non-negative, got ", rows);
    require(std::isfinite(sigma) && sigma > 0.0, "SafeIL negatives.sigma must be finite and positive, got ", sigma);
    require(std::isfinite(radius) && radius >= 0.0, "SafeIL negatives.radius must be finite and >= 0, got ", radius);
    require(std::isfinite(weight) && weight >= 0.0, "SafeIL negatives.weight must be finite and >= 0, got ", weight);
  }
};

/// Hyper-parameters of SafeIL. Defaults: the paper's unified table (N = 20 trajectories per rollout buffer,
/// gamma 0.99, eta_C = eta_P = 1e-2, eta_kappa = 1e-3, kappa_0 = 1, kappa_d = 10, k = 4, Beta prior [0.1, 0.9]);
/// the per-environment entries (steps, beta, delta, budget d) come from the presets in presets.hpp.
struct SafeILConfig {
  std::int64_t total_steps = 50'000;  ///< environment steps of the whole run
  Index trajectories_per_epoch = 20;  ///< N: each epoch collects N * T steps
  /// G: gradient steps per epoch (constraint inverse step + kappa update + one TASE/PPO pass). The paper does
  /// not give G; 10 matches PPO's 10 passes per batch (docs/algorithms.md).
  Index gradient_steps = 10;
  /// Expert trajectories sampled (with replacement) for each inverse step (0: all of them).
  Index expert_trajectories_per_step = 20;
  double budget = 0.5;  ///< d: budget on the cost-return over T steps (epsilon = (1-gamma) d / (1-gamma^T))
  ConstraintInput constraint_input = ConstraintInput::state_action;
  /// The observation columns the constraint sees (empty: all; the action, for state_action, whole), as ICRL's
  /// obs_select_dim: a user who knows which features a constraint can depend on gives only those. Distinct and
  /// inside the observation (checked against the environment).
  std::vector<Index> constraint_columns;
  SafetyStatistic safety_statistic = SafetyStatistic::cost_return;  ///< what kappa weighs (common.hpp)
  LearnedBudget learned_budget = LearnedBudget::expert_relative;    ///< what d bounds (common.hpp)
  double expert_quantile = 0.5;  ///< q of LearnedBudget::expert_quantile, in [0, 1)
  NegativeRowsConfig negatives{};  ///< negative rows away from the demonstrations (off by default)
  /// The fraction f in [0, 1] of the run whose constraints finish() averages: the constraint SafeIL hands on
  /// (constraint(), the saved file, safe TL) is the mean of its parameters after each epoch e (1-based) with
  /// e > (1 - f) * total_steps / (N T), not the last epoch's. 0: the last epoch's (the paper). The learning and
  /// every Progress value are unchanged, except that with held-out demonstrations finish() redoes the last
  /// line's held-out check (training_demo_cost, held_out_demo_cost) on the averaged constraint. Not in the paper
  /// (docs/algorithms.md, "An averaged constraint").
  double constraint_average = 0.0;
  bool use_task_reward = false;  ///< the robot-control tasks give no reward in safe IL (DESIGN 4.4)
  Index collector_copies = 1;
  TaseConfig tase{};
  rl::PpoLagrangianConfig ppo = default_ppo();
  nn::GaussianPolicyConfig policy{};  ///< the paper: 2 x 256 ReLU, tanh mean, softplus std
  nn::ValueFunctionConfig value{};    ///< reward and cost critics: 2 x 256 ReLU
  constraint::BetaConstraintConfig constraint{};

  /// PPO settings of the TASE learner: one pass of minibatch 64 per gradient step, observation normalisation.
  static rl::PpoLagrangianConfig default_ppo() {
    rl::PpoLagrangianConfig c;
    c.epochs = 1;
    return c;
  }

  void validate() const {
    require(total_steps > 0, "SafeIL total_steps must be positive, got ", total_steps);
    require(trajectories_per_epoch > 0, "SafeIL trajectories_per_epoch must be positive, got ", trajectories_per_epoch);
    require(gradient_steps > 0 && gradient_steps <= 30, "SafeIL gradient_steps must lie in [1, 30], got ",
            gradient_steps);
    require(expert_trajectories_per_step >= 0, "SafeIL expert_trajectories_per_step must be non-negative, got ",
            expert_trajectories_per_step);
    require_non_negative("SafeIL budget d", budget);
    require(expert_quantile >= 0.0 && expert_quantile < 1.0, "SafeIL expert_quantile must lie in [0, 1), got ",
            expert_quantile);
    require(collector_copies > 0, "SafeIL collector_copies must be positive, got ", collector_copies);
    negatives.validate();
    require(constraint_average >= 0.0 && constraint_average <= 1.0,
            "SafeIL constraint_average must lie in [0, 1], got ", constraint_average);
    check_enumerator(constraint_input, "SafeIL constraint_input");
    check_enumerator(safety_statistic, "SafeIL safety_statistic");
    check_enumerator(learned_budget, "SafeIL learned_budget");
    tase.validate();
    ppo.validate();
  }
};

/// SafeIL as a state machine: init(seed), then step() (one epoch) until done(), then finish().
/// `Env` is the exploration environment (for MountainCar: terminate_at_goal = false); `demonstrations` are the
/// expert trajectories D_E. The true cost of the environment is never used for learning, only reported.
template <Environment Env, LearnableConstraint Constraint = constraint::BetaConstraint,
          EntropyEstimator Estimator = entropy::KnnEntropy>
class SafeIL {
 public:
  using Learner = TaseLearner<Estimator>;

  SafeIL(Env env, std::vector<Trajectory> demonstrations, SafeILConfig config, Estimator estimator = Estimator{})
      : env_(std::move(env)), demonstrations_(std::move(demonstrations)), config_(std::move(config)),
        estimator_(std::move(estimator)) {
    config_.validate();
    require(!demonstrations_.empty(), "SafeIL needs at least one expert demonstration");
    check_demonstrations(demonstrations_, env_.observation_dim(), env_.action_dim(), "SafeIL demonstration");
    check_constraint_columns(config_.constraint_columns, env_.observation_dim(), "SafeIL constraint_columns");
    if constexpr (!NegativeRowConstraint<Constraint>) {
      require(config_.negatives.rows == 0, "SafeIL negatives.rows = ", config_.negatives.rows,
              " needs a constraint model whose inverse_step takes negative rows");
    }
    if constexpr (!AveragableConstraint<Constraint>) {
      require(config_.constraint_average == 0.0, "SafeIL constraint_average = ", config_.constraint_average,
              " needs a constraint model with parameters()");
    }
  }

  /// Demonstrations of the same experts that the constraint does not learn from (e.g. the rest of the file).
  /// After every `check_every`-th epoch and after the last one, Progress::training_demo_cost and
  /// Progress::held_out_demo_cost hold the mean learned cost 1 - Gamma^risk_level of the training demonstrations
  /// and of these (NaN on the other epochs): a constraint that memorises its training episodes rates held-out
  /// ones of the same experts far above them (docs/algorithms.md, "Held-out demonstrations").
  /// Progress::training_demo_saturated and held_out_demo_saturated hold the fractions of those steps whose
  /// learned cost is at least kSaturatedCost (0.99). The check costs a
  /// forward pass over every training and held-out row; with many demonstrations a larger `check_every` saves
  /// most of it. Learning is unchanged. Call before init(); throws InvalidArgument for no demonstrations, an empty
  /// one, risk_level outside (0, 1] or check_every < 1, DimensionError for the wrong observation or action size.
  void set_held_out_demonstrations(std::vector<Trajectory> held_out, double risk_level, Index check_every = 1) {
    require(!learner_.has_value(), "SafeIL::set_held_out_demonstrations must be called before init(seed)");
    require_in_left_open("SafeIL held-out check risk_level (lambda)", risk_level, 0.0, 1.0);
    require(check_every >= 1, "SafeIL held-out check_every must be at least 1, got ", check_every);
    require(!held_out.empty(), "SafeIL::set_held_out_demonstrations needs at least one demonstration");
    check_demonstrations(held_out, env_.observation_dim(), env_.action_dim(), "SafeIL held-out demonstration");
    held_out_ = std::move(held_out);
    check_risk_level_ = risk_level;
    check_every_ = check_every;
  }

  /// Builds the networks, the constraint and the collector from `seed` (everything random derives from it).
  void init(std::uint64_t seed) {
    const Generator root(seed);
    const Index horizon = env_.max_episode_steps();
    rows_per_epoch_ = checked_rows_per_epoch("SafeIL", config_.trajectories_per_epoch, horizon, env_);
    auto ppo = config_.ppo;
    ppo.horizon = horizon;
    ppo.cost_budget = safety_budget(config_.safety_statistic, config_.budget, ppo.gamma, horizon);
    auto tase = config_.tase;
    tase.safety_statistic = config_.safety_statistic;
    // Without a task reward the reward advantages are exactly zero (not normalised critic noise).
    ppo.use_reward_advantages = config_.use_task_reward;
    learner_.emplace(env_.observation_dim(), env_.action_low(), env_.action_high(), ppo, tase,
                     root.split(0)(), estimator_, config_.policy, config_.value);
    Generator init_gen = root.split(1);
    const Index width = constraint_input_dim(config_.constraint_input, env_.observation_dim(), env_.action_dim(),
                                             config_.constraint_columns);
    constraint_.emplace(width, config_.constraint, init_gen);
    expert_rows_all_ = constraint_rows(demonstrations_, config_.constraint_input, config_.constraint_columns);
    normalization_.fit(expert_rows_all_);
    normalization_.apply(expert_rows_all_);
    if (!held_out_.empty()) {
      held_out_rows_ = constraint_rows(held_out_, config_.constraint_input, config_.constraint_columns);
      normalization_.apply(held_out_rows_);
      held_out_costs_.resize(held_out_rows_.rows());
      training_costs_.resize(expert_rows_all_.rows());
    }
    expert_begin_.clear();
    Index row = 0, longest = 0;
    for (const auto& d : demonstrations_) {
      expert_begin_.push_back(row);
      row += d.length();
      longest = std::max(longest, d.length());
    }
    // The draws of sample_expert_rows() vary in length with the demonstrations drawn: size the expert rows, their
    // costs and cached outputs once for the longest possible draw, so that no gradient step allocates.
    const Index m = config_.expert_trajectories_per_step;
    const Index most_expert_rows =
        m == 0 ? row : checked_expert_rows("SafeIL", m, longest, expert_rows_all_.cols());
    expert_row_count_ = m == 0 ? row : 0;
    if (m > 0) expert_rows_.resize(most_expert_rows, expert_rows_all_.cols());
    expert_costs_.resize(most_expert_rows);
    if (config_.learned_budget == LearnedBudget::expert_quantile) quantile_scratch_.resize(most_expert_rows);
    if constexpr (OutputCachingConstraint<Constraint>) {
      expert_outputs_.resize(most_expert_rows, Constraint::output_count());
      nominal_outputs_.resize(rows_per_epoch_, Constraint::output_count());
    }
    // A batch holds at most one trajectory per row.
    if constexpr (requires(const Constraint& c, Index n) { c.reserve(n, n); }) {
      constraint_->reserve(std::max(most_expert_rows, rows_per_epoch_), rows_per_epoch_);
    }
    collector_.emplace(env_, config_.collector_copies, root.split(2)());
    buffer_.configure(env_.observation_dim(), env_.action_dim(), env_.constraint_count(), rows_per_epoch_);
    sample_gen_ = root.split(3);
    lambda_gen_ = root.split(4);
    negative_gen_ = root.split(5);
    if (config_.negatives.rows > 0) {
      const Index w = expert_rows_all_.cols();
      negative_columns_ = w - (config_.constraint_input == ConstraintInput::state_action ? env_.action_dim() : 0);
      negatives_.resize(config_.negatives.rows, w);
      candidates_.resize(kNegativeChunk, w);
      candidate_products_.resize(std::min(expert_rows_all_.rows(), kExpertBlock), kNegativeChunk);
      nearest_.resize(kNegativeChunk);
      candidate_norms_.resize(kNegativeChunk);
      expert_norms_ = expert_rows_all_.leftCols(negative_columns_).rowwise().squaredNorm();
    }
    negative_count_ = 0;
    if constexpr (AveragableConstraint<Constraint>) {
      if (config_.constraint_average > 0.0) average_ = Vector::Zero(constraint_->parameters().size());
    }
    average_count_ = 0;
    environment_steps_ = 0;
    epoch_ = 0;
    history_.clear();
    history_.reserve(reserved_progress_lines(config_.total_steps, rows_per_epoch_));
  }

  [[nodiscard]] bool done() const noexcept { return learner_ && environment_steps_ >= config_.total_steps; }

  /// One epoch of Algorithm 1: collect N trajectories, then G gradient steps, each one inverse step of the
  /// constraint at lambda ~ U(0,1), the learned cost 1 - Gamma^lambda, the kappa update, and (within the trust
  /// region) one TASE pass. Returns the epoch's progress line.
  Progress step() {
    require(learner_.has_value(), "SafeIL::step called before init(seed)");
    require(!done(), "SafeIL::step called after the run finished");
    const auto start = std::chrono::steady_clock::now();
    buffer_.clear();
    collector_->collect(learner_->policy(), rows_per_epoch_, buffer_);
    environment_steps_ += rows_per_epoch_;
    const Index n = buffer_.size();
    constraint_rows(buffer_, config_.constraint_input, nominal_rows_, config_.constraint_columns);
    normalization_.apply(nominal_rows_);
    if (rewards_.size() != n) {
      rewards_.resize(n);
      costs_.resize(n);
    }
    if (config_.use_task_reward) {
      rewards_ = buffer_.rewards();
    } else {
      rewards_.setZero();
    }

    if (config_.negatives.rows > 0) draw_negatives();
    learner_->begin_epoch(buffer_);
    constraint_->snapshot();
    Progress p;
    bool constraint_stopped = false;
    // Whether nominal_outputs_ / expert_outputs_ hold the network's outputs on this epoch's rows for the
    // current parameters (OutputCachingConstraint).
    bool nominal_current = false, expert_current = false;
    for (Index g = 0; g < config_.gradient_steps; ++g) {
      const double lambda = draw_lambda();
      p.lambda = lambda;
      if (!constraint_stopped) {
        sample_expert_rows();
        expert_current = false;
        const auto stats = inverse_step(lambda);
        if (stats.early_stopped) {
          constraint_stopped = true;
        } else {
          ++p.constraint_updates;
          nominal_current = false;
        }
        p.expert_feasibility = stats.mean_expert_feasibility;
        p.nominal_feasibility = stats.mean_nominal_feasibility;
        if (negative_count_ > 0) p.negative_feasibility = stats.mean_negative_feasibility;
      }
      learned_cost(nominal_rows_, nominal_outputs_, nominal_current, lambda, costs_);
      p.learned_cost = costs_.mean();
      if (config_.learned_budget != LearnedBudget::absolute) {
        auto expert_costs = expert_costs_.head(expert_row_count_);
        learned_cost(expert_rows(), expert_outputs_, expert_current, lambda, expert_costs);
        const double mean = expert_costs.mean();
        const double q = config_.learned_budget == LearnedBudget::expert_quantile
                             ? quantile(expert_costs, config_.expert_quantile, quantile_scratch_)
                             : mean;
        p.expert_cost = q;
        apply_learned_budget(config_.learned_budget, mean, q, costs_);
      }
      const auto s = learner_->step(buffer_, rewards_, costs_);
      if (g == 0) p.entropy = s.entropy;
      p.kl = s.kl;
      p.kappa = s.kappa;
      p.damped_kappa = s.damped_kappa;
      if (s.policy_updated) ++p.policy_steps;
    }
    if (!held_out_.empty() && ((epoch_ + 1) % check_every_ == 0 || done())) held_out_check(p);
    if constexpr (AveragableConstraint<Constraint>) {
      const double epochs = static_cast<double>(config_.total_steps) / static_cast<double>(rows_per_epoch_);
      if (config_.constraint_average > 0.0 &&
          static_cast<double>(epoch_ + 1) > (1.0 - config_.constraint_average) * epochs) {
        const Vector& phi = constraint_->parameters();
        if (average_count_ == 0) average_ = phi;
        else average_ += (phi - average_) / static_cast<double>(average_count_ + 1);
        ++average_count_;
      }
    }
    record_epoch(p, ++epoch_, environment_steps_, config_.total_steps, collector_->finished_episodes(),
                 rows_per_epoch_, start);
    history_.push_back(p);
    return p;
  }

  /// Ends the run (no further step()). Returns the learning curve.
  const std::vector<Progress>& finish() {
    require(learner_.has_value(), "SafeIL::finish called before init(seed)");
    if constexpr (AveragableConstraint<Constraint>) {
      if (!finished_ && average_count_ > 0) {
        constraint_->parameters() = average_;
        constraint_->snapshot();
        // The last line's check describes what is handed on.
        if (!held_out_.empty() && !history_.empty()) held_out_check(history_.back());
      }
    }
    finished_ = true;
    return history_;
  }

  [[nodiscard]] Learner& learner() { return *checked(learner_); }
  [[nodiscard]] const Learner& learner() const { return *checked(learner_); }
  [[nodiscard]] const auto& policy() const { return checked(learner_)->policy(); }
  [[nodiscard]] Constraint& constraint() { return *checked(constraint_); }
  [[nodiscard]] const Constraint& constraint() const { return *checked(constraint_); }
  /// The map applied to constraint rows before the network (fitted on the demonstrations).
  [[nodiscard]] const RowNormalization& constraint_normalization() const noexcept { return normalization_; }
  [[nodiscard]] const SafeILConfig& config() const noexcept { return config_; }
  [[nodiscard]] const std::vector<Progress>& history() const noexcept { return history_; }
  [[nodiscard]] const RolloutBuffer& last_batch() const noexcept { return buffer_; }
  [[nodiscard]] std::int64_t environment_steps() const noexcept { return environment_steps_; }
  [[nodiscard]] bool finished() const noexcept { return finished_; }
  /// The epochs whose constraints finish() averages (SafeILConfig::constraint_average), so far.
  [[nodiscard]] Index averaged_epochs() const noexcept { return average_count_; }
  /// This epoch's negative rows (SafeILConfig::negatives), in the normalised space of the constraint's input:
  /// fewer than negatives.rows when the draws ran out (none before the first step()).
  [[nodiscard]] auto negative_rows() const { return negatives_.topRows(negative_count_); }

 private:
  template <class T>
  static T* checked(std::optional<T>& o) {
    require(o.has_value(), "SafeIL: call init(seed) first");
    return &*o;
  }
  template <class T>
  static const T* checked(const std::optional<T>& o) {
    require(o.has_value(), "SafeIL: call init(seed) first");
    return &*o;
  }

  // The held-out check of set_held_out_demonstrations on the current constraint, into p.
  void held_out_check(Progress& p) {
    constraint_->cost(expert_rows_all_, check_risk_level_, training_costs_);
    constraint_->cost(held_out_rows_, check_risk_level_, held_out_costs_);
    p.training_demo_cost = training_costs_.mean();
    p.held_out_demo_cost = held_out_costs_.mean();
    p.training_demo_saturated = saturated_fraction(training_costs_);
    p.held_out_demo_saturated = saturated_fraction(held_out_costs_);
  }

  // 1 - Gamma^lambda on `rows` into `out`; with an OutputCachingConstraint through the first rows.rows() rows of
  // `outputs` (grown, never shrunk), recomputed only when `current` is false (then set).
  void learned_cost(MatrixCRef rows, Matrix& outputs, bool& current, double lambda, VectorRef out) {
    if constexpr (OutputCachingConstraint<Constraint>) {
      const Index n = rows.rows();
      if (!current) {
        if (outputs.rows() < n) outputs.resize(n, Constraint::output_count());
        constraint_->network_outputs(rows, outputs.topRows(n));
        current = true;
      }
      constraint_->cost_from_outputs(outputs.topRows(n), lambda, out);
    } else {
      constraint_->cost(rows, lambda, out);
    }
  }

  auto inverse_step(double lambda) {
    if constexpr (NegativeRowConstraint<Constraint>) {
      if (negative_count_ > 0) {
        return constraint_->inverse_step(expert_rows(), nominal_rows_, buffer_.trajectories(), lambda,
                                         negatives_.topRows(negative_count_), config_.negatives.weight);
      }
    }
    return constraint_->inverse_step(expert_rows(), nominal_rows_, buffer_.trajectories(), lambda);
  }

  // The expert rows of the current inverse step: every demonstration, or the draw of sample_expert_rows().
  [[nodiscard]] MatrixCRef expert_rows() const {
    if (config_.expert_trajectories_per_step == 0) return expert_rows_all_;
    return expert_rows_.topRows(expert_row_count_);
  }

  // NegativeRowsConfig: candidates in chunks of kNegativeChunk; the distances to the expert rows come from
  // |e|^2 - 2 e.c + |c|^2 (products with blocks of the expert rows) into buffers sized in init().
  void draw_negatives() {
    const auto& cfg = config_.negatives;
    const Index ne = expert_rows_all_.rows(), ow = negative_columns_;
    const double r2 = cfg.radius * cfg.radius;
    Index have = 0, draws = 0;
    while (have < cfg.rows && draws < 50 * cfg.rows) {
      for (Index i = 0; i < kNegativeChunk; ++i) {
        const auto src = static_cast<Index>(negative_gen_.uniform_index(static_cast<std::uint64_t>(ne)));
        candidates_.row(i) = expert_rows_all_.row(src);
        for (Index j = 0; j < ow; ++j) candidates_(i, j) += cfg.sigma * negative_gen_.normal();
      }
      draws += kNegativeChunk;
      // min over the expert rows of |e|^2 - 2 e.c, in blocks of kExpertBlock rows (a bounded buffer).
      nearest_.setConstant(std::numeric_limits<double>::infinity());
      for (Index b = 0; b < ne; b += kExpertBlock) {
        const Index m = std::min(kExpertBlock, ne - b);
        auto products = candidate_products_.topRows(m);
        products.noalias() = expert_rows_all_.block(b, 0, m, ow) * candidates_.leftCols(ow).transpose();
        for (Index i = 0; i < kNegativeChunk; ++i) {
          nearest_(i) = std::min(nearest_(i), (expert_norms_.segment(b, m) - 2.0 * products.col(i)).minCoeff());
        }
      }
      candidate_norms_ = candidates_.leftCols(ow).rowwise().squaredNorm();
      for (Index i = 0; i < kNegativeChunk && have < cfg.rows; ++i) {
        if (nearest_(i) + candidate_norms_(i) > r2) negatives_.row(have++) = candidates_.row(i);
      }
    }
    negative_count_ = have;
  }

  // lambda ~ U(0, 1], the domain of the CVaR kernel (1 - U[0,1) never returns 0).
  double draw_lambda() { return 1.0 - lambda_gen_.uniform(); }

  void sample_expert_rows() {
    const Index m = config_.expert_trajectories_per_step;
    const auto count = static_cast<Index>(demonstrations_.size());
    if (m == 0) return;  // expert_rows() is every demonstration
    picks_.resize(static_cast<std::size_t>(m));
    Index rows = 0;
    for (auto& pick : picks_) {
      pick = static_cast<Index>(sample_gen_.uniform_index(static_cast<std::uint64_t>(count)));
      rows += demonstrations_[static_cast<std::size_t>(pick)].length();
    }
    expert_row_count_ = rows;  // at most m times the longest demonstration, the rows init() sized
    Index row = 0;
    for (Index pick : picks_) {
      const Index len = demonstrations_[static_cast<std::size_t>(pick)].length();
      expert_rows_.middleRows(row, len) = expert_rows_all_.middleRows(expert_begin_[static_cast<std::size_t>(pick)], len);
      row += len;
    }
  }

  Env env_;
  std::vector<Trajectory> demonstrations_, held_out_;
  SafeILConfig config_;
  Estimator estimator_;
  std::optional<Learner> learner_;
  std::optional<Constraint> constraint_;
  std::optional<rl::RolloutCollector<Env>> collector_;
  RolloutBuffer buffer_;
  RowNormalization normalization_;
  Matrix expert_rows_all_, expert_rows_, nominal_rows_, held_out_rows_, nominal_outputs_, expert_outputs_;
  std::vector<Index> expert_begin_, picks_;
  Vector rewards_, costs_, expert_costs_, quantile_scratch_, training_costs_, held_out_costs_;
  Index expert_row_count_ = 0;
  double check_risk_level_ = 0.5;
  Index check_every_ = 1;
  Generator sample_gen_{0}, lambda_gen_{0}, negative_gen_{0};
  static constexpr Index kNegativeChunk = 64;
  static constexpr Index kExpertBlock = 4096;
  Matrix negatives_, candidates_, candidate_products_;
  Vector candidate_norms_, expert_norms_, nearest_, average_;
  Index negative_columns_ = 0, negative_count_ = 0, average_count_ = 0;
  Index rows_per_epoch_ = 0;
  std::int64_t environment_steps_ = 0;
  Index epoch_ = 0;
  bool finished_ = false;
  std::vector<Progress> history_;
};

}  // namespace dial::algorithms
