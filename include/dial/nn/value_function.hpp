// State-value network V(s) (reward critic or cost critic): an MLP with one linear output and input normalisation.
// Reference: DESIGN 4.4 (value heads for reward and cost, 2x256 ReLU); paper Section "Implementation details".
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/types.hpp"
#include "dial/nn/gaussian_policy.hpp"
#include "dial/nn/mlp.hpp"

namespace dial::nn {

struct ValueFunctionConfig {
  std::vector<Index> hidden{256, 256};
  Activation hidden_activation = Activation::relu;
  /// Orthogonal init, gain sqrt(2) on hidden layers and 1 on the linear output (as the PPO baselines).
  Initialization init{Initialization::Scheme::orthogonal, 1.4142135623730951, 1.0};
};

/// V(s): observation rows in, one value per row out. forward/backward go through a caller-owned
/// MlpWorkspace (make_workspace); predict() evaluates any number of rows in workspace-sized chunks, so it
/// never allocates either.
template <class Scalar = double>
class ValueFunction {
 public:
  using scalar_type = Scalar;
  using VectorS = VectorOf<Scalar>;

  ValueFunction() = default;
  ValueFunction(Index observation_dim, Generator& gen, const ValueFunctionConfig& config = {}) {
    require(observation_dim > 0, "ValueFunction observation_dim must be positive, got ", observation_dim);
    net_ = Mlp<Scalar>(MlpLayout::make(observation_dim, config.hidden, 1, config.hidden_activation,
                                       Activation::identity),
                       gen, config.init);
    normalization_.reset(observation_dim);
  }

  [[nodiscard]] Index observation_dim() const noexcept { return net_.input_dim(); }
  [[nodiscard]] Index parameter_count() const noexcept { return net_.parameter_count(); }
  [[nodiscard]] VectorS& parameters() noexcept { return net_.parameters(); }
  [[nodiscard]] const VectorS& parameters() const noexcept { return net_.parameters(); }
  [[nodiscard]] const Mlp<Scalar>& network() const noexcept { return net_; }
  [[nodiscard]] const MlpLayout& layout() const noexcept { return net_.layout(); }
  [[nodiscard]] InputNormalization<Scalar>& input_normalization() noexcept { return normalization_; }
  [[nodiscard]] const InputNormalization<Scalar>& input_normalization() const noexcept { return normalization_; }

  [[nodiscard]] MlpWorkspace<Scalar> make_workspace(Index max_batch) const { return net_.make_workspace(max_batch); }

  /// Forward pass over at most ws.max_batch() rows; the values are ws.output().col(0).
  template <class Obs>
  void forward(const Eigen::MatrixBase<Obs>& observations, MlpWorkspace<Scalar>& ws) const {
    require_dimension("ValueFunction observations columns", observations.cols(), observation_dim());
    net_.forward(normalization_.apply(observations), ws);
  }

  /// After forward(…, ws): adds sum_i dvalue_i * dV(s_i)/dparameters to `grad`.
  void backward(MlpWorkspace<Scalar>& ws, const Eigen::Ref<const VectorS>& dvalue, Eigen::Ref<VectorS> grad) const {
    require_dimension("ValueFunction::backward coefficients", dvalue.size(), ws.batch());
    net_.backward(ws, dvalue, grad);
  }

  /// V(s) for every row of `observations` into `out`, in chunks of ws.max_batch() rows.
  template <class Obs>
  void predict(const Eigen::MatrixBase<Obs>& observations, MlpWorkspace<Scalar>& ws, Eigen::Ref<VectorS> out) const {
    require_dimension("ValueFunction::predict output", out.size(), observations.rows());
    const Index n = observations.rows();
    if (n == 0) return;
    require_dimension("ValueFunction::predict observations columns", observations.cols(), observation_dim());
    detail::check_workspace(net_.layout(), ws, "ValueFunction::predict");  // also: max_batch() > 0
    for (Index begin = 0; begin < n; begin += ws.max_batch()) {
      const Index rows = std::min(ws.max_batch(), n - begin);
      forward(observations.middleRows(begin, rows), ws);
      out.segment(begin, rows) = ws.output().col(0);
    }
  }

 private:
  Mlp<Scalar> net_;
  InputNormalization<Scalar> normalization_;
};

}  // namespace dial::nn
