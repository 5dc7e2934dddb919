// Diagonal Gaussian policy on an MLP: tanh mean scaled to the action box, softplus standard deviation; gradients.
// Reference: paper Section "Implementation details" (tanh mean, softplus std, 2x256 ReLU); DESIGN 4.4; docs/learning.md.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <utility>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/types.hpp"
#include "dial/nn/activations.hpp"
#include "dial/nn/mlp.hpp"

namespace dial::nn {

/// Affine input normalisation (x - shift) * inv_scale, shared by the policy and the critics. The identity by
/// default; a trainer may set it from running observation statistics (rl::ObservationNormalizer).
template <class Scalar>
struct InputNormalization {
  Eigen::Matrix<Scalar, 1, Eigen::Dynamic> shift;
  Eigen::Matrix<Scalar, 1, Eigen::Dynamic> inv_scale;

  [[nodiscard]] Index dim() const noexcept { return shift.size(); }
  void reset(Index dim) {
    shift = Eigen::Matrix<Scalar, 1, Eigen::Dynamic>::Zero(dim);
    inv_scale = Eigen::Matrix<Scalar, 1, Eigen::Dynamic>::Ones(dim);
  }
  /// Sets shift = mean and inv_scale = 1 / stddev (stddev entries must be positive).
  void set(const Eigen::Ref<const Vector>& mean, const Eigen::Ref<const Vector>& stddev) {
    require_dimension("input normalisation mean", mean.size(), shift.size());
    require_dimension("input normalisation stddev", stddev.size(), shift.size());
    require_all_finite("input normalisation mean", mean);
    for (Index i = 0; i < stddev.size(); ++i) {
      require(stddev(i) > 0.0 && std::isfinite(stddev(i)), "input normalisation stddev entry ", i,
              " must be positive and finite, got ", stddev(i));
    }
    shift = mean.transpose().template cast<Scalar>();
    inv_scale = stddev.cwiseInverse().transpose().template cast<Scalar>();
  }
  /// The normalised rows of `x` as an expression (no temporary). DimensionError unless x has dim() columns.
  template <class In>
  [[nodiscard]] auto apply(const Eigen::MatrixBase<In>& x) const {
    require_dimension("input normalisation input columns", x.cols(), shift.size());
    return ((x.template cast<Scalar>().rowwise() - shift).array().rowwise() * inv_scale.array()).matrix();
  }
};

/// Hyper-parameters of GaussianPolicy. Standard deviations are relative to the half-width of the action box.
struct GaussianPolicyConfig {
  std::vector<Index> hidden{256, 256};
  Activation hidden_activation = Activation::relu;
  /// Initial standard deviation, as a fraction of the action box's half-width.
  double initial_std = 0.5;
  /// Floor added after the softplus (fraction of the half-width), so log pi stays finite: must be positive and
  /// finite, and half-width * min_std must not round to 0 in the policy's scalar type.
  double min_std = 1e-3;
  /// Orthogonal init with a small last-layer gain (0.01): the initial mean is close to the box centre.
  Initialization init{Initialization::Scheme::orthogonal, 1.4142135623730951, 0.01};
};

/// pi(a|s) = prod_j N(a_j; mu_j(s), sigma_j) with
///   mu(s)   = mid + half * tanh(u(s)),  u = the MLP's pre-activation output (the last layer is a tanh layer),
///   sigma_j = half_j * (softplus(rho_j) + min_std),  rho a state-independent parameter vector,
/// where [mid - half, mid + half] is the action box. Sampled actions are not clipped: the environment clips
/// (Gymnasium's convention) and log pi is that of the unclipped sample, as in PPO.
///
/// Parameters: one flat vector theta = [MLP parameters | rho] (parameters()), so one Adam and one gradient-norm
/// clip cover the whole policy. Training goes through a caller-owned Workspace: evaluate() (batched log pi),
/// then backward() with per-row coefficients on grad log pi and a coefficient on the entropy.
///
/// Thread-safety: the single-sample Policy calls (act, act_deterministic, log_prob) and the batched log_prob
/// use a mutable workspace inside the policy, so one policy object must not be used by several threads at
/// once; copy the policy per thread (copies are independent), or use evaluate() with your own workspaces.
/// The batched Policy::log_prob grows that internal workspace when given more rows than before (allocation);
/// the training paths use caller-owned workspaces and never allocate.
template <class Scalar = double>
class GaussianPolicy {
 public:
  using scalar_type = Scalar;
  using MatrixS = MatrixOf<Scalar>;
  using VectorS = VectorOf<Scalar>;
  using RowS = Eigen::Matrix<Scalar, 1, Eigen::Dynamic>;

  /// Buffers of a batched evaluation (sized at set-up).
  struct Workspace {
    MlpWorkspace<Scalar> mlp;
    MatrixS mean;         ///< batch x action_dim
    MatrixS actions;      ///< the actions evaluated, batch x action_dim
    MatrixS grad_output;  ///< d objective / d tanh output
    VectorS log_prob;
    RowS sigma;  ///< the standard deviations at the last evaluate()
    RowS scale;  ///< scratch row for backward()

    void configure(const MlpLayout& layout, Index max_batch) {
      sigma.resize(layout.output_dim());
      scale.resize(layout.output_dim());
      mlp.configure(layout, max_batch);
      mean.resize(max_batch, layout.output_dim());
      actions.resize(max_batch, layout.output_dim());
      grad_output.resize(max_batch, layout.output_dim());
      log_prob.resize(max_batch);
    }
  };

  GaussianPolicy() = default;

  /// A policy for `observation_dim` inputs and the action box [action_low, action_high] (finite, low < high).
  GaussianPolicy(Index observation_dim, const Vector& action_low, const Vector& action_high, Generator& gen,
                 const GaussianPolicyConfig& config = {})
      : config_(config) {
    require(observation_dim > 0, "GaussianPolicy observation_dim must be positive, got ", observation_dim);
    require_dimension("GaussianPolicy action_high", action_high.size(), action_low.size());
    require(action_low.size() > 0, "GaussianPolicy needs at least one action dimension");
    require_all_finite("GaussianPolicy action_low", action_low);
    require_all_finite("GaussianPolicy action_high", action_high);
    constexpr double scalar_max = static_cast<double>(std::numeric_limits<Scalar>::max());
    for (Index j = 0; j < action_low.size(); ++j) {
      require(action_low(j) < action_high(j), "GaussianPolicy action box entry ", j, " is empty: low ", action_low(j),
              " >= high ", action_high(j));
      // The centre, the half-width and both bounds must be finite in double and in Scalar (no overflow).
      const double mid = 0.5 * (action_low(j) + action_high(j)), half = 0.5 * (action_high(j) - action_low(j));
      require(std::isfinite(mid) && std::isfinite(half) && std::abs(action_low(j)) <= scalar_max &&
                  std::abs(action_high(j)) <= scalar_max && std::abs(half) <= scalar_max,
              "GaussianPolicy action box entry ", j, " [", action_low(j), ", ", action_high(j),
              "] is too wide: its width or bounds overflow the policy's scalar type");
      require(static_cast<Scalar>(half) > Scalar(0), "GaussianPolicy action box entry ", j, " [", action_low(j), ", ",
              action_high(j), "] is too narrow for the policy's scalar type (half-width rounds to 0)");
    }
    require_positive("GaussianPolicy initial_std", config.initial_std);
    // A floor of 0 would let sigma underflow to 0 once softplus(rho) does (log pi infinite): min_std > 0.
    require_positive("GaussianPolicy min_std", config.min_std);
    require(config.initial_std > config.min_std, "GaussianPolicy initial_std ", config.initial_std,
            " must exceed min_std ", config.min_std);
    layout_ = MlpLayout::make(observation_dim, config.hidden, action_low.size(), config.hidden_activation,
                              Activation::tanh);
    mid_ = (0.5 * (action_low + action_high)).transpose().template cast<Scalar>();
    half_ = (0.5 * (action_high - action_low)).transpose().template cast<Scalar>();
    min_std_ = static_cast<Scalar>(config.min_std);
    // sigma_j >= half_j * min_std in Scalar (rounding is monotone), so that product must not round to 0.
    for (Index j = 0; j < action_dim(); ++j) {
      require(half_(j) * min_std_ > Scalar(0), "GaussianPolicy min_std ", config.min_std, " times the half-width ",
              static_cast<double>(half_(j)), " of action entry ", j,
              " rounds to 0 in the policy's scalar type (the standard deviation could underflow to 0)");
    }
    parameters_ = VectorS::Zero(layout_.parameter_count() + action_dim());
    detail::initialize_parameters(layout_, parameters_.data(), gen, config.init);
    rho().setConstant(static_cast<Scalar>(inverse_softplus(config.initial_std - config.min_std)));
    for (Index j = 0; j < action_dim(); ++j) {
      const Scalar s = sigma_of(j);
      require(std::isfinite(static_cast<double>(s)) && s > Scalar(0), "GaussianPolicy initial standard deviation of ",
              "action entry ", j, " is ", static_cast<double>(s), " (initial_std ", config.initial_std,
              " times the half-width ", static_cast<double>(half_(j)), " must be positive and finite)");
    }
    normalization_.reset(observation_dim);
    single_.configure(layout_, 1);
  }

  // --- dial::Policy -------------------------------------------------------------------------------------------
  [[nodiscard]] Index observation_dim() const noexcept { return layout_.input_dim(); }
  [[nodiscard]] Index action_dim() const noexcept { return layout_.output_dim(); }

  /// a ~ pi(.|obs), written into `action_out` (no allocation).
  void act(VectorCRef obs, Generator& gen, VectorRef action_out) const {
    require_dimension("GaussianPolicy::act action_out", action_out.size(), action_dim());
    mean_single(obs);  // checks the observation and the parameter vector's size (sigma_of reads it too)
    for (Index j = 0; j < action_dim(); ++j) {
      action_out(j) = static_cast<double>(single_.mean(0, j)) + static_cast<double>(sigma_of(j)) * gen.normal();
    }
  }

  /// The mode mu(obs).
  void act_deterministic(VectorCRef obs, VectorRef action_out) const {
    require_dimension("GaussianPolicy::act_deterministic action_out", action_out.size(), action_dim());
    mean_single(obs);
    // Element by element: a packet assignment into a Ref bound to a 1-element action trips g++ 12's
    // -Warray-bounds on the (never executed) vector path.
    for (Index j = 0; j < action_dim(); ++j) action_out(j) = static_cast<double>(single_.mean(0, j));
  }

  /// log pi(action | obs).
  [[nodiscard]] double log_prob(VectorCRef obs, VectorCRef action) const {
    require_dimension("GaussianPolicy::log_prob action", action.size(), action_dim());
    evaluate(obs.transpose(), action.transpose(), single_, single_.log_prob.head(1));
    return static_cast<double>(single_.log_prob(0));
  }

  /// log pi for each row of (observations, actions) into `out` (size = rows).
  void log_prob(MatrixCRef observations, MatrixCRef actions, VectorRef out) const {
    require_dimension("GaussianPolicy::log_prob output", out.size(), observations.rows());
    const Index rows = std::max<Index>(observations.rows(), 1);  // an empty batch still needs a workspace
    if (batch_.mlp.max_batch() < rows) batch_.configure(layout_, rows);
    evaluate(observations, actions, batch_, batch_.log_prob.head(observations.rows()));
    out = batch_.log_prob.head(observations.rows()).template cast<double>();
  }

  // --- training interface -------------------------------------------------------------------------------------
  [[nodiscard]] Workspace make_workspace(Index max_batch) const {
    Workspace ws;
    ws.configure(layout_, max_batch);
    return ws;
  }

  /// Batched log pi(actions | observations) into `log_prob_out`; keeps what backward() needs in `ws`.
  template <class Obs, class Act>
  void evaluate(const Eigen::MatrixBase<Obs>& observations, const Eigen::MatrixBase<Act>& actions, Workspace& ws,
                Eigen::Ref<VectorS> log_prob_out) const {
    const Index n = observations.rows();
    require_dimension("GaussianPolicy actions rows", actions.rows(), n);
    require_dimension("GaussianPolicy actions columns", actions.cols(), action_dim());
    require_dimension("GaussianPolicy log-prob output", log_prob_out.size(), n);
    require_dimension("GaussianPolicy observations columns", observations.cols(), observation_dim());
    check_parameters();
    detail::mlp_forward(layout_, parameters_.data(), normalization_.apply(observations), ws.mlp);
    auto act = Eigen::Map<MatrixS>(ws.actions.data(), n, action_dim());
    act = actions.template cast<Scalar>();
    require_all_finite("GaussianPolicy actions", act);
    auto mean = Eigen::Map<MatrixS>(ws.mean.data(), n, action_dim());
    mean = (ws.mlp.output().array().rowwise() * half_.array()).matrix().rowwise() + mid_;
    for (Index j = 0; j < action_dim(); ++j) ws.sigma(j) = sigma_of(j);
    const Scalar constant = log_normalizer(ws.sigma);
    log_prob_out.array() =
        Scalar(-0.5) * ((act - mean).array().rowwise() / ws.sigma.array()).square().rowwise().sum() - constant;
  }

  /// After evaluate(…, ws): adds to `grad` (size parameter_count()) the gradient of
  ///   sum_i log_prob_coef_i * log pi(a_i|s_i) + entropy_coef * H(pi),
  /// where H is the (state-independent) entropy of one action. No allocation.
  void backward(Workspace& ws, const Eigen::Ref<const VectorS>& log_prob_coef, Scalar entropy_coef,
                Eigen::Ref<VectorS> grad) const {
    detail::check_workspace(layout_, ws.mlp, "GaussianPolicy::backward");
    const Index n = ws.mlp.batch();
    require_dimension("GaussianPolicy::backward coefficients", log_prob_coef.size(), n);
    check_parameters();
    require_dimension("GaussianPolicy::backward gradient", grad.size(), parameter_count());
    require_all_finite("GaussianPolicy::backward coefficients", log_prob_coef);
    require_finite("GaussianPolicy::backward entropy_coef", static_cast<double>(entropy_coef));
    const RowS& sigma = ws.sigma;
    auto act = Eigen::Map<const MatrixS>(ws.actions.data(), n, action_dim());
    auto mean = Eigen::Map<const MatrixS>(ws.mean.data(), n, action_dim());
    auto g = Eigen::Map<MatrixS>(ws.grad_output.data(), n, action_dim());
    // d log pi / d mu_j = (a_j - mu_j) / sigma_j^2 and d mu_j / d tanh_j = half_j.
    ws.scale = (half_.array() / sigma.array().square()).matrix();
    g = ((act - mean).array().rowwise() * ws.scale.array()).matrix();
    g.array().colwise() *= log_prob_coef.array();
    detail::mlp_backward(layout_, parameters_.data(), ws.mlp, g, grad.data(), false);
    // d log pi / d sigma_j = (a_j - mu_j)^2 / sigma_j^3 - 1 / sigma_j; d sigma_j / d rho_j = half_j sigmoid(rho_j);
    // d H / d sigma_j = 1 / sigma_j.
    auto grad_rho = grad.tail(action_dim());
    for (Index j = 0; j < action_dim(); ++j) {
      const Scalar s = sigma(j);
      const Scalar z2sum = (log_prob_coef.array() * (act.col(j) - mean.col(j)).array().square()).sum();
      const Scalar dsigma = z2sum / (s * s * s) - log_prob_coef.sum() / s + entropy_coef / s;
      grad_rho(j) += dsigma * half_(j) * sigmoid(rho()(j));
    }
  }

  /// Entropy of pi(.|s) (the same for every s): sum_j (1/2 + 1/2 log(2 pi) + log sigma_j).
  [[nodiscard]] double entropy() const {
    check_parameters();
    double h = 0.5 * static_cast<double>(action_dim()) * (1.0 + std::log(2.0 * std::numbers::pi));
    for (Index j = 0; j < action_dim(); ++j) h += std::log(static_cast<double>(sigma_of(j)));
    return h;
  }

  /// Standard deviation of action dimension j (InvalidArgument unless 0 <= j < action_dim()).
  [[nodiscard]] Scalar stddev(Index j) const {
    require(j >= 0 && j < action_dim(), "GaussianPolicy::stddev action index must lie in [0, ", action_dim() - 1,
            "], got ", j);
    check_parameters();
    return sigma_of(j);
  }
  [[nodiscard]] Vector stddev() const {
    check_parameters();
    Vector out(action_dim());
    for (Index j = 0; j < action_dim(); ++j) out(j) = static_cast<double>(sigma_of(j));
    return out;
  }

  /// The network's parameters and the action_dim() softplus parameters of the standard deviation.
  [[nodiscard]] Index parameter_count() const noexcept { return layout_.parameter_count() + action_dim(); }
  /// The flat parameters (the network's, then rho()). Their values may be changed freely; their size must stay
  /// parameter_count(): every pass checks it (DimensionError) before reading them.
  [[nodiscard]] VectorS& parameters() noexcept { return parameters_; }
  [[nodiscard]] const VectorS& parameters() const noexcept { return parameters_; }
  /// The state-independent softplus parameters of the standard deviation (the tail of parameters()).
  [[nodiscard]] auto rho() { return parameters_.tail(action_dim()); }
  [[nodiscard]] auto rho() const { return parameters_.tail(action_dim()); }
  [[nodiscard]] const MlpLayout& layout() const noexcept { return layout_; }
  [[nodiscard]] const GaussianPolicyConfig& config() const noexcept { return config_; }
  [[nodiscard]] Vector action_low() const { return (mid_ - half_).transpose().template cast<double>(); }
  [[nodiscard]] Vector action_high() const { return (mid_ + half_).transpose().template cast<double>(); }
  /// The box's centre and half-width as the policy holds them (in Scalar; the box is mid -+ half).
  [[nodiscard]] const RowS& action_mid() const noexcept { return mid_; }
  [[nodiscard]] const RowS& action_half() const noexcept { return half_; }

  [[nodiscard]] InputNormalization<Scalar>& input_normalization() noexcept { return normalization_; }
  [[nodiscard]] const InputNormalization<Scalar>& input_normalization() const noexcept { return normalization_; }

 private:
  // The standard deviation of action entry j, 0 <= j < action_dim() (unchecked).
  [[nodiscard]] Scalar sigma_of(Index j) const { return half_(j) * (softplus(rho()(j)) + min_std_); }
  // sum_j log sigma_j + (d/2) log(2 pi)
  [[nodiscard]] Scalar log_normalizer(const RowS& sigma) const {
    return sigma.array().log().sum() +
           static_cast<Scalar>(0.5 * static_cast<double>(action_dim()) * std::log(2.0 * std::numbers::pi));
  }
  void check_parameters() const {
    require_dimension("GaussianPolicy parameters (resized through parameters())", parameters_.size(),
                      parameter_count());
  }
  void mean_single(VectorCRef obs) const {
    require_dimension("GaussianPolicy observation", obs.size(), observation_dim());
    check_parameters();
    detail::mlp_forward(layout_, parameters_.data(), normalization_.apply(obs.transpose()), single_.mlp);
    single_.mean.row(0) = (single_.mlp.output().row(0).array() * half_.array()).matrix() + mid_;
  }

  GaussianPolicyConfig config_{};
  MlpLayout layout_;
  RowS mid_, half_;
  Scalar min_std_ = Scalar(0);
  VectorS parameters_;
  InputNormalization<Scalar> normalization_;
  mutable Workspace single_;
  mutable Workspace batch_;
};

}  // namespace dial::nn
