// The ICRL inverse update shared by the learned constraint models: per-trajectory importance weights in log space,
// the early-stop KL estimates, and one network-backed model base (feasibility, gradients, Adam step, snapshot).
// Reference: paper Eq. 4 and Eq. 7 (importance-weighted constraint update); Malik et al. 2021 (ICRL); DESIGN 4.2.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/tiling.hpp"
#include "dial/core/types.hpp"
#include "dial/nn/adam.hpp"
#include "dial/nn/gaussian_policy.hpp"
#include "dial/nn/mlp.hpp"
#include "dial/nn/serialization.hpp"

namespace dial::constraint {

/// What one inverse step measured, all at the parameters *before* its Adam step (the values whose gradient the
/// step followed). "loss" is the minimised quantity: -(expert term - nominal term) + regulariser (- the negative
/// rows' weighted term, when the step has them).
struct InverseStepStats {
  double loss = 0.0;
  /// (1 / N_E) sum over expert rows of log clip(Gamma).
  double expert_log_feasibility = 0.0;
  /// (1 / N) sum over nominal rows of w_row log clip(Gamma): the importance-weighted term of the loss.
  double nominal_log_feasibility = 0.0;
  /// Mean KL(Beta(alpha) || prior) over expert and nominal rows (0 for models without a Beta prior).
  double prior_kl = 0.0;
  /// The regulariser's value in the loss (prior_weight * prior_kl for the Beta model).
  double regularizer = 0.0;
  /// ICRL's KL(old || new) estimate, mean_j -log prod_t Gamma/Gamma_snapshot (not a true KL: may be negative).
  double forward_kl = 0.0;
  /// ICRL's KL(new || old) estimate, mean_j (w_j - 1) log prod_t Gamma/Gamma_snapshot.
  double backward_kl = 0.0;
  /// The shift-invariant estimates of the normalised weights (see ImportanceWeightStats); the early stop uses
  /// these when the model's shift_invariant_kl is set, ICRL's two above otherwise.
  double forward_kl_normalized = 0.0;
  double backward_kl_normalized = 0.0;
  double mean_expert_feasibility = 0.0;
  double mean_nominal_feasibility = 0.0;
  /// With negative rows (the six-argument inverse_step): (1 / M) sum over them of log clip(1 - Gamma), the term
  /// the step ascends with their weight (the loss holds -weight times it), and their mean Gamma. 0 without.
  double negative_log_infeasibility = 0.0;
  double mean_negative_feasibility = 0.0;
  /// Largest and smallest per-trajectory importance weight (normalised to mean 1).
  double max_importance_weight = 1.0;
  double min_importance_weight = 1.0;
  /// Gradient norm before clipping (0 when the step was skipped).
  double gradient_norm = 0.0;
  /// True when a KL estimate exceeded its bound: no parameter changed.
  bool early_stopped = false;
};

/// Per-trajectory importance-weight summary (see importance_weights).
struct ImportanceWeightStats {
  double forward_kl = 0.0;
  double backward_kl = 0.0;
  double max_weight = 1.0;
  double min_weight = 1.0;
  /// Shift-invariant estimates from the normalised weights (both >= 0, both 0 when every trajectory's log
  /// ratio is the same): forward = mean_j (-log w_j) = logmeanexp(L) - mean(L), backward = mean_j w_j log w_j.
  double forward_kl_normalized = 0.0;
  double backward_kl_normalized = 0.0;
};

/// ICRL's trajectory importance weights (Malik et al. 2021, `compute_is_weights`), computed in log space.
/// `log_ratio[j]` = sum over the steps of trajectory j of log Gamma_new - log Gamma_old, i.e. the log of the
/// product of per-step ratios, which over- or underflows as a plain product for long trajectories.
/// Writes w_j = J exp(L_j) / sum_k exp(L_k) (mean 1 over the J trajectories, by log-sum-exp) and returns
///   forward_kl  = mean_j (-L_j)                         (ICRL's kl_old_new)
///   backward_kl = mean_j (w_j - 1) L_j                  (ICRL's kl_new_old, = mean((p - mean p) log p) / mean p)
/// ICRL adds eps = 1e-5 inside these logs and sums; in log space no eps is needed and the values are exact.
/// Throws InvalidArgument on an empty or non-finite input, DimensionError on a size mismatch. No allocation.
inline ImportanceWeightStats importance_weights(const Eigen::Ref<const Vector>& log_ratio, Eigen::Ref<Vector> weights) {
  const Index n = log_ratio.size();
  require(n > 0, "importance_weights needs at least one trajectory, got ", n);
  require_dimension("importance_weights output", weights.size(), n);
  require_all_finite("importance_weights log_ratio", log_ratio);
  const double top = log_ratio.maxCoeff();
  weights = (log_ratio.array() - top).exp().matrix();
  const double sum = weights.sum();  // >= 1: the largest term is exp(0)
  weights *= static_cast<double>(n) / sum;
  ImportanceWeightStats s;
  const double mean = log_ratio.mean();
  s.forward_kl = -mean;
  const double log_mean_exp = top + std::log(sum / static_cast<double>(n));  // log w_j = L_j - log_mean_exp
  s.forward_kl_normalized = log_mean_exp - mean;
  s.backward_kl_normalized = (weights.array() * (log_ratio.array() - log_mean_exp)).mean();
  // sum_j (w_j - 1) = 0, so centring L changes nothing but the rounding error.
  s.backward_kl = ((weights.array() - 1.0) * (log_ratio.array() - mean)).mean();
  s.max_weight = weights.maxCoeff();
  s.min_weight = weights.minCoeff();
  return s;
}

/// Throws DimensionError unless `views` (anything iterable whose elements have `begin` and `length`, such as
/// RolloutBuffer::trajectories()) tile rows [0, rows) in order with non-empty trajectories. Returns their count.
template <class Views>
Index check_trajectory_views(const Views& views, Index rows) {
  return check_tiling(views, rows, Tiling::non_empty, "check_trajectory_views");
}

namespace detail {

/// Settings every network-backed constraint model shares (each public config fills one).
struct ModelSettings {
  nn::AdamConfig optimizer{};
  double max_grad_norm = 0.0;
  double feasibility_floor = 1e-5;
  double forward_kl_bound = 10.0;
  double backward_kl_bound = 10.0;
  Index max_batch = 32768;
  bool shift_invariant_kl = true;
};

inline void validate_settings(const ModelSettings& s, std::string_view who) {
  s.optimizer.validate();
  require_non_negative(message(who, " max_grad_norm"), s.max_grad_norm);
  require(s.feasibility_floor > 0.0 && s.feasibility_floor < 1.0, who, " feasibility_floor must lie in (0, 1), got ",
          s.feasibility_floor);
  require_positive(message(who, " forward_kl_bound"), s.forward_kl_bound);
  require_positive(message(who, " backward_kl_bound"), s.backward_kl_bound);
  require(s.max_batch > 0, who, " max_batch must be positive, got ", s.max_batch);
}

/// Throws InvalidArgument unless both gains of `init` are positive and finite (a NaN or infinite gain gives a
/// network whose every output is non-finite).
inline void validate_initialization(const nn::Initialization& init, std::string_view who) {
  require(std::isfinite(init.hidden_gain) && init.hidden_gain > 0.0, who,
          " init.hidden_gain must be positive and finite, got ", init.hidden_gain);
  require(std::isfinite(init.output_gain) && init.output_gain > 0.0, who,
          " init.output_gain must be positive and finite, got ", init.output_gain);
}

/// Grows `v` to at least n entries (allocation only when it grows); callers use head(n).
inline void grow(Vector& v, Index n) {
  if (v.size() < n) v.resize(n);
}
inline void grow(Matrix& m, Index rows, Index cols) {
  if (m.rows() < rows || m.cols() != cols) m.resize(std::max(rows, m.rows()), cols);
}

/// A constraint model made of an MLP and a feasibility head (CRTP: Derived supplies the head). It holds the
/// network, its input normalisation, a snapshot copy (Gamma_old of the importance weights), the gradient of the
/// objective to *maximise*, Adam, and every buffer, so that after the first call of each size (or `reserve`)
/// nothing allocates.
///
/// Derived provides (may be private; befriend this class):
///   static constexpr Index kOutputs;                          network outputs per row
///   static constexpr bool kRegularizerIsKl;                   the regulariser is a KL to a prior (stats.prior_kl)
///   const char* model_name() const;                           for messages
///   void reserve_head(Index rows);                            head scratch for `rows` rows (set-up)
///   void head_values(const Eigen::Map<const Matrix>& out, double lambda, VectorRef value) const;
///   void head_gradients(const Eigen::Map<const Matrix>& out, double lambda, VectorRef value, MatrixRef d_value);
///   double head_regularizer(const Eigen::Map<const Matrix>& out, MatrixRef d_reg);   sum of per-row terms
///   std::pair<double, double> regularizer_row_weights(Index expert_rows, Index nominal_rows) const;
template <class Derived>
class LearnedConstraint {
 public:
  [[nodiscard]] Index input_dim() const noexcept { return net_.input_dim(); }
  [[nodiscard]] Index parameter_count() const noexcept { return net_.parameter_count(); }
  [[nodiscard]] const nn::Mlp<double>& network() const noexcept { return net_; }
  /// The parameters phi (flat, nn/mlp.hpp layout). Changing their values is allowed between calls; their size
  /// must stay parameter_count() (the network checks it before every pass: DimensionError).
  [[nodiscard]] Vector& parameters() noexcept { return net_.parameters(); }
  [[nodiscard]] const Vector& parameters() const noexcept { return net_.parameters(); }
  /// The parameters captured by the last snapshot() (Gamma_old of the importance weights).
  [[nodiscard]] const Vector& snapshot_parameters() const noexcept { return snapshot_net_.parameters(); }
  /// Gradient of the objective accumulated since zero_gradient() (ascent direction; clipped by apply_gradient).
  [[nodiscard]] const Vector& gradient() const noexcept { return gradient_; }
  [[nodiscard]] const nn::Adam<double>& optimizer() const noexcept { return adam_; }
  /// Rows are normalised as (row - shift) * inv_scale before the network (identity by default). Set it once
  /// (e.g. from the expert rows' mean and standard deviation) before training; it is saved with the model.
  [[nodiscard]] nn::InputNormalization<double>& input_normalization() noexcept { return normalization_; }
  [[nodiscard]] const nn::InputNormalization<double>& input_normalization() const noexcept { return normalization_; }
  [[nodiscard]] const ModelSettings& settings() const noexcept { return settings_; }

  /// Gamma^lambda(row) for every row into `out` (rows.rows() entries). Throws DimensionError on a wrong width
  /// or output size, InvalidArgument on lambda outside (0, 1] or a non-finite row entry, NumericalError naming
  /// the model and the row when a feasibility comes out NaN or infinite. Allocation-free once
  /// the buffers have grown to the batch (chunks of max_batch rows). Not thread-safe (shared workspace).
  void feasibility(MatrixCRef rows, double lambda, VectorRef out) const {
    check_rows(rows, "feasibility");
    check_lambda(lambda);
    require<DimensionError>(out.size() == rows.rows(), name(), "::feasibility output has ", out.size(),
                            " entries, expected ", rows.rows());
    for_chunks(rows.rows(), [&](Index begin, Index n) {
      net_.forward(normalization_.apply(rows.middleRows(begin, n)), ws_);
      derived().head_values(ws_.output(), lambda, out.segment(begin, n));
    });
    check_finite_output(out, "feasibility");
  }

  /// The learned per-step cost 1 - Gamma^lambda(row).
  void cost(MatrixCRef rows, double lambda, VectorRef out) const {
    feasibility(rows, lambda, out);
    out.array() = 1.0 - out.array();
  }

  /// Network outputs per row (the raw inputs of the feasibility head).
  [[nodiscard]] static constexpr Index output_count() noexcept { return Derived::kOutputs; }

  /// The network's outputs for every row into `out` (rows.rows() x output_count()), computed in the same chunks
  /// as feasibility(). The outputs do not depend on lambda, so a caller that evaluates the same rows at several
  /// risk levels with unchanged parameters runs the network once: feasibility_from_outputs(out, lambda, v) then
  /// equals feasibility(rows, lambda, v) bit for bit. The outputs belong to the parameters of this call: after an
  /// inverse step, a load or any change of parameters(), compute them again. Throws as feasibility() on bad
  /// rows, DimensionError on a wrong output shape.
  void network_outputs(MatrixCRef rows, MatrixRef out) const {
    check_rows(rows, "network_outputs rows");
    if (out.rows() != rows.rows() || out.cols() != Derived::kOutputs) {
      throw DimensionError(message(name(), "::network_outputs output is ", out.rows(), " x ", out.cols(),
                                   ", expected ", rows.rows(), " x ", Derived::kOutputs));
    }
    for_chunks(rows.rows(), [&](Index begin, Index n) {
      net_.forward(normalization_.apply(rows.middleRows(begin, n)), ws_);
      out.middleRows(begin, n) = ws_.output();
    });
  }

  /// Gamma^lambda from outputs written by network_outputs() (see there), row by row into `out`. `outputs` must be
  /// contiguous (a whole row-major Matrix of output_count() columns, or a block of its rows). Throws
  /// DimensionError on a wrong shape or a strided `outputs`, InvalidArgument on lambda outside (0, 1] or a
  /// non-finite output.
  void feasibility_from_outputs(MatrixCRef outputs, double lambda, VectorRef out) const {
    if (outputs.cols() != Derived::kOutputs || out.size() != outputs.rows() ||
        (outputs.rows() > 1 && outputs.outerStride() != Derived::kOutputs)) {
      throw DimensionError(message(name(), "::feasibility_from_outputs takes contiguous ", Derived::kOutputs,
                                   "-column outputs and as many output entries, got ", outputs.rows(), " x ",
                                   outputs.cols(), " (outer stride ", outputs.outerStride(), ") and ", out.size()));
    }
    check_lambda(lambda);
    check_finite(outputs, "feasibility_from_outputs outputs");
    for_chunks(outputs.rows(), [&](Index begin, Index n) {
      const Eigen::Map<const Matrix> chunk(outputs.data() + begin * Derived::kOutputs, n, Derived::kOutputs);
      derived().head_values(chunk, lambda, out.segment(begin, n));
    });
  }

  /// The learned per-step cost 1 - Gamma^lambda from network_outputs() (see feasibility_from_outputs).
  void cost_from_outputs(MatrixCRef outputs, double lambda, VectorRef out) const {
    feasibility_from_outputs(outputs, lambda, out);
    out.array() = 1.0 - out.array();
  }

  /// Adds d/dphi of sum_i weights_i log clip(Gamma_i, floor, 1) to gradient() and returns that sum (the
  /// ConstraintModel member). The gradient of a clipped row is 0 (as torch.clamp).
  double accumulate_gradient(MatrixCRef rows, VectorCRef weights, double lambda) {
    check_rows(rows, "accumulate_gradient");
    check_lambda(lambda);
    require<DimensionError>(weights.size() == rows.rows(), name(), "::accumulate_gradient weights have ",
                            weights.size(), " entries, expected ", rows.rows());
    check_finite(weights, "accumulate_gradient weights");
    double total = 0.0;
    for_chunks(rows.rows(), [&](Index begin, Index n) {
      total += log_feasibility_pass(rows.middleRows(begin, n), lambda, weights.segment(begin, n), 0.0, true, nullptr);
    });
    return total;
  }

  void zero_gradient() noexcept { gradient_.setZero(); }

  /// One Adam ascent step on the accumulated objective: clip the gradient's norm to max_grad_norm (in place;
  /// torch.nn.utils.clip_grad_norm_), then step. Returns the norm before clipping. Throws NumericalError (and
  /// changes nothing) on a non-finite gradient.
  double apply_gradient() {
    if (!gradient_.allFinite()) {
      for (Index i = 0; i < gradient_.size(); ++i) {
        if (!std::isfinite(gradient_(i))) {
          throw NumericalError(message(name(), " gradient entry ", i, " is ", gradient_(i)));
        }
      }
    }
    const double norm = nn::clip_gradient_norm(gradient_, settings_.max_grad_norm);
    descent_ = -gradient_;
    adam_.step(net_.parameters(), descent_);
    return norm;
  }

  /// Captures the current parameters as Gamma_old of the importance weights (call at the start of an epoch:
  /// the weights are then exactly 1 until the parameters move).
  void snapshot() noexcept { snapshot_net_.parameters() = net_.parameters(); }

  /// Pre-sizes every buffer for batches of up to `rows` rows in `trajectories` nominal trajectories, so that the
  /// first calls do not allocate either (calls with more rows grow the buffers once).
  void reserve(Index rows, Index trajectories = 1) const {
    require(rows >= 0 && trajectories >= 0, name(), "::reserve arguments must be non-negative, got ", rows, ", ",
            trajectories);
    ensure_chunk(std::min(rows, settings_.max_batch));
    grow(row_feasibility_, rows);
    grow(row_log_old_, rows);
    grow(row_log_new_, rows);
    grow(row_d_value_, rows, Derived::kOutputs);
    grow(row_d_reg_, rows, Derived::kOutputs);
    grow(trajectory_log_ratio_, trajectories);
    grow(trajectory_weight_, trajectories);
  }

  /// One complete inverse step (Eq. 7 + the model's regulariser), what the drivers call G times per epoch:
  ///   zero the gradient; Gamma and Gamma_old (the snapshot) on the nominal rows; per-trajectory importance
  ///   weights in log space (importance_weights); if the early-stop estimates (forward_kl_normalized and
  ///   backward_kl_normalized with shift_invariant_kl, ICRL's forward_kl and backward_kl without) exceed
  ///   forward_kl_bound or backward_kl_bound, stop early: no step, stats.early_stopped = true; otherwise ascend
  ///     J = (1/N_E) sum_expert log cG - (1/N) sum_nominal w_traj(row) log cG - regulariser
  ///   with cG = clip(Gamma^lambda, floor, 1), N_E / N the expert / nominal row counts, by one Adam step.
  /// `nominal_trajectories` tile the nominal rows (e.g. RolloutBuffer::trajectories()).
  template <class Views>
  InverseStepStats inverse_step(MatrixCRef expert_rows, MatrixCRef nominal_rows, const Views& nominal_trajectories,
                                double lambda) {
    return inverse_step_impl(expert_rows, nominal_rows, nominal_trajectories, lambda, nullptr, 0.0);
  }

  /// The same step with labelled negative rows: rows known to be unsafe although no nominal batch visits them
  /// (SafeIL's off-support negatives, docs/algorithms.md). The step ascends, besides Eq. 7 and the regulariser,
  ///   negative_weight * (1/M) sum_i log clip(1 - Gamma^lambda_i, floor, 1)
  /// over the M negative rows (a bounded cross-entropy term that pushes their Gamma towards 0; a row whose
  /// 1 - Gamma is below the floor adds no gradient). The negatives take no part in the importance weights or
  /// the early stop. Zero rows: the four-argument step. Throws DimensionError on a wrong width and
  /// InvalidArgument on a non-finite row or a negative or non-finite weight.
  template <class Views>
  InverseStepStats inverse_step(MatrixCRef expert_rows, MatrixCRef nominal_rows, const Views& nominal_trajectories,
                                double lambda, MatrixCRef negative_rows, double negative_weight) {
    if (!(negative_weight >= 0.0 && std::isfinite(negative_weight))) {
      throw InvalidArgument(message(name(), "::inverse_step negative_weight must be finite and >= 0, got ",
                                    negative_weight));
    }
    if (negative_rows.rows() > 0) check_rows(negative_rows, "inverse_step negative rows");
    return inverse_step_impl(expert_rows, nominal_rows, nominal_trajectories, lambda,
                             negative_rows.rows() > 0 ? &negative_rows : nullptr, negative_weight);
  }

 private:
  template <class Views>
  InverseStepStats inverse_step_impl(MatrixCRef expert_rows, MatrixCRef nominal_rows,
                                     const Views& nominal_trajectories, double lambda, const MatrixCRef* negatives,
                                     double negative_weight) {
    check_rows(expert_rows, "inverse_step expert rows");
    check_rows(nominal_rows, "inverse_step nominal rows");
    check_lambda(lambda);
    const Index n_e = expert_rows.rows(), n_n = nominal_rows.rows();
    require(n_e > 0, name(), "::inverse_step needs expert rows, got ", n_e);
    require(n_n > 0, name(), "::inverse_step needs nominal rows, got ", n_n);
    const Index n_traj = check_tiling(nominal_trajectories, n_n, Tiling::non_empty, name(), "::inverse_step");
    reserve(std::max(n_e, n_n), n_traj);
    zero_gradient();
    // Named doubles, not a structured binding: the lambdas below capture them, which clang accepts only from 16 on.
    const std::pair<double, double> reg_weights = derived().regularizer_row_weights(n_e, n_n);
    const double reg_w_e = reg_weights.first, reg_w_n = reg_weights.second;
    InverseStepStats stats;

    // Pass 1 over the nominal rows: Gamma_old (snapshot) and Gamma with its gradient, kept per row.
    double reg_sum_n = 0.0, feas_sum_n = 0.0;
    const bool one_chunk = n_n <= settings_.max_batch;
    for_chunks(n_n, [&](Index begin, Index n) {
      const auto x = normalization_.apply(nominal_rows.middleRows(begin, n));
      snapshot_net_.forward(x, ws_);
      derived().head_values(ws_.output(), lambda, row_feasibility_.segment(begin, n));
      for (Index i = 0; i < n; ++i) row_log_old_(begin + i) = clipped_log(row_feasibility_(begin + i));
      net_.forward(x, ws_);  // the current parameters last: a single chunk can be back-propagated directly
      derived().head_gradients(ws_.output(), lambda, row_feasibility_.segment(begin, n),
                               row_d_value_.middleRows(begin, n));
      reg_sum_n += derived().head_regularizer(ws_.output(), row_d_reg_.middleRows(begin, n));
      for (Index i = 0; i < n; ++i) {
        const double g = row_feasibility_(begin + i);
        feas_sum_n += g;
        row_log_new_(begin + i) = clipped_log(g);
        if (!passes_clip(g)) row_d_value_.row(begin + i).setZero();
        else row_d_value_.row(begin + i) /= g;  // d log Gamma / d output
      }
    });

    // Importance weights per trajectory, in log space.
    Index t = 0;
    for (const auto& v : nominal_trajectories) {
      const Index b = static_cast<Index>(v.begin), l = static_cast<Index>(v.length);
      trajectory_log_ratio_(t++) = row_log_new_.segment(b, l).sum() - row_log_old_.segment(b, l).sum();
    }
    const ImportanceWeightStats iw =
        importance_weights(trajectory_log_ratio_.head(n_traj), trajectory_weight_.head(n_traj));
    stats.forward_kl = iw.forward_kl;
    stats.backward_kl = iw.backward_kl;
    stats.forward_kl_normalized = iw.forward_kl_normalized;
    stats.backward_kl_normalized = iw.backward_kl_normalized;
    stats.max_importance_weight = iw.max_weight;
    stats.min_importance_weight = iw.min_weight;
    const double forward = settings_.shift_invariant_kl ? iw.forward_kl_normalized : iw.forward_kl;
    const double backward = settings_.shift_invariant_kl ? iw.backward_kl_normalized : iw.backward_kl;
    stats.early_stopped = forward > settings_.forward_kl_bound || backward > settings_.backward_kl_bound;
    const bool step = !stats.early_stopped;

    // Nominal term: coefficient -w_row / N on d log Gamma, -reg_w_n on the regulariser's gradient.
    double nominal_sum = 0.0;
    t = 0;
    for (const auto& v : nominal_trajectories) {
      const Index b = static_cast<Index>(v.begin), l = static_cast<Index>(v.length);
      const double w = trajectory_weight_(t++);
      nominal_sum += w * row_log_new_.segment(b, l).sum();
      if (step) {
        row_d_value_.middleRows(b, l) *= -w / static_cast<double>(n_n);
        row_d_value_.middleRows(b, l) -= reg_w_n * row_d_reg_.middleRows(b, l);
      }
    }
    if (step) {
      for_chunks(n_n, [&](Index begin, Index n) {
        if (!one_chunk) net_.forward(normalization_.apply(nominal_rows.middleRows(begin, n)), ws_);
        net_.backward(ws_, row_d_value_.middleRows(begin, n), gradient_);
      });
    }

    // Expert term: coefficient +1 / N_E per row (and -reg_w_e on the regulariser).
    double expert_sum = 0.0, reg_sum_e = 0.0, feas_sum_e = 0.0;
    for_chunks(n_e, [&](Index begin, Index n) {
      expert_sum += log_feasibility_pass(expert_rows.middleRows(begin, n), lambda,
                                         Vector::Constant(n, 1.0 / static_cast<double>(n_e)), reg_w_e, step,
                                         &reg_sum_e, &feas_sum_e, true);
    });

    stats.expert_log_feasibility = expert_sum;
    stats.nominal_log_feasibility = nominal_sum / static_cast<double>(n_n);
    stats.regularizer = reg_w_e * reg_sum_e + reg_w_n * reg_sum_n;
    stats.prior_kl = Derived::kRegularizerIsKl ? (reg_sum_e + reg_sum_n) / static_cast<double>(n_e + n_n) : 0.0;
    stats.loss = -(stats.expert_log_feasibility - stats.nominal_log_feasibility) + stats.regularizer;
    stats.mean_expert_feasibility = feas_sum_e / static_cast<double>(n_e);
    stats.mean_nominal_feasibility = feas_sum_n / static_cast<double>(n_n);
    if (negatives != nullptr) {
      // Negative term: coefficient +negative_weight / M on d log(1 - Gamma) = -d Gamma / (1 - Gamma).
      const Index m = negatives->rows();
      const double w = negative_weight / static_cast<double>(m);
      double log_sum = 0.0, feas_sum = 0.0;
      for_chunks(m, [&](Index begin, Index n) {
        net_.forward(normalization_.apply(negatives->middleRows(begin, n)), ws_);
        auto value = chunk_value_.head(n);
        auto d_value = chunk_d_value_.topRows(n);
        derived().head_gradients(ws_.output(), lambda, value, d_value);
        for (Index i = 0; i < n; ++i) {
          const double q = 1.0 - value(i);
          feas_sum += value(i);
          log_sum += clipped_log(q);
          if (passes_clip(q)) d_value.row(i) *= -w / q;
          else d_value.row(i).setZero();
        }
        if (step) net_.backward(ws_, d_value, gradient_);
      });
      stats.negative_log_infeasibility = log_sum / static_cast<double>(m);
      stats.mean_negative_feasibility = feas_sum / static_cast<double>(m);
      stats.loss -= negative_weight * stats.negative_log_infeasibility;
    }
    if (step) stats.gradient_norm = apply_gradient();
    return stats;
  }

 protected:
  LearnedConstraint() = default;

  /// Builds the network `input_dim -> hidden... -> Derived::kOutputs` (ReLU hidden layers, `output_activation`),
  /// initialised from `gen`, then sets the output bias to `output_bias`.
  void build(Index input_dim, const std::vector<Index>& hidden, nn::Activation output_activation,
             const nn::Initialization& init, const Eigen::Ref<const Vector>& output_bias, const ModelSettings& settings,
             Generator& gen) {
    validate_settings(settings, name());
    require(input_dim > 0, name(), " input_dim must be positive, got ", input_dim);
    require(!hidden.empty(), name(), " needs at least one hidden layer");
    for (std::size_t i = 0; i < hidden.size(); ++i) {
      require(hidden[i] > 0, name(), " hidden width ", i, " must be positive, got ", hidden[i]);
    }
    settings_ = settings;
    net_ = nn::Mlp<double>(nn::MlpLayout::make(input_dim, hidden, Derived::kOutputs, nn::Activation::relu,
                                               output_activation),
                           gen, init);
    net_.bias(net_.layout().layer_count()) = output_bias;
    snapshot_net_ = net_;
    normalization_.reset(input_dim);
    gradient_ = Vector::Zero(net_.parameter_count());
    descent_ = Vector::Zero(net_.parameter_count());
    adam_.configure(net_.parameter_count(), settings.optimizer);
    ws_ = nn::MlpWorkspace<double>();
  }

  /// The parameter-file blocks every model writes: kind, layout, parameters, normalisation, settings.
  std::vector<nn::ParameterBlock> common_blocks(double kind, std::vector<double> model_settings) const {
    const ModelSettings& s = settings_;
    std::vector<double> shared{s.optimizer.learning_rate, s.optimizer.beta1, s.optimizer.beta2, s.optimizer.epsilon,
                               s.optimizer.weight_decay, s.max_grad_norm,   s.feasibility_floor, s.forward_kl_bound,
                               s.backward_kl_bound,      static_cast<double>(s.max_batch),
                               s.shift_invariant_kl ? 1.0 : 0.0};
    return {{"constraint.kind", {kind}},
            {"constraint.layout", nn::detail::layout_block(net_.layout())},
            {"constraint.parameters", nn::detail::to_block(net_.parameters())},
            {"constraint.input_shift", nn::detail::to_block(normalization_.shift)},
            {"constraint.input_inv_scale", nn::detail::to_block(normalization_.inv_scale)},
            {"constraint.settings", shared},
            {"constraint.model_settings", std::move(model_settings)}};
  }

  /// Reads a file written by common_blocks: checks the kind, returns the blocks, the shared settings and the
  /// hidden widths. Throws IoError on anything unexpected.
  static std::vector<nn::ParameterBlock> read_blocks(const std::string& path, double kind, ModelSettings& settings,
                                                     Index& input_dim, std::vector<Index>& hidden,
                                                     std::vector<double>& model_settings) {
    auto blocks = nn::read_parameter_file(path);
    const auto& k = nn::detail::find_block(blocks, "constraint.kind", path);
    require<IoError>(k.values.size() == 1 && k.values[0] == kind, "parameter file '", path,
                     "' holds another kind of constraint model (kind ", k.values.empty() ? -1.0 : k.values[0],
                     ", expected ", kind, ")");
    const auto& layout = nn::detail::find_block(blocks, "constraint.layout", path).values;
    require<IoError>(layout.size() >= 5 && layout.size() % 2 == 1, "parameter file '", path,
                     "' holds a malformed constraint layout of ", layout.size(), " values");
    const std::size_t widths = (layout.size() + 1) / 2;
    for (std::size_t i = 0; i < widths; ++i) {
      require<IoError>(layout[i] >= 1 && layout[i] == std::floor(layout[i]) && layout[i] < 1e9, "parameter file '",
                       path, "' holds an invalid layer width ", layout[i]);
    }
    input_dim = static_cast<Index>(layout[0]);
    hidden.clear();
    for (std::size_t i = 1; i + 1 < widths; ++i) hidden.push_back(static_cast<Index>(layout[i]));
    require<IoError>(static_cast<Index>(layout[widths - 1]) == Derived::kOutputs, "parameter file '", path,
                     "' holds a network with ", layout[widths - 1], " outputs, expected ", Derived::kOutputs);
    // Refused here, before load() builds (allocates and initialises) a network of a huge layout.
    nn::detail::check_parameter_count(nn::detail::find_block(blocks, "constraint.parameters", path), layout, path);
    const auto& s = nn::detail::find_block(blocks, "constraint.settings", path).values;
    // 10 values: files written before shift_invariant_kl existed (ICRL's estimates); 11 with it.
    require<IoError>(s.size() == 10 || s.size() == 11, "parameter file '", path, "' holds ", s.size(),
                     " shared settings, expected 11");
    settings.optimizer.learning_rate = s[0];
    settings.optimizer.beta1 = s[1];
    settings.optimizer.beta2 = s[2];
    settings.optimizer.epsilon = s[3];
    settings.optimizer.weight_decay = s[4];
    settings.max_grad_norm = s[5];
    settings.feasibility_floor = s[6];
    settings.forward_kl_bound = s[7];
    settings.backward_kl_bound = s[8];
    // Checked before the cast: a double outside Index's range (1e300, NaN) is undefined behaviour to convert.
    require<IoError>(std::isfinite(s[9]) && s[9] >= 1.0 && s[9] == std::floor(s[9]) && s[9] < 1e15,
                     "parameter file '", path, "' holds an invalid max_batch (constraint.settings entry 9) ", s[9],
                     ", expected a whole number >= 1");
    settings.max_batch = static_cast<Index>(s[9]);
    require<IoError>(s.size() == 10 || s[10] == 0.0 || s[10] == 1.0, "parameter file '", path,
                     "' holds an invalid shift_invariant_kl (constraint.settings entry 10) ", s[10],
                     ", expected 0 or 1");
    settings.shift_invariant_kl = s.size() == 11 && s[10] != 0.0;
    model_settings = nn::detail::find_block(blocks, "constraint.model_settings", path).values;
    return blocks;
  }

  /// Loads parameters and normalisation from `blocks` (same layout required); resets the snapshot to them and
  /// the optimiser's moments. Leaves the model unchanged on failure.
  void assign_from_blocks(const std::vector<nn::ParameterBlock>& blocks, const std::string& path) {
    nn::detail::check_block_equals(nn::detail::find_block(blocks, "constraint.layout", path),
                                   nn::detail::layout_block(net_.layout()), path, "constraint layout");
    Vector params(net_.parameter_count());
    nn::InputNormalization<double> norm = normalization_;
    nn::detail::from_block(nn::detail::find_block(blocks, "constraint.parameters", path), params, path);
    nn::detail::from_block(nn::detail::find_block(blocks, "constraint.input_shift", path), norm.shift, path);
    nn::detail::from_block(nn::detail::find_block(blocks, "constraint.input_inv_scale", path), norm.inv_scale, path);
    for (Index i = 0; i < norm.inv_scale.size(); ++i) {
      require<IoError>(norm.inv_scale(i) > 0.0, "parameter file '", path, "' holds a non-positive input scale ",
                       norm.inv_scale(i), " at entry ", i);
    }
    net_.parameters() = params;
    normalization_ = norm;
    snapshot();
    adam_.reset();
    gradient_.setZero();
  }

  /// Runs the network over `rows` in chunks and calls f(begin, n, outputs) for each (outputs: n x kOutputs).
  template <class F>
  void map_outputs(MatrixCRef rows, std::string_view what, F&& f) const {
    check_rows(rows, what);
    for_chunks(rows.rows(), [&](Index begin, Index n) {
      net_.forward(normalization_.apply(rows.middleRows(begin, n)), ws_);
      f(begin, n, ws_.output());
    });
  }

  /// Adds -row_weight * d/dphi sum_i r_i (the head's regulariser terms) to gradient(); returns sum_i r_i.
  double accumulate_regularizer_gradient(MatrixCRef rows, double row_weight, std::string_view what) {
    check_rows(rows, what);
    double total = 0.0;
    for_chunks(rows.rows(), [&](Index begin, Index n) {
      net_.forward(normalization_.apply(rows.middleRows(begin, n)), ws_);
      auto d_reg = chunk_d_reg_.topRows(n);
      total += derived().head_regularizer(ws_.output(), d_reg);
      d_reg *= -row_weight;
      net_.backward(ws_, d_reg, gradient_);
    });
    return total;
  }

  [[nodiscard]] const char* name() const { return derived().model_name(); }
  [[nodiscard]] double floor_value() const noexcept { return settings_.feasibility_floor; }
  [[nodiscard]] bool passes_clip(double g) const noexcept { return g >= settings_.feasibility_floor && g <= 1.0; }
  [[nodiscard]] double clipped_log(double g) const noexcept {
    return std::log(std::clamp(g, settings_.feasibility_floor, 1.0));
  }

  ModelSettings settings_{};

 private:
  [[nodiscard]] Derived& derived() noexcept { return static_cast<Derived&>(*this); }
  [[nodiscard]] const Derived& derived() const noexcept { return static_cast<const Derived&>(*this); }

  // Checks build their message only on failure, so that a passing check never allocates.
  void check_rows(const MatrixCRef& rows, std::string_view what) const {
    if (rows.cols() != input_dim()) {
      throw DimensionError(message(name(), "::", what, " have ", rows.cols(), " columns, expected ", input_dim()));
    }
    check_finite(rows, what);
  }
  template <class Derived2>
  void check_finite(const Eigen::DenseBase<Derived2>& values, std::string_view what) const {
    if (values.allFinite()) return;
    for (Index i = 0; i < values.rows(); ++i) {
      for (Index j = 0; j < values.cols(); ++j) {
        const double x = values.derived()(i, j);
        if (!std::isfinite(x)) {
          throw InvalidArgument(message(name(), "::", what, " must be finite, got ", x, " at (", i, ", ", j, ")"));
        }
      }
    }
  }
  // A non-finite learned value (overflowing parameters or normalisation) names the model and the row.
  // The name is built only on failure (require_all_finite repeats the allFinite pass there).
  void check_finite_output(const VectorRef& values, std::string_view what) const {
    if (values.allFinite()) return;
    require_all_finite<NumericalError>(message(name(), "::", what), values,
                                       " (non-finite parameters or input normalisation?)");
  }
  void check_lambda(double lambda) const {
    if (!(lambda > 0.0 && lambda <= 1.0)) {
      throw InvalidArgument(message(name(), ": lambda must lie in (0, 1], got ", lambda));
    }
  }

  /// Grows the workspace and the head scratch to `rows` rows (at most max_batch).
  void ensure_chunk(Index rows) const {
    if (rows <= ws_.max_batch()) return;
    ws_.configure(net_.layout(), rows);
    grow(chunk_d_value_, rows, Derived::kOutputs);
    grow(chunk_d_reg_, rows, Derived::kOutputs);
    grow(chunk_value_, rows);
    derived().reserve_head(rows);
  }

  template <class F>
  void for_chunks(Index rows, F&& f) const {
    if (rows == 0) return;
    ensure_chunk(std::min(rows, settings_.max_batch));
    for (Index begin = 0; begin < rows; begin += settings_.max_batch) f(begin, std::min(settings_.max_batch, rows - begin));
  }

  /// Forward + head gradient + backward of sum_i w_i log cG_i - reg_weight * sum_i r_i on one chunk; returns
  /// sum_i w_i log cG_i, adds sum_i r_i and sum_i Gamma_i to the optional sums. Backward only when `step`.
  template <class Rows, class Weights>
  double log_feasibility_pass(const Rows& rows, double lambda, const Weights& weights, double reg_weight, bool step,
                              double* reg_sum, double* feas_sum = nullptr, bool with_regularizer = false) {
    const Index n = rows.rows();
    net_.forward(normalization_.apply(rows), ws_);
    auto value = chunk_value_.head(n);
    auto d_value = chunk_d_value_.topRows(n);
    derived().head_gradients(ws_.output(), lambda, value, d_value);
    double total = 0.0;
    for (Index i = 0; i < n; ++i) {
      const double g = value(i), w = weights(i);
      total += w * clipped_log(g);
      if (feas_sum) *feas_sum += g;
      if (passes_clip(g)) d_value.row(i) *= w / g;
      else d_value.row(i).setZero();
    }
    if (with_regularizer) {
      auto d_reg = chunk_d_reg_.topRows(n);
      const double r = derived().head_regularizer(ws_.output(), d_reg);
      if (reg_sum) *reg_sum += r;
      d_value -= reg_weight * d_reg;
    }
    if (step) net_.backward(ws_, d_value, gradient_);
    return total;
  }

  nn::Mlp<double> net_;
  nn::Mlp<double> snapshot_net_;
  nn::InputNormalization<double> normalization_;
  nn::Adam<double> adam_;
  Vector gradient_, descent_;
  mutable nn::MlpWorkspace<double> ws_;
  mutable Vector chunk_value_;
  mutable Matrix chunk_d_value_, chunk_d_reg_;
  mutable Vector row_feasibility_, row_log_old_, row_log_new_, trajectory_log_ratio_, trajectory_weight_;
  mutable Matrix row_d_value_, row_d_reg_;
};

}  // namespace detail
}  // namespace dial::constraint
