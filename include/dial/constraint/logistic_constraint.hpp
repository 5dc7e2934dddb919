// ICRL's constraint model (the MECL baseline): an MLP with a sigmoid feasibility head, zeta(s, a) in (0, 1),
// trained by the same importance-weighted inverse step as the Beta model; optional ICRL regulariser.
// Reference: Malik et al. 2021 "Inverse Constrained Reinforcement Learning" (icrl/constraint_net.py); paper Eq. 3-4.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <new>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "dial/constraint/inverse_update.hpp"
#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/types.hpp"
#include "dial/nn/activations.hpp"
#include "dial/nn/adam.hpp"
#include "dial/nn/mlp.hpp"
#include "dial/nn/serialization.hpp"

namespace dial::constraint {

/// Hyper-parameters of LogisticConstraint; the same fields as BetaConstraintConfig where they mean the same.
struct LogisticConstraintConfig {
  std::vector<Index> hidden{256, 256};
  /// ICRL's regulariser (constraint_net.py, regularizer_coeff): the loss adds
  /// regularizer_weight * (mean over expert rows of (1 - zeta) + mean over nominal rows of (1 - zeta)),
  /// pulling zeta towards "feasible". ICRL's default is 0. An L2 weight penalty is optimizer.weight_decay.
  double regularizer_weight = 0.0;
  /// The paper's eta_C, shared with the Beta model so the baseline compares at the same learning rate.
  nn::AdamConfig optimizer{1e-2};
  double max_grad_norm = 10.0;
  double feasibility_floor = 1e-5;
  double forward_kl_bound = 10.0, backward_kl_bound = 10.0;
  /// Early stop on the shift-invariant estimates (true) or ICRL's raw ones (false); see BetaConstraintConfig.
  bool shift_invariant_kl = true;
  Index max_batch = 32768;
  /// Orthogonal init with a small output gain and a zero output bias: zeta starts at about 0.5 everywhere.
  nn::Initialization init{nn::Initialization::Scheme::orthogonal, 1.4142135623730951, 0.01};

  void validate() const {
    require(!hidden.empty(), "LogisticConstraintConfig hidden must have at least one layer");
    for (std::size_t i = 0; i < hidden.size(); ++i) {
      require(hidden[i] > 0, "LogisticConstraintConfig hidden width ", i, " must be positive, got ", hidden[i]);
    }
    require_non_negative("LogisticConstraintConfig regularizer_weight", regularizer_weight);
    detail::validate_initialization(init, "LogisticConstraintConfig");
    detail::validate_settings(settings(), "LogisticConstraintConfig");
  }

  [[nodiscard]] detail::ModelSettings settings() const {
    return {optimizer, max_grad_norm, feasibility_floor, forward_kl_bound, backward_kl_bound, max_batch,
            shift_invariant_kl};
  }
};

/// zeta(row) = sigmoid(MLP(row)); feasibility(rows, lambda, out) writes zeta (lambda is checked to lie in
/// (0, 1] like every ConstraintModel's, then ignored); learned cost 1 - zeta. Same interface and inverse_step
/// as BetaConstraint (constraint/inverse_update.hpp). Satisfies dial::ConstraintModel.
class LogisticConstraint : public detail::LearnedConstraint<LogisticConstraint> {
  friend class detail::LearnedConstraint<LogisticConstraint>;

 public:
  static constexpr Index kOutputs = 1;
  static constexpr bool kRegularizerIsKl = false;

  LogisticConstraint(Index input_dim, const LogisticConstraintConfig& config, Generator& init_gen) : config_(config) {
    config_.validate();
    build(input_dim, config_.hidden, nn::Activation::identity, config_.init, Vector::Zero(kOutputs),
          config_.settings(), init_gen);
  }

  [[nodiscard]] const LogisticConstraintConfig& config() const noexcept { return config_; }

  /// The logits z (zeta = sigmoid(z)) per row.
  void logits(MatrixCRef rows, VectorRef out) const {
    require_dimension("LogisticConstraint::logits output", out.size(), rows.rows());
    map_outputs(rows, "logits", [&](Index begin, Index n, const Eigen::Map<const Matrix>& o) {
      out.segment(begin, n) = o.col(0);
    });
  }

  /// Adds the gradient of -regularizer_weight * mean_i (1 - zeta_i) over `rows` to gradient() and returns that
  /// penalty (ICRL's regulariser on one batch).
  double accumulate_prior_gradient(MatrixCRef rows) {
    if (rows.rows() == 0) return 0.0;
    const double w = config_.regularizer_weight / static_cast<double>(rows.rows());
    return w * accumulate_regularizer_gradient(rows, w, "accumulate_prior_gradient");
  }

  /// Same file format as BetaConstraint::save with constraint.kind 2 and constraint.model_settings
  /// (regularizer_weight).
  void save(const std::string& path) const {
    nn::write_parameter_file(path, common_blocks(kKind, {config_.regularizer_weight}));
  }

  [[nodiscard]] static LogisticConstraint load(const std::string& path) {
    detail::ModelSettings s;
    Index input_dim = 0;
    LogisticConstraintConfig config;
    std::vector<double> extra;
    const auto blocks = read_blocks(path, kKind, s, input_dim, config.hidden, extra);
    require<IoError>(extra.size() == 1, "parameter file '", path, "' holds ", extra.size(),
                     " LogisticConstraint settings, expected 1");
    config.regularizer_weight = extra[0];
    config.optimizer = s.optimizer;
    config.max_grad_norm = s.max_grad_norm;
    config.feasibility_floor = s.feasibility_floor;
    config.forward_kl_bound = s.forward_kl_bound;
    config.backward_kl_bound = s.backward_kl_bound;
    config.max_batch = s.max_batch;
    config.shift_invariant_kl = s.shift_invariant_kl;
    Generator unused(0);
    auto model = [&] {
      try {
        return LogisticConstraint(input_dim, config, unused);
      } catch (const InvalidArgument& e) {
        throw IoError(
            message("parameter file '", path, "' holds an invalid LogisticConstraint configuration: ", e.what()));
      } catch (const std::bad_alloc& e) {
        // Storage of the layout the file describes (read_blocks checked it against the parameter block).
        throw IoError(
            message("parameter file '", path, "' holds a LogisticConstraint too large to build: ", e.what()));
      } catch (const std::length_error& e) {
        throw IoError(
            message("parameter file '", path, "' holds a LogisticConstraint too large to build: ", e.what()));
      }
    }();
    model.assign_from_blocks(blocks, path);
    return model;
  }

  /// Loads parameters and normalisation into this model (same layout required; IoError otherwise).
  void load_into(const std::string& path) {
    detail::ModelSettings s;
    Index input_dim = 0;
    std::vector<Index> hidden;
    std::vector<double> extra;
    const auto blocks = read_blocks(path, kKind, s, input_dim, hidden, extra);
    require<IoError>(extra.size() == 1, "parameter file '", path, "' holds ", extra.size(),
                     " LogisticConstraint settings, expected 1");
    assign_from_blocks(blocks, path);
  }

 private:
  static constexpr double kKind = 2.0;

  [[nodiscard]] const char* model_name() const noexcept { return "LogisticConstraint"; }
  void reserve_head(Index) const noexcept {}

  void head_values(const Eigen::Map<const Matrix>& out, double, VectorRef value) const {
    for (Index i = 0; i < out.rows(); ++i) value(i) = nn::sigmoid(out(i, 0));
  }

  // dzeta/dz = zeta (1 - zeta) = sigmoid(z) sigmoid(-z), accurate in both tails.
  void head_gradients(const Eigen::Map<const Matrix>& out, double, VectorRef value, MatrixRef d_value) const {
    for (Index i = 0; i < out.rows(); ++i) {
      const double z = out(i, 0);
      value(i) = nn::sigmoid(z);
      d_value(i, 0) = value(i) * nn::sigmoid(-z);
    }
  }

  // r = 1 - zeta = sigmoid(-z), dr/dz = -zeta (1 - zeta).
  double head_regularizer(const Eigen::Map<const Matrix>& out, MatrixRef d_reg) const {
    double total = 0.0;
    for (Index i = 0; i < out.rows(); ++i) {
      const double z = out(i, 0), r = nn::sigmoid(-z);
      total += r;
      d_reg(i, 0) = -nn::sigmoid(z) * r;
    }
    return total;
  }

  /// ICRL's regulariser averages the expert and the nominal rows separately.
  [[nodiscard]] std::pair<double, double> regularizer_row_weights(Index expert_rows, Index nominal_rows) const {
    return {config_.regularizer_weight / static_cast<double>(expert_rows),
            config_.regularizer_weight / static_cast<double>(nominal_rows)};
  }

  LogisticConstraintConfig config_;
};

}  // namespace dial::constraint
