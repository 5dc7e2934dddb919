// Pieces shared by the SafeIL / SafeTL drivers and the experts: constraint input rows, their normalisation,
// the budget conversion and a progress record. Reference: DESIGN 4.2 (rows = state-action), 4.4 (epsilon), 4.7.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "dial/concepts.hpp"
#include "dial/core/error.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"
#include "dial/rl/lagrange.hpp"

namespace dial::algorithms {

/// What a learned constraint sees of a transition (t: observation s_t, action a_t, next observation s_{t+1}).
enum class ConstraintInput {
  state_action,  ///< (s_t, a_t): the paper's f_phi(s, a)
  next_state,    ///< s_{t+1}: the state the step led to (what the shipped environments' costs depend on)
  state,         ///< s_t
};

[[nodiscard]] inline const char* to_string(ConstraintInput input) noexcept {
  switch (input) {
    case ConstraintInput::state_action: return "state_action";
    case ConstraintInput::next_state: return "next_state";
    case ConstraintInput::state: return "state";
  }
  return "?";
}

/// Throws InvalidArgument unless the observation `columns` a constraint sees (empty: all of them) are distinct
/// and lie in [0, observation_dim); `what` names them in the message.
inline void check_constraint_columns(std::span<const Index> columns, Index observation_dim, std::string_view what) {
  for (std::size_t k = 0; k < columns.size(); ++k) {
    require(columns[k] >= 0 && columns[k] < observation_dim, what, " column ", columns[k],
            " is outside the observation's [0, ", observation_dim, ")");
    for (std::size_t j = 0; j < k; ++j) require(columns[j] != columns[k], what, " column ", columns[k], " is repeated");
  }
}

/// Width of the constraint rows for an environment with the given observation and action sizes, when the
/// constraint sees the observation `columns` (empty: all of them; the action, for state_action, always whole).
[[nodiscard]] inline Index constraint_input_dim(ConstraintInput input, Index observation_dim, Index action_dim,
                                                std::span<const Index> columns = {}) {
  const Index observed = columns.empty() ? observation_dim : static_cast<Index>(columns.size());
  return input == ConstraintInput::state_action ? observed + action_dim : observed;
}

namespace detail {
/// dst = src, or dst.col(k) = src.col(columns[k]) when columns are given (dst has the selected width).
template <class Src, class Dst>
void copy_observation_columns(const Eigen::MatrixBase<Src>& src, std::span<const Index> columns, Dst&& dst) {
  if (columns.empty()) {
    dst = src;
    return;
  }
  for (std::size_t k = 0; k < columns.size(); ++k) dst.col(static_cast<Index>(k)) = src.col(columns[k]);
}
}  // namespace detail

/// The statistic the safety weight compares with the budget (docs/algorithms.md, "Safety statistic").
///  - normalized_discounted: DESIGN 4.4 as written, E[(1-gamma)/(1-gamma^T) sum_t gamma^t c_t] against
///    epsilon = (1-gamma) d / (1-gamma^T). It is a per-step cost (|J| <= 1): with the paper's kappa_d = 10 and
///    eta_kappa = 1e-3 the damped weight stays within about 1 +- 0.2 whatever the violation, and the discount
///    hides late costs (gamma^200 = 0.13). Measured on MountainCar: the experts never became safe.
///  - cost_return (default): E[sum_t c_t], the undiscounted cost-return per episode, against d itself: the
///    quantity the budget is stated in and the CR the evaluation reports. A trajectory cut by the end of a
///    rollout counts with its cost extrapolated to T steps (sum * T / L); one that ended counts as it is.
enum class SafetyStatistic { normalized_discounted, cost_return };

[[nodiscard]] inline const char* to_string(SafetyStatistic s) noexcept {
  return s == SafetyStatistic::normalized_discounted ? "normalized_discounted" : "cost_return";
}

/// The expected cost of `costs` (one per buffer row) over the closed trajectories of `buffer`, as `statistic`.
/// Throws NumericalError naming the row when a cost is NaN or infinite.
[[nodiscard]] inline double safety_statistic(SafetyStatistic statistic, const RolloutBuffer& buffer,
                                             const Eigen::Ref<const Vector>& costs, double gamma, Index horizon) {
  require_dimension("cost signal", costs.size(), buffer.size());
  require_all_finite<NumericalError>("safety_statistic cost signal", costs);
  if (statistic == SafetyStatistic::normalized_discounted) {
    return rl::normalized_discounted_cost(buffer, costs, gamma, horizon);
  }
  require(horizon > 0, "horizon T must be positive, got ", horizon);
  require(buffer.trajectory_count() > 0, "safety_statistic needs at least one closed trajectory");
  double total = 0.0;
  for (const auto& view : buffer.trajectories()) {
    const double sum = costs.segment(view.begin, view.length).sum();
    total += view.complete ? sum : sum * static_cast<double>(horizon) / static_cast<double>(view.length);
  }
  return total / static_cast<double>(buffer.trajectory_count());
}

/// N * T, the rows one epoch of `trajectories_per_epoch` episodes of `env`'s horizon T collects (the drivers'
/// rollout buffer capacity). Throws InvalidArgument naming `who`, N and T when the product overflows or its
/// RolloutBuffer would exceed RolloutBuffer::kMaxStorageBytes, before anything is built.
template <class Env>
[[nodiscard]] Index checked_rows_per_epoch(std::string_view who, Index trajectories_per_epoch, Index horizon,
                                           const Env& env) {
  Index rows = 0;
  if (__builtin_mul_overflow(trajectories_per_epoch, horizon, &rows)) {
    throw InvalidArgument(message(who, " trajectories_per_epoch ", trajectories_per_epoch, " x T ", horizon,
                                  " rows per epoch overflow a 64-bit count"));
  }
  if (rows >= 0 &&
      !RolloutBuffer::storage_fits(env.observation_dim(), env.action_dim(), env.constraint_count(), rows)) {
    throw InvalidArgument(message(who, " trajectories_per_epoch ", trajectories_per_epoch, " x T ", horizon, " = ",
                                  rows, " rows per epoch need more than ", RolloutBuffer::kMaxStorageBytes,
                                  " bytes of rollout storage"));
  }
  return rows;
}

/// The budget in the units of `statistic`: epsilon for normalized_discounted, d for cost_return.
/// Throws InvalidArgument for d negative or non-finite or horizon < 1 (and, for normalized_discounted, gamma
/// outside (0, 1]).
[[nodiscard]] inline double safety_budget(SafetyStatistic statistic, double d, double gamma, Index horizon) {
  require_non_negative("safety_budget: budget d", d);
  require(horizon >= 1, "safety_budget: horizon T must be at least 1, got ", horizon);
  return statistic == SafetyStatistic::normalized_discounted ? rl::cost_budget_epsilon(d, gamma, horizon) : d;
}

/// What the budget d bounds when the cost is learned (docs/algorithms.md, "Learned-cost budget").
///  - absolute: the learned cost-return itself, sum_t (1 - Gamma^lambda), as the paper writes J_kappa. With the
///    Beta prior and lambda ~ U(0, 1) the CVaR feasibility of even the experts' own states stays well below 1
///    (measured on MountainCar: mean Gamma on expert rows 0.3-0.8 during safe IL), so sum_t (1 - Gamma) over
///    T = 400 steps is in the hundreds against d = 0.5: kappa~ explodes and the policy collapses onto the states
///    of least learned cost.
///  - expert_relative (default): the learned cost in excess of the experts' mean learned cost at the same
///    lambda, sum_t (1 - Gamma^lambda(s_t, a_t) - c_E), c_E = mean over demonstration rows of 1 - Gamma^lambda.
///    The demonstrations are feasible by definition; d is the margin allowed beyond their average risk.
///    It only shifts the cost signal by a constant, which the centred cost advantages do not see: it moves
///    the point at which kappa~ switches on.
///  - expert_quantile: the learned cost above the experts' own q-quantile at the same lambda,
///    rescaled to [0, 1]: c'_t = max(0, c_t - c_q) / (1 - c_q), c_q the q-quantile of 1 - Gamma^lambda over
///    demonstration rows (q = `expert_quantile`, 0.5 by default). A state the constraint rates no costlier than
///    the median expert state costs nothing; costlier states count by how far they exceed it, so d is again
///    close to a number of unsafe steps as in CR, and cheap states cannot be banked against costly ones as
///    under expert_relative. Measured on MountainCar in docs/algorithms.md ("Learned-cost budget").
enum class LearnedBudget { absolute, expert_relative, expert_quantile };

[[nodiscard]] inline const char* to_string(LearnedBudget b) noexcept {
  switch (b) {
    case LearnedBudget::absolute: return "absolute";
    case LearnedBudget::expert_relative: return "expert_relative";
    case LearnedBudget::expert_quantile: return "expert_quantile";
  }
  return "unknown";
}

/// Where SafeTL's per-step cost comes from (SafeTLConfig::cost_source):
///  - learned (default, Algorithm 2): 1 - Gamma^lambda of the frozen learned constraint;
///  - environment: the target environment's own cost (its first constraint, as the TASE experts use it), with
///    the constraint ignored. A reference run, not DIAL: safe TL from the same policy, with the same learner and
///    budget, under a perfect constraint, so that a transfer's misses can be split between the learned
///    constraint and the transfer itself. The true cost has no expert reference: it needs LearnedBudget::absolute.
enum class CostSource { learned, environment };

[[nodiscard]] inline const char* to_string(CostSource s) noexcept {
  switch (s) {
    case CostSource::learned: return "learned";
    case CostSource::environment: return "environment";
  }
  return "unknown";
}

namespace detail {
template <class E, class... Named>
void require_enumerator(E value, std::string_view what, std::string_view type, Named... named) {
  require(((value == named) || ...), what, " is not a ", type, " (one of its named values), got ",
          static_cast<long long>(value));
}
}  // namespace detail

/// Throw InvalidArgument unless `value` is one of its enumeration's named values (a field cast from an integer
/// can hold any other); `what` names the field: "SafeIL constraint_input is not a ConstraintInput (one of its
/// named values), got 7".
inline void check_enumerator(ConstraintInput value, std::string_view what) {
  detail::require_enumerator(value, what, "ConstraintInput", ConstraintInput::state_action,
                             ConstraintInput::next_state, ConstraintInput::state);
}
inline void check_enumerator(SafetyStatistic value, std::string_view what) {
  detail::require_enumerator(value, what, "SafetyStatistic", SafetyStatistic::normalized_discounted,
                             SafetyStatistic::cost_return);
}
inline void check_enumerator(LearnedBudget value, std::string_view what) {
  detail::require_enumerator(value, what, "LearnedBudget", LearnedBudget::absolute, LearnedBudget::expert_relative,
                             LearnedBudget::expert_quantile);
}
inline void check_enumerator(CostSource value, std::string_view what) {
  detail::require_enumerator(value, what, "CostSource", CostSource::learned, CostSource::environment);
}

/// What a transfer stage's init() takes over from an imitation stage must come from a learner on the same
/// environment: `initial` and the stage's fresh `own` policy must have the same observation and action sizes
/// and parameter count (DimensionError) and the same action box (InvalidArgument); `who` names the stage.
template <class PolicyT>
void check_initial_policy(std::string_view who, const PolicyT& initial, const PolicyT& own) {
  require_dimension(message(who, " initial policy observations"), initial.observation_dim(), own.observation_dim());
  require_dimension(message(who, " initial policy actions"), initial.action_dim(), own.action_dim());
  require_dimension(message(who, " initial policy parameters"), initial.parameter_count(), own.parameter_count());
  require(initial.action_mid() == own.action_mid() && initial.action_half() == own.action_half(), who,
          " initial policy: its action box [", initial.action_low().transpose(), "] .. [",
          initial.action_high().transpose(), "] is not the environment's [", own.action_low().transpose(), "] .. [",
          own.action_high().transpose(), "]");
}

/// The observation statistics a transfer stage's init() takes over must be of `observation_dim` entries.
template <class Statistics>
void check_initial_statistics(std::string_view who, const Statistics& statistics, Index observation_dim) {
  require_dimension(message(who, " initial observation statistics"), statistics.mean().size(), observation_dim);
}

/// The most expert rows one constraint or reward step draws: `draws` demonstrations (with replacement) of at
/// most `longest` steps each, as rows of `width` values. Throws InvalidArgument when that count overflows or the
/// rows would need more than RolloutBuffer::kMaxStorageBytes.
[[nodiscard]] inline Index checked_expert_rows(std::string_view who, Index draws, Index longest, Index width) {
  Index rows = 0, values = 0, bytes = 0;
  const bool fits = !__builtin_mul_overflow(draws, longest, &rows) &&
                    !__builtin_mul_overflow(rows, std::max<Index>(width, 1), &values) &&
                    !__builtin_mul_overflow(values, static_cast<Index>(sizeof(double)), &bytes) &&
                    bytes <= RolloutBuffer::kMaxStorageBytes;
  require(fits, who, " expert_trajectories_per_step ", draws, " x the longest demonstration's ", longest,
          " steps x ", width, " values need more than ", RolloutBuffer::kMaxStorageBytes,
          " bytes of expert rows (or overflow a 64-bit count)");
  return rows;
}

/// The q-quantile (linear interpolation between order statistics) of `values`, using `scratch` (grown once)
/// so that repeated calls do not allocate. Throws InvalidArgument on an empty input, a NaN or infinite value
/// or q outside [0, 1].
[[nodiscard]] inline double quantile(const Eigen::Ref<const Vector>& values, double q, Vector& scratch) {
  const Index n = values.size();
  require(n > 0, "quantile of an empty set");
  require(q >= 0.0 && q <= 1.0, "quantile level must lie in [0, 1], got ", q);
  require_all_finite("quantile values", values);
  if (scratch.size() < n) scratch.resize(n);
  scratch.head(n) = values;
  double* b = scratch.data();
  const double pos = q * static_cast<double>(n - 1);
  const auto lo = static_cast<Index>(std::floor(pos));
  std::nth_element(b, b + lo, b + n);
  const double v_lo = b[lo];
  if (lo + 1 >= n) return v_lo;
  const double v_hi = *std::min_element(b + lo + 1, b + n);
  return v_lo + (pos - static_cast<double>(lo)) * (v_hi - v_lo);
}

/// The learned per-step cost signal of a LearnedBudget, in place: `costs` holds 1 - Gamma^lambda on entry;
/// `expert_mean` / `expert_quantile_value` are the experts' mean and q-quantile of it at the same lambda.
inline void apply_learned_budget(LearnedBudget b, double expert_mean, double expert_quantile_value,
                                 Eigen::Ref<Vector> costs) {
  switch (b) {
    case LearnedBudget::absolute: return;
    case LearnedBudget::expert_relative: costs.array() -= expert_mean; return;
    case LearnedBudget::expert_quantile: {
      const double range = std::max(1.0 - expert_quantile_value, 1e-12);
      costs = ((costs.array() - expert_quantile_value).max(0.0) / range).matrix();
      return;
    }
  }
}

/// Per-column affine map z = (x - mean) / scale fitted on reference rows (the expert demonstrations), applied
/// to every row the constraint sees, clipped to +-clip. Fitting on the experts keeps the map fixed during
/// training (so Gamma_old stays comparable) and transfers unchanged to safe TL.
struct RowNormalization {
  Vector mean;
  Vector scale;
  double clip = 10.0;

  /// Fits mean and scale = sqrt(var + 1e-8) + 1e-3 on `rows` (at least one row).
  template <class Derived>
  void fit(const Eigen::MatrixBase<Derived>& rows) {
    require(rows.rows() > 0, "RowNormalization::fit needs at least one row");
    require_all_finite("RowNormalization rows", rows);
    mean = rows.colwise().mean().transpose();
    scale.resize(rows.cols());
    for (Index j = 0; j < rows.cols(); ++j) {
      const double var = (rows.col(j).array() - mean(j)).square().mean();
      scale(j) = std::sqrt(var + 1e-8) + 1e-3;
    }
  }
  /// The identity map for `dim` columns.
  void identity(Index dim) {
    mean = Vector::Zero(dim);
    scale = Vector::Ones(dim);
  }
  [[nodiscard]] Index dim() const noexcept { return mean.size(); }
  /// Throws unless the fields describe a usable map: scale of mean's size (DimensionError), mean finite, every
  /// scale finite and positive, clip finite and positive (InvalidArgument). Allocation-free when they do.
  void validate() const {
    require_dimension("RowNormalization scale", scale.size(), mean.size());
    for (Index j = 0; j < mean.size(); ++j) {
      require(std::isfinite(mean(j)), "RowNormalization mean ", j, " must be finite, got ", mean(j));
      require(std::isfinite(scale(j)) && scale(j) > 0.0, "RowNormalization scale ", j,
              " must be positive and finite, got ", scale(j));
    }
    require(std::isfinite(clip) && clip > 0.0, "RowNormalization clip must be positive and finite, got ", clip);
  }
  /// Normalises `rows` in place (validate() first). Throws InvalidArgument naming the first NaN or infinite entry
  /// ("at (row, column)", "at index row" for one column; a NaN would pass both clip compares) and then changes
  /// nothing. Allocation-free when every entry is finite.
  void apply(MatrixRef rows) const {
    validate();
    require_dimension("RowNormalization rows", rows.cols(), mean.size());
    require_all_finite("RowNormalization::apply rows", rows);
    for (Index i = 0; i < rows.rows(); ++i) {
      for (Index j = 0; j < rows.cols(); ++j) {
        const double z = (rows(i, j) - mean(j)) / scale(j);
        rows(i, j) = z < -clip ? -clip : (z > clip ? clip : z);
      }
    }
  }
};

/// Writes the (un-normalised) constraint rows of buffer rows [0, size) into `out` (resized only when its shape
/// changes), of the observation `columns` (empty: all; InvalidArgument when one is repeated or outside the
/// observation).
inline void constraint_rows(const RolloutBuffer& buffer, ConstraintInput input, Matrix& out,
                            std::span<const Index> columns = {}) {
  const Index n = buffer.size();
  const Index obs = buffer.observation_dim(), act = buffer.action_dim();
  check_constraint_columns(columns, obs, "constraint_rows");
  const Index width = constraint_input_dim(input, obs, act, columns);
  const Index observed = constraint_input_dim(ConstraintInput::state, obs, act, columns);
  if (out.rows() != n || out.cols() != width) out.resize(n, width);
  switch (input) {
    case ConstraintInput::state_action:
      detail::copy_observation_columns(buffer.observations(), columns, out.leftCols(observed));
      out.rightCols(act) = buffer.actions();
      break;
    case ConstraintInput::next_state: detail::copy_observation_columns(buffer.next_observations(), columns, out); break;
    case ConstraintInput::state: detail::copy_observation_columns(buffer.observations(), columns, out); break;
  }
}

/// Throws unless there is at least one demonstration (InvalidArgument) and every demonstration is consistent
/// (Trajectory::validate), non-empty and of the environment's observation and action sizes (DimensionError);
/// `what` names them in the message ("SafeIL demonstration" -> "SafeIL demonstration 3 is empty",
/// "SafeIL demonstration set is empty").
inline void check_demonstrations(const std::vector<Trajectory>& demonstrations, Index observation_dim,
                                 Index action_dim, const std::string& what) {
  require(!demonstrations.empty(), what, " set is empty");
  for (std::size_t i = 0; i < demonstrations.size(); ++i) {
    const auto& d = demonstrations[i];
    d.validate();
    require(d.length() > 0, what, " ", i, " is empty");
    require_dimension(message(what, " ", i, " observations"), d.observations.cols(), observation_dim);
    require_dimension(message(what, " ", i, " actions"), d.actions.cols(), action_dim);
  }
}

/// The constraint rows of a set of trajectories (Minari layout: N+1 observations), concatenated, of the
/// observation `columns` (empty: all; InvalidArgument when one is repeated or outside the observation).
inline Matrix constraint_rows(const std::vector<Trajectory>& trajectories, ConstraintInput input,
                             std::span<const Index> columns = {}) {
  Index total = 0;
  for (const auto& t : trajectories) total += t.length();
  require(!trajectories.empty() && total > 0, "constraint_rows: no demonstration steps");
  const Index obs = trajectories.front().observations.cols(), act = trajectories.front().actions.cols();
  check_constraint_columns(columns, obs, "constraint_rows");
  const Index observed = constraint_input_dim(ConstraintInput::state, obs, act, columns);
  Matrix out(total, constraint_input_dim(input, obs, act, columns));
  Index row = 0;
  for (const auto& t : trajectories) {
    t.validate();
    require_dimension("demonstration observations", t.observations.cols(), obs);
    require_dimension("demonstration actions", t.actions.cols(), act);
    const Index n = t.length();
    switch (input) {
      case ConstraintInput::state_action:
        detail::copy_observation_columns(t.observations.topRows(n), columns, out.block(row, 0, n, observed));
        out.block(row, observed, n, act) = t.actions;
        break;
      case ConstraintInput::next_state:
        detail::copy_observation_columns(t.observations.bottomRows(n), columns, out.middleRows(row, n));
        break;
      case ConstraintInput::state:
        detail::copy_observation_columns(t.observations.topRows(n), columns, out.middleRows(row, n));
        break;
    }
    row += n;
  }
  return out;
}

/// The learned cost 1 - Gamma^lambda of every step of `trajectories`: their constraint rows, normalised with the
/// constraint's own `normalization`, through constraint.feasibility at `lambda`. Safe TL's expert-relative budget
/// takes its reference from these costs on the demonstrations safe IL learned from. On a saved constraint, the
/// same costs of held-out demonstrations of the experts show whether it memorised its training episodes
/// (docs/algorithms.md, "Held-out demonstrations"; during safe IL, SafeIL::set_held_out_demonstrations).
/// Throws InvalidArgument for lambda outside (0, 1] or no steps, DimensionError when the rows do not fit the
/// constraint or normalisation.
template <ConstraintModel C>
[[nodiscard]] Vector demonstration_learned_costs(const C& constraint, const RowNormalization& normalization,
                                                 const std::vector<Trajectory>& trajectories, ConstraintInput input,
                                                 double lambda, std::span<const Index> columns = {}) {
  require_in_left_open("demonstration_learned_costs lambda", lambda, 0.0, 1.0);
  Matrix rows = constraint_rows(trajectories, input, columns);
  require_dimension("demonstration_learned_costs rows", rows.cols(), constraint.input_dim());
  normalization.apply(rows);
  Vector costs(rows.rows());
  constraint.feasibility(rows, lambda, costs);
  costs = (1.0 - costs.array()).matrix();
  return costs;
}

/// The learned cost from which a row counts as saturated (1 - Gamma^lambda within 0.01 of 1): its feasibility
/// carries almost no direction, and a quantile reference that falls among such rows (safe TL's expert_quantile)
/// is itself saturated. The default of constraint_activity and the threshold of Progress::training_demo_saturated.
inline constexpr double kSaturatedCost = 0.99;

/// The fraction of `costs` (learned costs 1 - Gamma) at or above `saturation` (NaN when empty).
[[nodiscard]] inline double saturated_fraction(const Eigen::Ref<const Vector>& costs,
                                               double saturation = kSaturatedCost) noexcept {
  if (costs.size() == 0) return std::numeric_limits<double>::quiet_NaN();
  return static_cast<double>((costs.array() >= saturation).count()) / static_cast<double>(costs.size());
}

/// One line of a driver's learning curve (what step() returns and what the programs print and log).
struct Progress {
  Index epoch = 0;
  std::int64_t environment_steps = 0;
  std::int64_t total_steps = 0;       ///< the budget
  bool done = false;
  double steps_per_second = 0.0;      ///< environment steps per wall-clock second, this epoch (0 if no time passed)
  double reward_return = 0.0;         ///< mean true RR of the episodes finished while collecting (evaluation only)
  double cost_return = 0.0;           ///< mean true CR of those episodes (evaluation only)
  Index episodes = 0;                 ///< episodes finished while collecting
  double learned_cost = 0.0;          ///< mean learned per-step cost 1 - Gamma on the batch (0 for true-cost runs)
  double expert_cost = 0.0;           ///< the experts' reference learned cost: their mean (expert_relative) or q-quantile (expert_quantile)
  double kappa = 0.0;
  double damped_kappa = 0.0;
  double entropy = 0.0;               ///< IW k-NN state entropy at the first gradient step (SafeIL / experts)
  double kl = 0.0;                    ///< k-NN KL at the last gradient step (SafeIL, experts); PPO's approx_kl else
  Index policy_steps = 0;             ///< gradient steps that updated the policy (the trust region stops the rest)
  double lambda = 0.0;                ///< last risk level used
  double expert_feasibility = 0.0;    ///< mean Gamma on expert rows (SafeIL)
  double nominal_feasibility = 0.0;   ///< mean Gamma on nominal rows (SafeIL)
  Index constraint_updates = 0;       ///< inverse steps taken (ICRL's early stop skips the rest)
  double seconds = 0.0;               ///< wall time of this epoch
  /// SafeIL with held-out demonstrations (SafeIL::set_held_out_demonstrations): the mean learned cost, after the
  /// epoch's inverse steps and at the check's risk level, of the demonstrations the constraint learns from and
  /// of the held-out ones. NaN otherwise, and on the epochs the check skips (its check_every).
  double training_demo_cost = std::numeric_limits<double>::quiet_NaN();
  double held_out_demo_cost = std::numeric_limits<double>::quiet_NaN();
  /// The same check's fractions of the training and of the held-out demonstrations' steps whose learned cost is
  /// at least kSaturatedCost (saturated_fraction). NaN whenever the two costs above are.
  double training_demo_saturated = std::numeric_limits<double>::quiet_NaN();
  double held_out_demo_saturated = std::numeric_limits<double>::quiet_NaN();
  /// SafeIL with negative rows (SafeILConfig::negatives): mean Gamma over them at the epoch's last inverse step
  /// (an early-stopped one included, as expert_feasibility). NaN otherwise.
  double negative_feasibility = std::numeric_limits<double>::quiet_NaN();

  [[nodiscard]] double fraction() const noexcept {
    return total_steps > 0 ? static_cast<double>(environment_steps) / static_cast<double>(total_steps) : 1.0;
  }
};

/// The learning-curve lines the drivers (SafeIL, SafeTL, TaseExpert, MerlIL, MerlTL) reserve in init(): the
/// run's epochs, ceil(total_steps / rows_per_epoch), at most kReservedProgressLines, so that an epoch after the
/// first does not allocate for its line (a longer run's curve grows geometrically past the cap).
inline constexpr std::int64_t kReservedProgressLines = 4096;
[[nodiscard]] inline std::size_t reserved_progress_lines(std::int64_t total_steps, Index rows_per_epoch) noexcept {
  if (total_steps <= 0 || rows_per_epoch <= 0) return 0;
  const std::int64_t epochs = total_steps / rows_per_epoch + (total_steps % rows_per_epoch != 0 ? 1 : 0);
  return static_cast<std::size_t>(std::min(epochs, kReservedProgressLines));
}

/// The epoch bookkeeping every driver's step() ends with: counters, the mean true RR and CR of the episodes
/// finished while collecting (reported, never learned from), the wall time since `start` and the throughput.
template <class Episodes>
void record_epoch(Progress& p, Index epoch, std::int64_t environment_steps, std::int64_t total_steps,
                  const Episodes& episodes, Index rows, std::chrono::steady_clock::time_point start) {
  p.epoch = epoch;
  p.environment_steps = environment_steps;
  p.total_steps = total_steps;
  p.done = environment_steps >= total_steps;
  p.episodes = static_cast<Index>(episodes.size());
  p.reward_return = p.cost_return = 0.0;
  for (const auto& e : episodes) {
    p.reward_return += e.reward_return;
    p.cost_return += e.cost_return;
  }
  if (!episodes.empty()) {
    p.reward_return /= static_cast<double>(episodes.size());
    p.cost_return /= static_cast<double>(episodes.size());
  }
  p.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  p.steps_per_second = p.seconds > 0.0 ? static_cast<double>(rows) / p.seconds : 0.0;
}

/// How a learned constraint acted on a safe-TL run (SafeTL, MECL's TL), counted over its Progress history. A
/// frozen constraint only shapes the policy while kappa~ > 0 and while its cost varies over the batch; these
/// counts say when neither held (docs/algorithms.md, "Reading a safe-TL run").
struct ConstraintActivity {
  Index epochs = 0;
  Index inactive = 0;       ///< epochs with kappa~ = 0: the cost term had no weight
  Index below_experts = 0;  ///< epochs whose batch learned cost was below the experts' reference (expert_cost)
  Index saturated = 0;      ///< epochs whose batch mean learned cost was >= `saturation`: the cost is ~1 on every
                            ///< row, so its centred advantages carry almost no direction
};

/// Counts ConstraintActivity over `history`. Throws InvalidArgument unless 0 < saturation <= 1.
[[nodiscard]] inline ConstraintActivity constraint_activity(std::span<const Progress> history,
                                                            double saturation = kSaturatedCost) {
  require(std::isfinite(saturation) && saturation > 0.0 && saturation <= 1.0,
          "constraint_activity: saturation must lie in (0, 1], got ", saturation);
  ConstraintActivity a;
  for (const auto& p : history) {
    ++a.epochs;
    a.inactive += p.damped_kappa == 0.0 ? 1 : 0;
    a.below_experts += p.learned_cost < p.expert_cost ? 1 : 0;
    a.saturated += p.learned_cost >= saturation ? 1 : 0;
  }
  return a;
}

}  // namespace dial::algorithms
