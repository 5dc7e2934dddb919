// Element-wise activations of dial's networks (identity, ReLU, tanh, softplus, sigmoid) and their derivatives.
// Reference: paper Section "Implementation details" (ReLU hidden units, tanh mean, softplus scale); DESIGN 4.4.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <string_view>

#include "dial/core/error.hpp"

namespace dial::nn {

/// The activation applied after a layer's affine map.
enum class Activation { identity, relu, tanh, softplus, sigmoid };

[[nodiscard]] constexpr std::string_view to_string(Activation a) noexcept {
  switch (a) {
    case Activation::identity: return "identity";
    case Activation::relu: return "relu";
    case Activation::tanh: return "tanh";
    case Activation::softplus: return "softplus";
    case Activation::sigmoid: return "sigmoid";
  }
  return "unknown";
}

/// The activation with the given code (its enumerator's position, as stored in parameter files).
[[nodiscard]] inline Activation activation_from_code(int code) {
  require(code >= 0 && code <= 4, "activation code must lie in [0, 4], got ", code);
  return static_cast<Activation>(code);
}

/// softplus(x) = log(1 + exp(x)), evaluated without overflow: max(x, 0) + log1p(exp(-|x|)).
template <class Scalar>
[[nodiscard]] inline Scalar softplus(Scalar x) noexcept {
  using std::abs, std::exp, std::log1p;
  return (x > Scalar(0) ? x : Scalar(0)) + log1p(exp(-abs(x)));
}

/// The logistic function 1 / (1 + exp(-x)), the derivative of softplus; stable for large |x|.
template <class Scalar>
[[nodiscard]] inline Scalar sigmoid(Scalar x) noexcept {
  using std::exp;
  if (x >= Scalar(0)) return Scalar(1) / (Scalar(1) + exp(-x));
  const Scalar e = exp(x);
  return e / (Scalar(1) + e);
}

/// Inverse of softplus on (0, inf): log(expm1(y)), written as y + log(-expm1(-y)) for large y.
template <class Scalar>
[[nodiscard]] inline Scalar inverse_softplus(Scalar y) {
  using std::expm1, std::log;
  require_positive("inverse_softplus argument", static_cast<double>(y));
  return y > Scalar(20) ? y + log(-expm1(-y)) : log(expm1(y));
}

/// out = activation(z), element-wise. `out` may alias `z`.
template <class DerivedZ, class DerivedOut>
void activate(Activation a, const Eigen::MatrixBase<DerivedZ>& z, const Eigen::MatrixBase<DerivedOut>& out_) {
  using Scalar = typename DerivedZ::Scalar;
  auto& out = const_cast<Eigen::MatrixBase<DerivedOut>&>(out_).derived();
  switch (a) {
    case Activation::identity: out = z; return;
    case Activation::relu: out = z.cwiseMax(Scalar(0)); return;
    case Activation::tanh: out = z.array().tanh().matrix(); return;
    case Activation::softplus: out = z.unaryExpr([](Scalar x) { return softplus(x); }); return;
    case Activation::sigmoid: out = z.unaryExpr([](Scalar x) { return sigmoid(x); }); return;
  }
}

/// grad_z = grad_a * activation'(z), element-wise, from the layer's output a = activation(z) alone (every
/// derivative here is a function of a: relu' = [a > 0], tanh' = 1 - a^2, sigmoid' = a (1 - a),
/// softplus' = sigmoid(z) = 1 - exp(-a)), so a forward pass keeps one buffer per layer. `grad_z` may alias `grad_a`.
template <class DerivedA, class DerivedG, class DerivedOut>
void activation_backward(Activation act, const Eigen::MatrixBase<DerivedA>& a, const Eigen::MatrixBase<DerivedG>& grad_a,
                         const Eigen::MatrixBase<DerivedOut>& grad_z_) {
  using Scalar = typename DerivedA::Scalar;
  auto& grad_z = const_cast<Eigen::MatrixBase<DerivedOut>&>(grad_z_).derived();
  switch (act) {
    case Activation::identity: grad_z = grad_a; return;
    case Activation::relu: grad_z = (a.array() > Scalar(0)).select(grad_a.array(), Scalar(0)).matrix(); return;
    case Activation::tanh: grad_z = (grad_a.array() * (Scalar(1) - a.array().square())).matrix(); return;
    case Activation::softplus:
      grad_z = grad_a.binaryExpr(a, [](Scalar g, Scalar y) { return -g * std::expm1(-y); });
      return;
    case Activation::sigmoid: grad_z = (grad_a.array() * a.array() * (Scalar(1) - a.array())).matrix(); return;
  }
}

}  // namespace dial::nn
