// Multi-layer perceptron on Eigen: batched forward/backward (samples as rows), caller-owned workspaces, seeded init.
// Reference: paper Section "Implementation details" (two layers of 256 ReLU units); DESIGN 4.2 and 4.4; docs/learning.md.
#pragma once

#include <Eigen/Core>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/types.hpp"
#include "dial/nn/activations.hpp"
#include "dial/nn/gemm.hpp"

namespace dial::nn {

/// Architecture of an MLP: layer widths (input first, output last) and one activation per affine layer.
/// The parameters of layer l (1-based) are stored contiguously in one flat vector: the weight W_l as a
/// row-major (width_{l-1} x width_l) block, then the bias b_l; a layer computes a_l = act_l(a_{l-1} W_l + b_l)
/// on row-major batches (one sample per row).
class MlpLayout {
 public:
  MlpLayout() = default;

  /// `widths` = {input, hidden..., output}; `activations` has widths.size() - 1 entries.
  MlpLayout(std::vector<Index> widths, std::vector<Activation> activations)
      : widths_(std::move(widths)), activations_(std::move(activations)) {
    require(widths_.size() >= 2, "MlpLayout needs at least an input and an output width, got ", widths_.size(),
            " widths");
    require<DimensionError>(activations_.size() + 1 == widths_.size(), "MlpLayout has ", activations_.size(),
                            " activations for ", widths_.size() - 1, " layers");
    for (std::size_t i = 0; i < widths_.size(); ++i) {
      require(widths_[i] > 0, "MlpLayout width ", i, " must be positive, got ", widths_[i]);
    }
    for (std::size_t l = 0; l < activations_.size(); ++l) {
      const int code = static_cast<int>(activations_[l]);
      require(code >= 0 && code <= 4, "MlpLayout activation ", l + 1, " has an unknown code ", code,
              " (must lie in [0, 4])");
    }
    offsets_.resize(widths_.size());
    Index offset = 0;
    for (std::size_t l = 1; l < widths_.size(); ++l) {
      offsets_[l] = offset;
      require(add_layer_parameters(offset, widths_[l - 1], widths_[l]), "MlpLayout parameter count overflows at layer ",
              l, " (widths ", widths_[l - 1], " x ", widths_[l], ")");
    }
    parameter_count_ = offset;
    max_width_ = *std::max_element(widths_.begin(), widths_.end());
  }

  /// count += in * out + out, the weights and bias of a layer from width `in` to width `out`; false (count then
  /// unspecified) where that overflows Index. The constructor counts with it, and so do file loaders that check a
  /// parameter block against a stored layout before building the network.
  [[nodiscard]] static bool add_layer_parameters(Index& count, Index in, Index out) noexcept {
    Index weights = 0, with_bias = 0;
    return !__builtin_mul_overflow(in, out, &weights) && !__builtin_add_overflow(weights, out, &with_bias) &&
           !__builtin_add_overflow(count, with_bias, &count);
  }

  /// input -> hidden... -> output, the same activation on every hidden layer.
  static MlpLayout make(Index input, const std::vector<Index>& hidden, Index output, Activation hidden_activation,
                        Activation output_activation) {
    std::vector<Index> widths{input};
    widths.insert(widths.end(), hidden.begin(), hidden.end());
    widths.push_back(output);
    std::vector<Activation> acts(hidden.size(), hidden_activation);
    acts.push_back(output_activation);
    return MlpLayout(std::move(widths), std::move(acts));
  }

  [[nodiscard]] Index input_dim() const noexcept { return widths_.empty() ? 0 : widths_.front(); }
  [[nodiscard]] Index output_dim() const noexcept { return widths_.empty() ? 0 : widths_.back(); }
  /// Number of affine layers (hidden layers + 1).
  [[nodiscard]] Index layer_count() const noexcept { return widths_.empty() ? 0 : Index(widths_.size()) - 1; }
  [[nodiscard]] Index parameter_count() const noexcept { return parameter_count_; }
  [[nodiscard]] Index max_width() const noexcept { return max_width_; }
  /// Width of layer l (0 = input); InvalidArgument unless 0 <= l <= layer_count().
  [[nodiscard]] Index width(Index l) const {
    require(l >= 0 && l <= layer_count(), "MlpLayout::width layer index must lie in [0, ", layer_count(), "], got ", l);
    return widths_[static_cast<std::size_t>(l)];
  }
  /// Activation of affine layer l (1-based); InvalidArgument unless 1 <= l <= layer_count().
  [[nodiscard]] Activation activation(Index l) const {
    check_affine("MlpLayout::activation", l);
    return activations_[static_cast<std::size_t>(l - 1)];
  }
  /// Offsets of W_l and b_l in the flat parameter vector; InvalidArgument unless 1 <= l <= layer_count().
  [[nodiscard]] Index weight_offset(Index l) const {
    check_affine("MlpLayout::weight_offset", l);
    return offsets_[static_cast<std::size_t>(l)];
  }
  [[nodiscard]] Index bias_offset(Index l) const {
    check_affine("MlpLayout::bias_offset", l);
    return offsets_[static_cast<std::size_t>(l)] + widths_[static_cast<std::size_t>(l - 1)] *
                                                       widths_[static_cast<std::size_t>(l)];
  }
  [[nodiscard]] const std::vector<Index>& widths() const noexcept { return widths_; }
  [[nodiscard]] const std::vector<Activation>& activations() const noexcept { return activations_; }
  /// Multiply-adds of one forward pass per sample (the backward pass costs about twice as many).
  [[nodiscard]] Index multiply_adds() const noexcept {
    Index total = 0;
    for (std::size_t l = 1; l < widths_.size(); ++l) total += widths_[l - 1] * widths_[l];
    return total;
  }

  friend bool operator==(const MlpLayout& a, const MlpLayout& b) {
    return a.widths_ == b.widths_ && a.activations_ == b.activations_;
  }

 private:
  void check_affine(const char* what, Index l) const {
    require(l >= 1 && l <= layer_count(), what, " layer index must lie in [1, ", layer_count(), "], got ", l);
  }

  std::vector<Index> widths_;
  std::vector<Activation> activations_;
  std::vector<Index> offsets_;
  Index parameter_count_ = 0;
  Index max_width_ = 0;
};

/// Buffers of one batched forward/backward pass: the output of every layer (the input copied into layer 0)
/// and two gradient buffers, all sized for `max_batch` rows at set-up. forward/backward then never allocate.
template <class Scalar>
class MlpWorkspace {
 public:
  using MatrixS = MatrixOf<Scalar>;

  MlpWorkspace() = default;
  MlpWorkspace(const MlpLayout& layout, Index max_batch) { configure(layout, max_batch); }

  /// Sizes the buffers for batches of at most `max_batch` rows (allocates; do it at set-up).
  void configure(const MlpLayout& layout, Index max_batch) {
    require(max_batch > 0, "MlpWorkspace max_batch must be positive, got ", max_batch);
    require(layout.layer_count() > 0, "MlpWorkspace needs a non-empty layout");
    layers_.resize(static_cast<std::size_t>(layout.layer_count() + 1));
    for (Index l = 0; l <= layout.layer_count(); ++l) {
      layers_[static_cast<std::size_t>(l)].resize(max_batch, layout.width(l));
    }
    for (auto& d : delta_) d.resize(max_batch, layout.max_width());
    max_batch_ = max_batch;
    batch_ = 0;
  }

  [[nodiscard]] Index max_batch() const noexcept { return max_batch_; }
  /// Rows of the last forward pass.
  [[nodiscard]] Index batch() const noexcept { return batch_; }

  /// Whether configure() was called (a default-constructed workspace is not).
  [[nodiscard]] bool configured() const noexcept { return !layers_.empty(); }
  /// Number of layer buffers (layer_count() + 1 of the layout it was configured for; 0 before configure()).
  [[nodiscard]] Index buffer_count() const noexcept { return Index(layers_.size()); }
  /// Whether the buffers have the shapes configure(layout, ·) gives (so forward/backward may use them).
  [[nodiscard]] bool matches(const MlpLayout& layout) const noexcept {
    if (layout.layer_count() == 0 || Index(layers_.size()) != layout.layer_count() + 1) return false;
    for (std::size_t l = 0; l < layers_.size(); ++l) {
      if (layers_[l].rows() != max_batch_ || layers_[l].cols() != layout.widths()[l]) return false;
    }
    for (const auto& d : delta_) {
      if (d.rows() != max_batch_ || d.cols() < layout.max_width()) return false;
    }
    return true;
  }

  /// Output of layer l (0 = the input) for the last forward pass, batch() rows.
  [[nodiscard]] Eigen::Map<const MatrixS> layer(Index l) const {
    require(configured(), "MlpWorkspace::layer on a workspace that was never configured");
    require(l >= 0 && l < Index(layers_.size()), "MlpWorkspace::layer index must lie in [0, ", Index(layers_.size()) - 1,
            "], got ", l);
    const MatrixS& m = layers_[static_cast<std::size_t>(l)];
    return Eigen::Map<const MatrixS>(m.data(), batch_, m.cols());
  }
  /// The network's output for the last forward pass (batch() x output_dim).
  [[nodiscard]] Eigen::Map<const MatrixS> output() const {
    require(configured(), "MlpWorkspace::output on a workspace that was never configured");
    return layer(Index(layers_.size()) - 1);
  }
  /// d loss / d input (batch() x input_dim), valid only after a backward pass that asked for it
  /// (input_gradient = true) and before the next forward or backward pass.
  [[nodiscard]] Eigen::Map<const MatrixS> input_gradient() const {
    require(configured(), "MlpWorkspace::input_gradient on a workspace that was never configured");
    return Eigen::Map<const MatrixS>(delta_[input_gradient_slot_].data(), batch_, layers_.front().cols());
  }

  // Internal access for the forward/backward functions.
  Eigen::Map<MatrixS> layer_buffer(Index l, Index rows) {
    MatrixS& m = layers_[static_cast<std::size_t>(l)];
    return Eigen::Map<MatrixS>(m.data(), rows, m.cols());
  }
  Eigen::Map<MatrixS> delta_buffer(int slot, Index rows, Index cols) {
    return Eigen::Map<MatrixS>(delta_[slot].data(), rows, cols);
  }
  void set_batch(Index rows) noexcept { batch_ = rows; }
  void set_input_gradient_slot(int slot) noexcept { input_gradient_slot_ = slot; }

 private:
  std::vector<MatrixS> layers_;
  MatrixS delta_[2];
  Index max_batch_ = 0;
  Index batch_ = 0;
  int input_gradient_slot_ = 0;
};

/// Weight initialisation. `pytorch_default` is torch.nn.Linear's: W and b ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
/// `orthogonal` (the default, as in the PPO implementations of OpenAI baselines, Stable-Baselines3 and CleanRL)
/// draws each W as `gain` times a random orthogonal matrix (QR of a standard normal matrix, signs fixed by
/// diag(R), as torch.nn.init.orthogonal_) with gain sqrt(2) on hidden layers and `output_gain` on the last,
/// and zero biases.
struct Initialization {
  enum class Scheme { orthogonal, pytorch_default };
  Scheme scheme = Scheme::orthogonal;
  double hidden_gain = 1.4142135623730951;  // sqrt(2), for ReLU
  double output_gain = 1.0;

  /// InvalidArgument on an unknown scheme or a non-finite gain.
  void validate() const {
    const int code = static_cast<int>(scheme);
    require(code == 0 || code == 1, "Initialization scheme has an unknown code ", code, " (must be 0 or 1)");
    require_finite("Initialization hidden_gain", hidden_gain);
    require_finite("Initialization output_gain", output_gain);
  }
};

namespace detail {

template <class Scalar>
void initialize_parameters(const MlpLayout& layout, Scalar* params, Generator& gen, const Initialization& init) {
  init.validate();
  for (Index l = 1; l <= layout.layer_count(); ++l) {
    const Index fan_in = layout.width(l - 1), fan_out = layout.width(l);
    Eigen::Map<MatrixOf<Scalar>> w(params + layout.weight_offset(l), fan_in, fan_out);
    Eigen::Map<VectorOf<Scalar>> b(params + layout.bias_offset(l), fan_out);
    if (init.scheme == Initialization::Scheme::pytorch_default) {
      const double bound = 1.0 / std::sqrt(static_cast<double>(fan_in));
      for (Index i = 0; i < fan_in; ++i)
        for (Index j = 0; j < fan_out; ++j) w(i, j) = static_cast<Scalar>(gen.uniform(-bound, bound));
      for (Index j = 0; j < fan_out; ++j) b(j) = static_cast<Scalar>(gen.uniform(-bound, bound));
      continue;
    }
    const double gain = l == layout.layer_count() ? init.output_gain : init.hidden_gain;
    const Index rows = std::max(fan_in, fan_out), cols = std::min(fan_in, fan_out);
    Eigen::MatrixXd g(rows, cols);
    for (Index j = 0; j < cols; ++j)
      for (Index i = 0; i < rows; ++i) g(i, j) = gen.normal();
    Eigen::HouseholderQR<Eigen::MatrixXd> qr(g);
    Eigen::MatrixXd q = qr.householderQ() * Eigen::MatrixXd::Identity(rows, cols);
    const Eigen::MatrixXd r = qr.matrixQR().topRows(cols).template triangularView<Eigen::Upper>();
    for (Index j = 0; j < cols; ++j) {
      if (r(j, j) < 0) q.col(j) = -q.col(j);
    }
    if (fan_in >= fan_out) {
      w = (gain * q).template cast<Scalar>();
    } else {
      w = (gain * q.transpose()).template cast<Scalar>();
    }
    b.setZero();
  }
}

/// DimensionError unless `ws` was configured for `layout` (a workspace of another layout would be overrun).
template <class Scalar>
void check_workspace(const MlpLayout& layout, const MlpWorkspace<Scalar>& ws, const char* what) {
  if (ws.matches(layout)) return;
  if (!ws.configured()) throw DimensionError(message(what, ": the workspace was never configured (call configure)"));
  std::ostringstream got, expected;
  for (Index l = 0; l < ws.buffer_count(); ++l) got << (l ? " " : "") << ws.layer(l).cols();
  for (std::size_t l = 0; l < layout.widths().size(); ++l) expected << (l ? " " : "") << layout.widths()[l];
  throw DimensionError(message(what, ": the workspace has layer widths {", got.str(), "}, the network {",
                               expected.str(), "} (use a workspace made for this network)"));
}

template <class Scalar, class In>
void mlp_forward(const MlpLayout& layout, const Scalar* params, const Eigen::MatrixBase<In>& input,
                 MlpWorkspace<Scalar>& ws) {
  const Index n = input.rows();
  require_dimension("MLP input columns", input.cols(), layout.input_dim());
  check_workspace(layout, ws, "MLP forward");
  require<DimensionError>(n <= ws.max_batch(), "MLP batch of ", n, " rows exceeds the workspace's ", ws.max_batch());
  auto a0 = ws.layer_buffer(0, n);
  a0 = input.template cast<Scalar>();
  require_all_finite("MLP input", a0);
  for (Index l = 1; l <= layout.layer_count(); ++l) {
    const Index in = layout.width(l - 1), out = layout.width(l);
    Eigen::Map<const MatrixOf<Scalar>> w(params + layout.weight_offset(l), in, out);
    Eigen::Map<const Eigen::Matrix<Scalar, 1, Eigen::Dynamic>> b(params + layout.bias_offset(l), out);
    auto prev = ws.layer_buffer(l - 1, n);
    auto z = ws.layer_buffer(l, n);
    gemm(prev, w, z, false);
    z.rowwise() += b;
    activate(layout.activation(l), z, z);
  }
  ws.set_batch(n);
}

template <class Scalar, class G>
void mlp_backward(const MlpLayout& layout, const Scalar* params, MlpWorkspace<Scalar>& ws,
                  const Eigen::MatrixBase<G>& grad_output, Scalar* grad, bool input_gradient) {
  check_workspace(layout, ws, "MLP backward");
  const Index n = ws.batch();
  require<DimensionError>(grad_output.rows() == n && grad_output.cols() == layout.output_dim(),
                          "MLP output gradient is ", grad_output.rows(), " x ", grad_output.cols(), ", expected ", n,
                          " x ", layout.output_dim());
  int slot = 0;
  auto top = ws.delta_buffer(slot, n, layout.output_dim());
  top = grad_output.template cast<Scalar>();
  for (Index l = layout.layer_count(); l >= 1; --l) {
    const Index in = layout.width(l - 1), out = layout.width(l);
    auto dz = ws.delta_buffer(slot, n, out);
    activation_backward(layout.activation(l), ws.layer_buffer(l, n), dz, dz);
    Eigen::Map<const MatrixOf<Scalar>> w(params + layout.weight_offset(l), in, out);
    Eigen::Map<MatrixOf<Scalar>> gw(grad + layout.weight_offset(l), in, out);
    Eigen::Map<Eigen::Matrix<Scalar, 1, Eigen::Dynamic>> gb(grad + layout.bias_offset(l), out);
    gemm(ws.layer_buffer(l - 1, n).transpose(), dz, gw, true);
    gb += dz.colwise().sum();
    if (l > 1 || input_gradient) {
      auto da = ws.delta_buffer(1 - slot, n, in);
      gemm(dz, w.transpose(), da, false);
      slot = 1 - slot;
    }
  }
  ws.set_input_gradient_slot(slot);
}

}  // namespace detail

/// A fully connected network with its parameters in one flat vector (layout in MlpLayout).
/// forward(input, ws) writes every layer's output into the caller's workspace; backward(ws, dL/doutput, grad)
/// adds dL/dparameters to `grad` (zero it first for a fresh gradient). Both are allocation-free once the
/// workspace is configured, and const: one network can serve several workspaces (one per thread).
template <class Scalar = double>
class Mlp {
 public:
  using scalar_type = Scalar;
  using MatrixS = MatrixOf<Scalar>;
  using VectorS = VectorOf<Scalar>;

  Mlp() = default;
  /// A network with all parameters zero; call initialize().
  explicit Mlp(MlpLayout layout) : layout_(std::move(layout)), parameters_(VectorS::Zero(layout_.parameter_count())) {}
  Mlp(MlpLayout layout, Generator& gen, const Initialization& init = {}) : Mlp(std::move(layout)) {
    initialize(gen, init);
  }

  /// Draws fresh parameters from `gen` (see Initialization).
  void initialize(Generator& gen, const Initialization& init = {}) {
    detail::initialize_parameters(layout_, parameters_.data(), gen, init);
  }

  [[nodiscard]] const MlpLayout& layout() const noexcept { return layout_; }
  [[nodiscard]] Index input_dim() const noexcept { return layout_.input_dim(); }
  [[nodiscard]] Index output_dim() const noexcept { return layout_.output_dim(); }
  [[nodiscard]] Index parameter_count() const noexcept { return layout_.parameter_count(); }

  /// The flat parameters (layout above). Their values may be changed freely; their size must stay
  /// parameter_count(): every pass and view checks it (DimensionError) before reading them.
  [[nodiscard]] VectorS& parameters() noexcept { return parameters_; }
  [[nodiscard]] const VectorS& parameters() const noexcept { return parameters_; }

  /// Weight of affine layer l (1-based), width(l-1) x width(l), a view into parameters().
  [[nodiscard]] Eigen::Map<MatrixS> weight(Index l) {
    check_layer(l);
    return Eigen::Map<MatrixS>(parameters_.data() + layout_.weight_offset(l), layout_.width(l - 1), layout_.width(l));
  }
  [[nodiscard]] Eigen::Map<const MatrixS> weight(Index l) const {
    check_layer(l);
    return Eigen::Map<const MatrixS>(parameters_.data() + layout_.weight_offset(l), layout_.width(l - 1),
                                     layout_.width(l));
  }
  [[nodiscard]] Eigen::Map<VectorS> bias(Index l) {
    check_layer(l);
    return Eigen::Map<VectorS>(parameters_.data() + layout_.bias_offset(l), layout_.width(l));
  }
  [[nodiscard]] Eigen::Map<const VectorS> bias(Index l) const {
    check_layer(l);
    return Eigen::Map<const VectorS>(parameters_.data() + layout_.bias_offset(l), layout_.width(l));
  }

  /// A workspace for batches of up to `max_batch` rows.
  [[nodiscard]] MlpWorkspace<Scalar> make_workspace(Index max_batch) const { return {layout_, max_batch}; }

  /// Forward pass over the rows of `input` (any scalar type; converted to Scalar). Throws DimensionError on a
  /// wrong column count or a batch larger than the workspace, InvalidArgument on a non-finite input.
  template <class In>
  void forward(const Eigen::MatrixBase<In>& input, MlpWorkspace<Scalar>& ws) const {
    check_parameters();
    detail::mlp_forward(layout_, parameters_.data(), input, ws);
  }

  /// Backward pass of the last forward(…, ws): adds dL/dparameters to `grad` given dL/doutput (ws.batch() x
  /// output_dim). With `input_gradient`, dL/dinput is left in ws.input_gradient().
  template <class G>
  void backward(MlpWorkspace<Scalar>& ws, const Eigen::MatrixBase<G>& grad_output, Eigen::Ref<VectorS> grad,
                bool input_gradient = false) const {
    check_parameters();
    require_dimension("MLP gradient vector", grad.size(), parameter_count());
    detail::mlp_backward(layout_, parameters_.data(), ws, grad_output, grad.data(), input_gradient);
  }

 private:
  void check_parameters() const {
    require_dimension("MLP parameters (resized through parameters())", parameters_.size(), layout_.parameter_count());
  }
  void check_layer(Index l) const {
    check_parameters();
    require(l >= 1 && l <= layout_.layer_count(), "MLP layer index must lie in [1, ", layout_.layer_count(), "], got ",
            l);
  }

  MlpLayout layout_;
  VectorS parameters_;
};

}  // namespace dial::nn
