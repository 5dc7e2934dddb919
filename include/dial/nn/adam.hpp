// Adam optimiser with PyTorch's semantics (bias correction, eps outside the square root) and gradient-norm clipping.
// Reference: Kingma & Ba (2015), "Adam"; torch.optim.Adam and torch.nn.utils.clip_grad_norm_ (PyTorch 2.x); DESIGN 4.4.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"

namespace dial::nn {

/// Adam hyper-parameters, torch.optim.Adam's defaults (weight_decay is L2 added to the gradient, as torch's
/// Adam, not AdamW).
struct AdamConfig {
  double learning_rate = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double epsilon = 1e-8;
  double weight_decay = 0.0;

  void validate() const {
    require_positive("Adam learning_rate", learning_rate);
    require(beta1 >= 0.0 && beta1 < 1.0, "Adam beta1 must lie in [0, 1), got ", beta1);
    require(beta2 >= 0.0 && beta2 < 1.0, "Adam beta2 must lie in [0, 1), got ", beta2);
    require_positive("Adam epsilon", epsilon);
    require_non_negative("Adam weight_decay", weight_decay);
  }
};

/// Adam state (first and second moments, step count) for one flat parameter vector.
/// step() follows torch.optim.Adam (PyTorch 2.x, single-tensor path) operation for operation:
///   t += 1; g += wd * p; m = lerp(m, g, 1-b1) = m + (1-b1)(g - m); v = b2 v + (1-b2) g^2;
///   p -= (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps).
template <class Scalar = double>
class Adam {
 public:
  using VectorS = VectorOf<Scalar>;

  Adam() = default;
  Adam(Index parameter_count, const AdamConfig& config) { configure(parameter_count, config); }

  /// Sizes the moments for `parameter_count` parameters and resets the state (allocates; set-up only).
  void configure(Index parameter_count, const AdamConfig& config) {
    config.validate();
    require(parameter_count >= 0, "Adam parameter_count must be non-negative, got ", parameter_count);
    config_ = config;
    m_ = VectorS::Zero(parameter_count);
    v_ = VectorS::Zero(parameter_count);
    steps_ = 0;
  }

  /// Restarts the moments and the step count (keeps the configuration).
  void reset() noexcept {
    m_.setZero();
    v_.setZero();
    steps_ = 0;
  }

  [[nodiscard]] const AdamConfig& config() const noexcept { return config_; }
  /// Changes the learning rate (for schedules) without resetting the moments.
  void set_learning_rate(double lr) {
    require_positive("Adam learning_rate", lr);
    config_.learning_rate = lr;
  }
  [[nodiscard]] std::int64_t steps() const noexcept { return steps_; }
  [[nodiscard]] const VectorS& first_moment() const noexcept { return m_; }
  [[nodiscard]] const VectorS& second_moment() const noexcept { return v_; }

  /// One descent step: parameters -= Adam(gradient). No allocation. Throws DimensionError on a size
  /// mismatch and NumericalError (before touching anything) when the gradient is not finite.
  void step(Eigen::Ref<VectorS> parameters, const Eigen::Ref<const VectorS>& gradient) {
    require_dimension("Adam parameters", parameters.size(), m_.size());
    require_dimension("Adam gradient", gradient.size(), m_.size());
    if (!gradient.allFinite()) {
      for (Index i = 0; i < gradient.size(); ++i) {
        if (!std::isfinite(static_cast<double>(gradient(i)))) {
          throw NumericalError(message("Adam gradient entry ", i, " is ", static_cast<double>(gradient(i))));
        }
      }
    }
    ++steps_;
    const double t = static_cast<double>(steps_);
    const double bias1 = 1.0 - std::pow(config_.beta1, t);
    const double bias2 = 1.0 - std::pow(config_.beta2, t);
    const auto b1 = static_cast<Scalar>(config_.beta1), b2 = static_cast<Scalar>(config_.beta2);
    const auto step_size = static_cast<Scalar>(config_.learning_rate / bias1);
    const auto bias2_sqrt = static_cast<Scalar>(std::sqrt(bias2));
    const auto eps = static_cast<Scalar>(config_.epsilon);
    const auto wd = static_cast<Scalar>(config_.weight_decay);
    // Array expressions (vectorised by Eigen), in torch's order of operations.
    if (wd != Scalar(0)) {
      m_.array() += (Scalar(1) - b1) * (gradient.array() + wd * parameters.array() - m_.array());
      v_.array() = b2 * v_.array() + (Scalar(1) - b2) * (gradient.array() + wd * parameters.array()).square();
    } else {
      m_.array() += (Scalar(1) - b1) * (gradient.array() - m_.array());
      v_.array() = b2 * v_.array() + (Scalar(1) - b2) * gradient.array().square();
    }
    parameters.array() -= step_size * m_.array() / (v_.array().sqrt() / bias2_sqrt + eps);
  }

 private:
  AdamConfig config_{};
  VectorS m_, v_;
  std::int64_t steps_ = 0;
};

/// torch.nn.utils.clip_grad_norm_ on one flat gradient: total = ||g||_2; when max_norm / (total + 1e-6) < 1 the
/// gradient is scaled by that factor. Returns the norm before clipping. max_norm <= 0 disables clipping.
/// InvalidArgument when max_norm is NaN; NumericalError when the gradient holds a NaN or an infinite entry.
/// Finite entries whose sum of squares overflows the scalar type (float entries of 1e20) get their norm in
/// double, scaled by the largest magnitude, instead of an infinite one that would zero the gradient.
template <class Derived>
double clip_gradient_norm(const Eigen::MatrixBase<Derived>& gradient_, double max_norm) {
  auto& gradient = const_cast<Eigen::MatrixBase<Derived>&>(gradient_);
  using Scalar = typename Derived::Scalar;
  require(!std::isnan(max_norm), "clip_gradient_norm max_norm must not be NaN, got ", max_norm);
  double total = static_cast<double>(gradient.norm());
  if (std::isinf(total)) {
    const double largest = static_cast<double>(gradient.cwiseAbs().maxCoeff());
    require<NumericalError>(std::isfinite(largest), "clip_gradient_norm: the gradient holds an entry of magnitude ",
                            largest);
    total = largest * (gradient.template cast<double>() / largest).norm();
  }
  require<NumericalError>(std::isfinite(total), "clip_gradient_norm: the gradient norm is ", total,
                          " (the gradient holds a NaN)");
  if (max_norm > 0.0) {
    const double coef = max_norm / (total + 1e-6);
    if (coef < 1.0) gradient *= static_cast<Scalar>(coef);
  }
  return total;
}

}  // namespace dial::nn
