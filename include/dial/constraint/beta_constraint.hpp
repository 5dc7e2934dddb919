// DIAL's distributional constraint model: an MLP maps (state, action) rows to Beta(alpha1, alpha2) over the
// feasibility, Gamma^lambda = CVaR_lambda of that Beta, trained by the importance-weighted inverse step.
// Reference: paper Eq. 5-8 (VaR, CVaR, constraint loss, KL-to-prior regulariser), Algorithm 1; DESIGN 4.1-4.2.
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
#include "dial/math/beta.hpp"
#include "dial/nn/activations.hpp"
#include "dial/nn/adam.hpp"
#include "dial/nn/mlp.hpp"
#include "dial/nn/serialization.hpp"

namespace dial::constraint {

/// Hyper-parameters of BetaConstraint (paper appendix, DESIGN 4.2); override field by field.
struct BetaConstraintConfig {
  /// ReLU hidden layers; the output layer is a softplus to (alpha1, alpha2), plus alpha_floor.
  std::vector<Index> hidden{256, 256};
  /// In (0, kMaxAlphaFloor]: a floor that large already makes every Beta nearly a point mass.
  double alpha_floor = 1e-4;
  static constexpr double kMaxAlphaFloor = 1e3;
  /// The Eq. 8 prior over the feasibility: prior_alpha is its alpha1, prior_beta its alpha2. The paper's
  /// [0.1, 0.9] is read as the prior over the unsafe probability 1 - zeta, i.e. Beta(0.9, 0.1) over the
  /// feasibility (mean 0.9, VICRL's orientation; DESIGN 4.2, docs/constraint.md).
  double prior_alpha = 0.9, prior_beta = 0.1;
  /// eta_P: weight of the mean KL-to-prior in the loss.
  double prior_weight = 1e-2;
  /// eta_C = 1e-2 is the paper's constraint learning rate (appendix, unified hyper-parameters).
  nn::AdamConfig optimizer{1e-2};
  /// Gradient-norm clip before each Adam step (0 disables; dial's choice, ICRL has none): it stops the spike of a
  /// row just above the feasibility floor, where d log Gamma = dGamma / Gamma is up to 1e5 times dGamma
  /// (docs/constraint.md).
  double max_grad_norm = 10.0;
  /// Gamma is clipped to [feasibility_floor, 1] before the log (the gradient of a clipped row is 0).
  double feasibility_floor = 1e-5;
  /// ICRL's early-stop bounds on the two importance-weight KL estimates (icrl.py: --cn_target_kl_old_new 10,
  /// --cn_target_kl_new_old 10).
  double forward_kl_bound = 10.0, backward_kl_bound = 10.0;
  /// Early stop on the shift-invariant estimates of the normalised weights (true, docs/constraint.md) or on
  /// ICRL's raw ones (false). ICRL's forward estimate -mean_j L_j also grows when every trajectory's log ratio
  /// moves by the same amount, which leaves the weights unchanged: with T = 400 steps one Adam step of lr 1e-2
  /// that lowers Gamma on all nominal rows already exceeds 10, so the raw estimate stopped safe IL after one
  /// constraint update per epoch on MountainCar (docs/algorithms.md).
  bool shift_invariant_kl = true;
  /// Largest chunk of rows per network pass (workspace rows; bigger batches are processed in chunks).
  Index max_batch = 32768;
  /// Orthogonal initialisation with a small output gain (0.01) and a zero output bias: every row starts at about
  /// Beta(ln 2, ln 2) (softplus(0) = ln 2), the "low parameter values, evenly spread" start the paper describes
  /// (Fig. 8 discussion) and what a PyTorch softplus head (VICRL) starts from; feasibility 0.5 at lambda = 1.
  /// With `initialize_at_prior` the output bias is set instead so that every row starts at (about) the prior.
  nn::Initialization init{nn::Initialization::Scheme::orthogonal, 1.4142135623730951, 0.01};
  bool initialize_at_prior = false;

  void validate() const {
    require(!hidden.empty(), "BetaConstraintConfig hidden must have at least one layer");
    for (std::size_t i = 0; i < hidden.size(); ++i) {
      require(hidden[i] > 0, "BetaConstraintConfig hidden width ", i, " must be positive, got ", hidden[i]);
    }
    require(alpha_floor > 0.0 && alpha_floor <= kMaxAlphaFloor, "BetaConstraintConfig alpha_floor must lie in (0, ",
            kMaxAlphaFloor, "], got ", alpha_floor);
    require_positive("BetaConstraintConfig prior_alpha", prior_alpha);
    require_positive("BetaConstraintConfig prior_beta", prior_beta);
    if (initialize_at_prior) {
      require(prior_alpha > alpha_floor && prior_beta > alpha_floor,
              "BetaConstraintConfig initialize_at_prior needs prior_alpha and prior_beta above alpha_floor ",
              alpha_floor, ", got ", prior_alpha, " and ", prior_beta);
    }
    require_non_negative("BetaConstraintConfig prior_weight", prior_weight);
    detail::validate_initialization(init, "BetaConstraintConfig");
    detail::validate_settings(settings(), "BetaConstraintConfig");
  }

  [[nodiscard]] detail::ModelSettings settings() const {
    return {optimizer, max_grad_norm, feasibility_floor, forward_kl_bound, backward_kl_bound, max_batch,
            shift_invariant_kl};
  }
};

/// The DIAL constraint model (DESIGN 4.2). f_phi(row) = (alpha1, alpha2) = softplus(MLP(row)) + alpha_floor;
/// Gamma^lambda(row) = CVaR_lambda(Beta(alpha1, alpha2)) (lower tail, DESIGN 4.1, exact kernels of math/beta.hpp);
/// learned cost 1 - Gamma^lambda. Satisfies dial::ConstraintModel. Members shared with LogisticConstraint
/// (feasibility, cost, accumulate_gradient, zero_gradient, apply_gradient, snapshot, inverse_step, reserve,
/// parameters, input_normalization, ...) are documented in constraint/inverse_update.hpp.
class BetaConstraint : public detail::LearnedConstraint<BetaConstraint> {
  friend class detail::LearnedConstraint<BetaConstraint>;

 public:
  static constexpr Index kOutputs = 2;
  static constexpr bool kRegularizerIsKl = true;

  /// A fresh model for rows of `input_dim` columns, initialised from `init_gen`. Throws InvalidArgument on a
  /// bad configuration.
  BetaConstraint(Index input_dim, const BetaConstraintConfig& config, Generator& init_gen) : config_(config) {
    config_.validate();
    Vector bias = Vector::Zero(kOutputs);
    if (config_.initialize_at_prior) {
      bias(0) = nn::inverse_softplus(config_.prior_alpha - config_.alpha_floor);
      bias(1) = nn::inverse_softplus(config_.prior_beta - config_.alpha_floor);
    }
    build(input_dim, config_.hidden, nn::Activation::softplus, config_.init, bias, config_.settings(), init_gen);
  }

  [[nodiscard]] const BetaConstraintConfig& config() const noexcept { return config_; }

  /// (alpha1, alpha2) per row into `out` (rows.rows() x 2), for plots of the learned distribution.
  void beta_parameters(MatrixCRef rows, MatrixRef out) const {
    require<DimensionError>(out.rows() == rows.rows() && out.cols() == kOutputs,
                            "BetaConstraint::beta_parameters output is ", out.rows(), " x ", out.cols(), ", expected ",
                            rows.rows(), " x 2");
    map_outputs(rows, "beta_parameters", [&](Index begin, Index n, const Eigen::Map<const Matrix>& o) {
      out.middleRows(begin, n).array() = o.array() + config_.alpha_floor;
    });
  }

  /// Adds the gradient of -prior_weight * mean_i KL(Beta(alpha_i) || prior) over `rows` to gradient() (the
  /// buffer holds the gradient of the objective that apply_gradient ascends, so the penalty enters with a
  /// minus sign) and returns the penalty prior_weight * mean KL.
  double accumulate_prior_gradient(MatrixCRef rows) {
    if (rows.rows() == 0) return 0.0;
    const double w = config_.prior_weight / static_cast<double>(rows.rows());
    return w * accumulate_regularizer_gradient(rows, w, "accumulate_prior_gradient");
  }

  /// Writes the model (nn/serialization.hpp format): blocks constraint.kind (1), constraint.layout,
  /// constraint.parameters, constraint.input_shift, constraint.input_inv_scale, constraint.settings and
  /// constraint.model_settings (alpha_floor, prior_alpha, prior_beta, prior_weight). Adam's moments are not
  /// stored. Throws IoError when the file cannot be written.
  void save(const std::string& path) const {
    nn::write_parameter_file(path, common_blocks(kKind, {config_.alpha_floor, config_.prior_alpha, config_.prior_beta,
                                                         config_.prior_weight}));
  }

  /// The model saved at `path`, configuration included (fresh optimiser state, snapshot = the loaded
  /// parameters). Throws IoError when the file is missing, corrupt, of another model kind or malformed.
  [[nodiscard]] static BetaConstraint load(const std::string& path) {
    detail::ModelSettings s;
    Index input_dim = 0;
    BetaConstraintConfig config;
    std::vector<double> extra;
    const auto blocks = read_blocks(path, kKind, s, input_dim, config.hidden, extra);
    require<IoError>(extra.size() == 4, "parameter file '", path, "' holds ", extra.size(),
                     " BetaConstraint settings, expected 4");
    config.alpha_floor = extra[0];
    config.prior_alpha = extra[1];
    config.prior_beta = extra[2];
    config.prior_weight = extra[3];
    config.optimizer = s.optimizer;
    config.max_grad_norm = s.max_grad_norm;
    config.feasibility_floor = s.feasibility_floor;
    config.forward_kl_bound = s.forward_kl_bound;
    config.backward_kl_bound = s.backward_kl_bound;
    config.max_batch = s.max_batch;
    config.shift_invariant_kl = s.shift_invariant_kl;
    config.initialize_at_prior = false;
    Generator unused(0);
    auto model = [&] {
      try {
        return BetaConstraint(input_dim, config, unused);
      } catch (const InvalidArgument& e) {
        throw IoError(message("parameter file '", path, "' holds an invalid BetaConstraint configuration: ", e.what()));
      } catch (const std::bad_alloc& e) {
        // Storage of the layout the file describes (read_blocks checked it against the parameter block).
        throw IoError(message("parameter file '", path, "' holds a BetaConstraint too large to build: ", e.what()));
      } catch (const std::length_error& e) {
        throw IoError(message("parameter file '", path, "' holds a BetaConstraint too large to build: ", e.what()));
      }
    }();
    model.assign_from_blocks(blocks, path);
    return model;
  }

  /// Loads parameters and input normalisation saved by save() into this model, which must have the same
  /// layout and alpha_floor (the training settings of this model are kept). Resets the snapshot to the loaded
  /// parameters and the optimiser's moments. Throws IoError otherwise and leaves the model unchanged.
  void load_into(const std::string& path) {
    detail::ModelSettings s;
    Index input_dim = 0;
    std::vector<Index> hidden;
    std::vector<double> extra;
    const auto blocks = read_blocks(path, kKind, s, input_dim, hidden, extra);
    require<IoError>(extra.size() == 4, "parameter file '", path, "' holds ", extra.size(),
                     " BetaConstraint settings, expected 4");
    require<IoError>(extra[0] == config_.alpha_floor, "parameter file '", path, "' holds alpha_floor ", extra[0],
                     ", this model uses ", config_.alpha_floor);
    assign_from_blocks(blocks, path);
  }

 private:
  static constexpr double kKind = 1.0;

  [[nodiscard]] const char* model_name() const noexcept { return "BetaConstraint"; }

  void reserve_head(Index rows) const {
    if (alpha_.rows() < rows) alpha_.resize(rows, kOutputs);
    if (kl_.size() < rows) kl_.resize(rows);
  }

  auto alphas(const Eigen::Map<const Matrix>& out) const {
    auto a = alpha_.topRows(out.rows());
    a.array() = out.array() + config_.alpha_floor;
    return a;
  }

  void head_values(const Eigen::Map<const Matrix>& out, double lambda, VectorRef value) const {
    const auto a = alphas(out);
    math::beta_cvar(a.col(0).array(), a.col(1).array(), lambda, value.array());
  }

  // dGamma/d(output) = dGamma/d(alpha): the floor is a constant shift.
  void head_gradients(const Eigen::Map<const Matrix>& out, double lambda, VectorRef value, MatrixRef d_value) const {
    const auto a = alphas(out);
    math::beta_cvar_with_gradient(a.col(0).array(), a.col(1).array(), lambda, value.array(), d_value.col(0).array(),
                                  d_value.col(1).array());
  }

  double head_regularizer(const Eigen::Map<const Matrix>& out, MatrixRef d_reg) const {
    const Index n = out.rows();
    const auto a = alphas(out);
    auto kl = kl_.head(n);
    math::beta_kl_with_gradient(a.col(0).array(), a.col(1).array(), config_.prior_alpha, config_.prior_beta,
                                kl.array(), d_reg.col(0).array(), d_reg.col(1).array());
    return kl.sum();
  }

  /// Eq. 8 is an expectation over expert and nominal rows together: each row weighs eta_P / (N_E + N).
  [[nodiscard]] std::pair<double, double> regularizer_row_weights(Index expert_rows, Index nominal_rows) const {
    const double w = config_.prior_weight / static_cast<double>(expert_rows + nominal_rows);
    return {w, w};
  }

  BetaConstraintConfig config_;
  mutable Matrix alpha_;
  mutable Vector kl_;
};

}  // namespace dial::constraint
