// Tests of activations, the tiled GEMM, the MLP (gradients by central differences, init), Adam and clipping.
// Reference: include/dial/nn/{activations,gemm,mlp,adam}.hpp; torch.optim.Adam's update rule; DESIGN 4.4.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <tuple>
#include <vector>

#include "dial/nn/activations.hpp"
#include "dial/nn/adam.hpp"
#include "dial/nn/gemm.hpp"
#include "dial/nn/mlp.hpp"

using dial::Generator;
using dial::Index;
using dial::nn::Activation;
using MatD = dial::MatrixOf<double>;
using VecD = dial::VectorOf<double>;

namespace {

MatD random_matrix(Index rows, Index cols, Generator& gen, double scale = 1.0) {
  MatD m(rows, cols);
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < cols; ++j) m(i, j) = scale * gen.normal();
  return m;
}

const Activation kAll[] = {Activation::identity, Activation::relu, Activation::tanh, Activation::softplus,
                           Activation::sigmoid};

double activation_value(Activation a, double x) {
  Eigen::Matrix<double, 1, 1> z, out;
  z(0) = x;
  dial::nn::activate(a, z, out);
  return out(0);
}

}  // namespace

TEST_CASE("activations: derivatives from the output match central differences", "[nn]") {
  for (Activation a : kAll) {
    for (double x : {-30.0, -3.1, -0.7, 0.4, 1.3, 6.2, 25.0}) {
      Eigen::Matrix<double, 1, 1> z, out, one, dz;
      z(0) = x;
      dial::nn::activate(a, z, out);
      one(0) = 1.0;
      dial::nn::activation_backward(a, out, one, dz);
      const double h = 1e-6;
      const double fd = (activation_value(a, x + h) - activation_value(a, x - h)) / (2 * h);
      INFO(dial::nn::to_string(a) << " at " << x);
      CHECK(dz(0) == Approx(fd).margin(1e-8).epsilon(1e-6));
    }
  }
}

TEST_CASE("activations: softplus is stable and inverse_softplus inverts it", "[nn]") {
  CHECK(dial::nn::softplus(1000.0) == 1000.0);
  CHECK(dial::nn::softplus(-1000.0) == 0.0);
  CHECK(dial::nn::softplus(0.0) == Approx(std::log(2.0)).epsilon(1e-15));
  CHECK(dial::nn::sigmoid(-800.0) == 0.0);
  CHECK(dial::nn::sigmoid(800.0) == 1.0);
  for (double y : {1e-6, 0.01, 0.5, 1.0, 3.0, 19.0, 21.0, 50.0}) {
    CHECK(dial::nn::softplus(dial::nn::inverse_softplus(y)) == Approx(y).epsilon(1e-12));
  }
  CHECK_THROWS_AS(dial::nn::inverse_softplus(0.0), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::nn::activation_from_code(7), dial::InvalidArgument);
}

TEMPLATE_TEST_CASE("gemm: the tiled product equals Eigen's plain product", "[nn]", float, double) {
  using Mat = dial::MatrixOf<TestType>;
  Generator gen(3);
  for (auto [m, k, n] : {std::tuple<Index, Index, Index>{1, 256, 256}, {64, 256, 256}, {300, 70, 517},
                         {257, 600, 129}, {3, 0, 5}}) {
    const Mat a = random_matrix(m, k, gen).template cast<TestType>();
    const Mat b = random_matrix(k, n, gen).template cast<TestType>();
    const Mat expected = (a.template cast<double>() * b.template cast<double>()).template cast<TestType>();
    Mat c(m, n);
    dial::nn::gemm(a, b, c, false);
    const double tol = std::is_same_v<TestType, float> ? 1e-3 : 1e-11;
    CHECK((c - expected).cwiseAbs().maxCoeff() <= tol * (1.0 + std::sqrt(double(k))));
    Mat acc = Mat::Ones(m, n);
    dial::nn::gemm(a, b, acc, true);
    CHECK(((acc - c).array() - TestType(1)).abs().maxCoeff() <= tol * (1.0 + std::sqrt(double(k))));
    // Transposed factors (the backward pass uses both).
    Mat ct(n, m);
    dial::nn::gemm(b.transpose(), a.transpose(), ct, false);
    CHECK((ct - expected.transpose()).cwiseAbs().maxCoeff() <= tol * (1.0 + std::sqrt(double(k))));
  }
}

TEST_CASE("gemm: factors whose depths differ, or an output of another shape, raise DimensionError", "[nn]") {
  // Without the check the tiles read rhs and write dst out of bounds (an eigen_assert in a debug build).
  const MatD a = MatD::Ones(4, 3), b = MatD::Ones(2, 5);
  MatD c(4, 5);
  CHECK_THROWS_WITH(dial::nn::gemm(a, b, c, false),
                    Catch::Contains("a 4 x 3 matrix times a 2 x 5 matrix into a 4 x 5 one"));
  const MatD b3 = MatD::Ones(3, 5);
  MatD short_c(3, 5), narrow_c(4, 4);
  CHECK_THROWS_AS(dial::nn::gemm(a, b3, short_c, true), dial::DimensionError);
  CHECK_THROWS_WITH(dial::nn::gemm(a, b3, narrow_c, false), Catch::Contains("must be 4 x 5"));
  // Empty products keep their meaning: a 0-depth product zeroes (or keeps) a 4 x 5 output.
  const MatD empty_a(4, 0), empty_b(0, 5);
  c.setOnes();
  dial::nn::gemm(empty_a, empty_b, c, true);
  CHECK(c == MatD::Ones(4, 5));
  dial::nn::gemm(empty_a, empty_b, c, false);
  CHECK(c == MatD::Zero(4, 5));
}

TEST_CASE("mlp: layout offsets, parameter count and dimension errors", "[nn]") {
  const auto layout = dial::nn::MlpLayout::make(4, {256, 256}, 2, Activation::relu, Activation::tanh);
  CHECK(layout.parameter_count() == 4 * 256 + 256 + 256 * 256 + 256 + 256 * 2 + 2);
  CHECK(layout.layer_count() == 3);
  CHECK(layout.bias_offset(1) == 4 * 256);
  CHECK(layout.weight_offset(2) == 4 * 256 + 256);
  CHECK(layout.multiply_adds() == 4 * 256 + 256 * 256 + 256 * 2);
  CHECK_THROWS_AS(dial::nn::MlpLayout({3}, {}), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::nn::MlpLayout({3, 0, 2}, {Activation::relu, Activation::relu}), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::nn::MlpLayout({3, 2}, {Activation::relu, Activation::relu}), dial::DimensionError);

  Generator gen(1);
  dial::nn::Mlp<double> net(layout, gen);
  auto ws = net.make_workspace(8);
  CHECK_THROWS_AS(net.forward(MatD::Zero(2, 5), ws), dial::DimensionError);
  CHECK_THROWS_AS(net.forward(MatD::Zero(9, 4), ws), dial::DimensionError);
  MatD bad = MatD::Zero(2, 4);
  bad(1, 2) = std::nan("");
  CHECK_THROWS_WITH(net.forward(bad, ws), Catch::Contains("MLP input") && Catch::Contains("nan"));
  CHECK_THROWS_AS(net.weight(0), dial::InvalidArgument);
  CHECK_THROWS_AS(net.weight(4), dial::InvalidArgument);
}

TEST_CASE("mlp: forward computes act(x W + b) layer by layer", "[nn]") {
  Generator gen(5);
  const auto layout = dial::nn::MlpLayout({3, 4, 2}, {Activation::tanh, Activation::softplus});
  dial::nn::Mlp<double> net(layout, gen, {dial::nn::Initialization::Scheme::pytorch_default});
  const MatD x = random_matrix(6, 3, gen);
  auto ws = net.make_workspace(6);
  net.forward(x, ws);
  const MatD h = ((x * net.weight(1)).rowwise() + net.bias(1).transpose()).array().tanh().matrix();
  const MatD z = (h * net.weight(2)).rowwise() + net.bias(2).transpose();
  for (Index i = 0; i < 6; ++i)
    for (Index j = 0; j < 2; ++j) CHECK(ws.output()(i, j) == Approx(std::log1p(std::exp(z(i, j)))).epsilon(1e-13));
}

TEST_CASE("mlp: backward matches central differences for every activation", "[nn]") {
  Generator gen(11);
  for (Activation hidden : kAll) {
    for (Activation out : kAll) {
      const auto layout = dial::nn::MlpLayout({3, 5, 4, 2}, {hidden, hidden, out});
      dial::nn::Mlp<double> net(layout, gen, {dial::nn::Initialization::Scheme::pytorch_default});
      // Shift biases away from zero so that ReLU kinks are not hit by the differences.
      net.parameters().array() += 0.05;
      const MatD x = random_matrix(7, 3, gen);
      const MatD weights = random_matrix(7, 2, gen);  // loss = sum(weights .* output)
      auto ws = net.make_workspace(7);
      net.forward(x, ws);
      VecD grad = VecD::Zero(net.parameter_count());
      net.backward(ws, weights, grad, true);
      const MatD input_grad = ws.input_gradient();
      auto loss = [&](const dial::nn::Mlp<double>& n, const MatD& in) {
        auto w = n.make_workspace(7);
        n.forward(in, w);
        return (w.output().array() * weights.array()).sum();
      };
      const double h = 1e-6;
      double worst = 0.0;
      for (Index p = 0; p < net.parameter_count(); ++p) {
        auto plus = net, minus = net;
        plus.parameters()(p) += h;
        minus.parameters()(p) -= h;
        const double fd = (loss(plus, x) - loss(minus, x)) / (2 * h);
        worst = std::max(worst, std::abs(fd - grad(p)) / (1.0 + std::abs(fd)));
      }
      for (Index i = 0; i < x.rows(); ++i) {
        for (Index j = 0; j < x.cols(); ++j) {
          MatD xp = x, xm = x;
          xp(i, j) += h;
          xm(i, j) -= h;
          const double fd = (loss(net, xp) - loss(net, xm)) / (2 * h);
          worst = std::max(worst, std::abs(fd - input_grad(i, j)) / (1.0 + std::abs(fd)));
        }
      }
      INFO(dial::nn::to_string(hidden) << " hidden, " << dial::nn::to_string(out) << " output");
      CHECK(worst < 1e-6);
    }
  }
}

TEST_CASE("mlp: backward accumulates into the gradient and handles a batch of one", "[nn]") {
  Generator gen(2);
  dial::nn::Mlp<double> net(dial::nn::MlpLayout::make(3, {8}, 2, Activation::relu, Activation::identity), gen);
  const MatD x = random_matrix(1, 3, gen), g = random_matrix(1, 2, gen);
  auto ws = net.make_workspace(4);
  net.forward(x, ws);
  VecD once = VecD::Zero(net.parameter_count());
  net.backward(ws, g, once);
  VecD twice = once;
  net.backward(ws, g, twice);
  CHECK((twice - 2 * once).cwiseAbs().maxCoeff() < 1e-14);
  CHECK(once.cwiseAbs().maxCoeff() > 0.0);
  CHECK_THROWS_AS(net.backward(ws, MatD::Zero(2, 2), once), dial::DimensionError);
}

TEST_CASE("mlp: float network agrees with the double network", "[nn]") {
  Generator gen(8);
  const auto layout = dial::nn::MlpLayout::make(4, {256, 256}, 3, Activation::relu, Activation::tanh);
  dial::nn::Mlp<double> net_d(layout, gen);
  dial::nn::Mlp<float> net_f(layout);
  net_f.parameters() = net_d.parameters().cast<float>();
  const MatD x = random_matrix(64, 4, gen);
  auto ws_d = net_d.make_workspace(64);
  auto ws_f = net_f.make_workspace(64);
  net_d.forward(x, ws_d);
  net_f.forward(x, ws_f);
  CHECK((ws_f.output().cast<double>() - ws_d.output()).cwiseAbs().maxCoeff() < 1e-4);
  const MatD g = random_matrix(64, 3, gen);
  VecD grad_d = VecD::Zero(net_d.parameter_count());
  dial::VectorOf<float> grad_f = dial::VectorOf<float>::Zero(net_f.parameter_count());
  net_d.backward(ws_d, g, grad_d);
  net_f.backward(ws_f, g, grad_f);
  CHECK((grad_f.cast<double>() - grad_d).cwiseAbs().maxCoeff() < 1e-3 * (1.0 + grad_d.cwiseAbs().maxCoeff()));
}

TEST_CASE("mlp: initialisation is seeded, orthogonal with the stated gains, or PyTorch's uniform", "[nn]") {
  const auto layout = dial::nn::MlpLayout::make(4, {256, 256}, 2, Activation::relu, Activation::tanh);
  Generator a(42), b(42), c(43);
  dial::nn::Initialization init{dial::nn::Initialization::Scheme::orthogonal, std::sqrt(2.0), 0.01};
  dial::nn::Mlp<double> na(layout, a, init), nb(layout, b, init), nc(layout, c, init);
  CHECK(na.parameters() == nb.parameters());
  CHECK(na.parameters() != nc.parameters());
  // W1 is 4 x 256: orthonormal rows times the gain; W2 256 x 256: orthogonal; W3 256 x 2: orthonormal columns.
  const MatD w1 = na.weight(1), w2 = na.weight(2), w3 = na.weight(3);
  CHECK((w1 * w1.transpose() - 2.0 * MatD::Identity(4, 4)).cwiseAbs().maxCoeff() < 1e-12);
  CHECK((w2.transpose() * w2 - 2.0 * MatD::Identity(256, 256)).cwiseAbs().maxCoeff() < 1e-12);
  CHECK((w3.transpose() * w3 - 1e-4 * MatD::Identity(2, 2)).cwiseAbs().maxCoeff() < 1e-15);
  CHECK(na.bias(1).cwiseAbs().maxCoeff() == 0.0);

  Generator d(1);
  dial::nn::Mlp<double> torch_like(layout, d, {dial::nn::Initialization::Scheme::pytorch_default});
  const double bound2 = 1.0 / std::sqrt(256.0);
  CHECK(torch_like.weight(2).cwiseAbs().maxCoeff() <= bound2);
  CHECK(torch_like.weight(2).cwiseAbs().maxCoeff() > 0.99 * bound2);
  CHECK(torch_like.bias(1).cwiseAbs().maxCoeff() <= 0.5);
  // U(-b, b) has variance b^2 / 3.
  const double var = torch_like.weight(2).array().square().mean();
  CHECK(var == Approx(bound2 * bound2 / 3.0).epsilon(0.02));
}

TEST_CASE("adam: matches a hand-computed sequence of steps", "[nn]") {
  // Two parameters, lr 0.1, default betas and eps, gradients g1 = (1, -3), g2 = (-2, 0.5), g3 = (0.5, 0).
  // Textbook Adam (Kingma & Ba, Algorithm 1, with eps added to sqrt(v_hat)), written out step by step:
  dial::nn::Adam<double> adam(2, {0.1, 0.9, 0.999, 1e-8, 0.0});
  VecD p(2);
  p << 1.0, -1.0;
  const double g[3][2] = {{1.0, -3.0}, {-2.0, 0.5}, {0.5, 0.0}};
  double m[2] = {0, 0}, v[2] = {0, 0}, q[2] = {1.0, -1.0};
  for (int t = 1; t <= 3; ++t) {
    for (int i = 0; i < 2; ++i) {
      m[i] = 0.9 * m[i] + 0.1 * g[t - 1][i];
      v[i] = 0.999 * v[i] + 0.001 * g[t - 1][i] * g[t - 1][i];
      const double m_hat = m[i] / (1 - std::pow(0.9, t)), v_hat = v[i] / (1 - std::pow(0.999, t));
      q[i] -= 0.1 * m_hat / (std::sqrt(v_hat) + 1e-8);
    }
    VecD grad(2);
    grad << g[t - 1][0], g[t - 1][1];
    adam.step(p, grad);
    CHECK(p(0) == Approx(q[0]).epsilon(1e-13));
    CHECK(p(1) == Approx(q[1]).epsilon(1e-13));
  }
  // The first step moves each parameter by lr * g / (|g| + eps): (1 - 0.1, -1 + 0.1) up to 1e-8.
  // The numbers of step 2 by hand for parameter 0: m = 0.09 - 0.2 = -0.11, v = 0.000999 + 0.004 = 0.004999,
  // m_hat = -0.11 / 0.19, v_hat = 0.004999 / 0.001999, step = 0.1 * m_hat / sqrt(v_hat) = -0.036610...
  {
    dial::nn::Adam<double> a2(1, {0.1});
    VecD x(1), gr(1);
    x << 0.0;
    gr << 1.0;
    a2.step(x, gr);
    CHECK(x(0) == Approx(-0.1).epsilon(1e-7));
    gr << -2.0;
    a2.step(x, gr);
    const double step2 = 0.1 * (-0.11 / 0.19) / std::sqrt(0.004999 / 0.001999);  // -0.0366104...
    CHECK(x(0) == Approx(-0.1 - step2).epsilon(1e-7));
  }
  CHECK(adam.steps() == 3);
  adam.reset();
  CHECK(adam.steps() == 0);
  CHECK(adam.first_moment().cwiseAbs().maxCoeff() == 0.0);
}

TEST_CASE("adam: weight decay, float scalar, errors", "[nn]") {
  dial::nn::Adam<double> adam(1, {0.01, 0.9, 0.999, 1e-8, 0.5});
  VecD p(1), g(1);
  p << 2.0;
  g << 0.0;
  adam.step(p, g);  // effective gradient 0.5 * 2 = 1, so the first step is -0.01
  CHECK(p(0) == Approx(2.0 - 0.01).epsilon(1e-9));
  {
    // A first step is lr * sign(g_eff) whatever wd's size: three steps of the textbook loop with the L2 term
    // g_eff = g + wd * q (torch's weight_decay, not AdamW's decoupled decay) in both moments.
    const double wd = 0.5;
    dial::nn::Adam<double> decayed(2, {0.1, 0.9, 0.999, 1e-8, wd});
    VecD x(2), grad(2);
    x << 1.0, -1.5;
    const double gs[3][2] = {{1.0, -3.0}, {-2.0, 0.5}, {0.5, 0.0}};
    double m[2] = {0, 0}, v[2] = {0, 0}, q[2] = {1.0, -1.5};
    for (int t = 1; t <= 3; ++t) {
      for (int i = 0; i < 2; ++i) {
        const double g_eff = gs[t - 1][i] + wd * q[i];
        m[i] = 0.9 * m[i] + 0.1 * g_eff;
        v[i] = 0.999 * v[i] + 0.001 * g_eff * g_eff;
        const double m_hat = m[i] / (1 - std::pow(0.9, t)), v_hat = v[i] / (1 - std::pow(0.999, t));
        q[i] -= 0.1 * m_hat / (std::sqrt(v_hat) + 1e-8);
      }
      grad << gs[t - 1][0], gs[t - 1][1];
      decayed.step(x, grad);
      CHECK(x(0) == Approx(q[0]).epsilon(1e-13));
      CHECK(x(1) == Approx(q[1]).epsilon(1e-13));
    }
  }

  dial::nn::Adam<float> adam_f(3, {0.05});
  dial::nn::Adam<double> adam_d(3, {0.05});
  dial::VectorOf<float> pf = dial::VectorOf<float>::Constant(3, 1.0f);
  VecD pd = VecD::Constant(3, 1.0);
  Generator gen(4);
  for (int t = 0; t < 20; ++t) {
    VecD gd(3);
    for (Index i = 0; i < 3; ++i) gd(i) = gen.normal();
    adam_f.step(pf, gd.cast<float>());
    adam_d.step(pd, gd);
  }
  CHECK((pf.cast<double>() - pd).cwiseAbs().maxCoeff() < 1e-5);

  VecD bad(1);
  bad << std::nan("");
  CHECK_THROWS_AS(adam.step(p, bad), dial::NumericalError);
  CHECK_THROWS_AS(adam.step(p, VecD::Zero(2)), dial::DimensionError);
  CHECK_THROWS_AS(dial::nn::Adam<double>(2, {-1.0}), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::nn::Adam<double>(2, {0.1, 1.0}), dial::InvalidArgument);
}

TEST_CASE("clip_gradient_norm: torch.nn.utils.clip_grad_norm_ semantics", "[nn]") {
  VecD g(2);
  g << 3.0, 4.0;
  CHECK(dial::nn::clip_gradient_norm(g, 1.0) == Approx(5.0));
  CHECK(g(0) == Approx(3.0 / (5.0 + 1e-6)).epsilon(1e-14));
  CHECK(g(1) == Approx(4.0 / (5.0 + 1e-6)).epsilon(1e-14));
  VecD small(2);
  small << 0.3, 0.4;
  CHECK(dial::nn::clip_gradient_norm(small, 1.0) == Approx(0.5));
  CHECK(small(0) == 0.3);  // below the limit: unchanged
  VecD off = g;
  dial::nn::clip_gradient_norm(off, 0.0);
  CHECK(off == g);
}

TEST_CASE("mlp: bad indices, layouts, workspaces and initialisations raise dial errors", "[nn]") {
  using dial::nn::MlpLayout;
  using dial::nn::MlpWorkspace;
  const MlpLayout layout({2, 3, 1}, {Activation::relu, Activation::identity});
  CHECK_THROWS_AS((void)layout.width(99), dial::InvalidArgument);
  CHECK_THROWS_WITH((void)layout.width(-1), Catch::Contains("-1"));
  CHECK_THROWS_AS((void)layout.activation(0), dial::InvalidArgument);
  CHECK_THROWS_AS((void)layout.weight_offset(-1), dial::InvalidArgument);
  CHECK_THROWS_AS((void)layout.bias_offset(3), dial::InvalidArgument);
  CHECK(layout.bias_offset(2) == 2 * 3 + 3 + 3);
  CHECK_THROWS_WITH(MlpLayout({Index(1) << 32, Index(1) << 32}, {Activation::relu}), Catch::Contains("overflow"));
  CHECK_THROWS_WITH(MlpLayout({1, 1}, {static_cast<Activation>(42)}), Catch::Contains("42"));

  Generator gen(3);
  dial::nn::Initialization bad;
  bad.output_gain = std::nan("");
  CHECK_THROWS_WITH(dial::nn::Mlp<double>(layout, gen, bad), Catch::Contains("output_gain"));
  bad = {};
  bad.scheme = static_cast<dial::nn::Initialization::Scheme>(7);
  CHECK_THROWS_AS(dial::nn::Mlp<double>(layout, gen, bad), dial::InvalidArgument);

  // Workspaces of another layout, or never configured, are refused before anything is written.
  dial::nn::Mlp<double> deep(MlpLayout({2, 4, 4, 1}, {Activation::relu, Activation::relu, Activation::identity}), gen);
  dial::nn::Mlp<double> wide(MlpLayout({2, 64, 1}, {Activation::relu, Activation::identity}), gen);
  dial::nn::Mlp<double> net(layout, gen);
  auto ws = net.make_workspace(2);
  const MatD x = MatD::Ones(2, 2);
  CHECK_THROWS_AS(deep.forward(x, ws), dial::DimensionError);
  CHECK_THROWS_WITH(wide.forward(x, ws), Catch::Contains("{2 3 1}") && Catch::Contains("{2 64 1}"));
  net.forward(x, ws);
  VecD grad = VecD::Zero(wide.parameter_count());
  CHECK_THROWS_AS(wide.backward(ws, MatD::Ones(2, 1), grad), dial::DimensionError);
  MlpWorkspace<double> fresh;
  CHECK_THROWS_AS(net.forward(MatD(0, 2), fresh), dial::DimensionError);
  VecD g2 = VecD::Zero(net.parameter_count());
  CHECK_THROWS_AS(net.backward(fresh, MatD(0, 1), g2), dial::DimensionError);
  CHECK_THROWS_AS((void)fresh.output(), dial::InvalidArgument);
  CHECK_THROWS_AS((void)fresh.input_gradient(), dial::InvalidArgument);
  CHECK_THROWS_WITH((void)ws.layer(7), Catch::Contains("7"));
  CHECK(ws.layer(2).cols() == 1);
}

TEST_CASE("clip_gradient_norm: NaN max_norm or NaN gradient raise dial errors", "[nn]") {
  VecD g = VecD::Constant(3, 100.0);
  CHECK_THROWS_AS(dial::nn::clip_gradient_norm(g, std::nan("")), dial::InvalidArgument);
  g(1) = std::nan("");
  CHECK_THROWS_AS(dial::nn::clip_gradient_norm(g, 0.5), dial::NumericalError);
  VecD h = VecD::Constant(3, 100.0);
  CHECK(dial::nn::clip_gradient_norm(h, 0.0) == Approx(std::sqrt(3.0) * 100.0));  // <= 0 still disables
  CHECK(h(0) == 100.0);
  // An infinite entry: refused (scaling by max_norm / inf would turn it into NaN and the rest into 0).
  h(2) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(dial::nn::clip_gradient_norm(h, 0.5), Catch::Contains("an entry of magnitude inf"));
  // Finite float entries whose sum of squares overflows float: the norm comes from double, and the clipped
  // gradient keeps its direction instead of being zeroed by an infinite norm.
  Eigen::VectorXf big(2);
  big << 3e20f, -4e20f;
  CHECK(dial::nn::clip_gradient_norm(big, 1.0) == Approx(5e20).epsilon(1e-6));
  CHECK(big(0) == Approx(0.6f).epsilon(1e-5));
  CHECK(big(1) == Approx(-0.8f).epsilon(1e-5));
  Eigen::VectorXd huge(2);
  huge << 3e200, 4e200;
  CHECK(dial::nn::clip_gradient_norm(huge, 0.0) == Approx(5e200).epsilon(1e-12));
}

TEST_CASE("adam: reset and configure restart the moments and the step count, the learning rate is checked", "[nn]") {
  // After reset() or configure() a step is a first step again: lr * g / (|g| + eps) (textbook Adam at t = 1).
  dial::nn::Adam<double> adam(1, {0.1});
  VecD p(1), g(1);
  p << 0.0;
  g << 2.0;
  adam.step(p, g);
  adam.step(p, g);
  adam.reset();
  CHECK(adam.steps() == 0);
  CHECK(adam.second_moment().cwiseAbs().maxCoeff() == 0.0);
  VecD q(1);
  q << 1.0;
  g << -0.5;
  adam.step(q, g);
  CHECK(q(0) == Approx(1.0 + 0.1 * 0.5 / (0.5 + 1e-8)).epsilon(1e-12));
  adam.step(q, g);
  adam.configure(1, {0.05});
  CHECK(adam.steps() == 0);
  CHECK(adam.first_moment().cwiseAbs().maxCoeff() == 0.0);
  CHECK(adam.second_moment().cwiseAbs().maxCoeff() == 0.0);
  q << 1.0;
  g << 3.0;
  adam.step(q, g);
  CHECK(q(0) == Approx(1.0 - 0.05 * 3.0 / (3.0 + 1e-8)).epsilon(1e-12));
  CHECK(adam.steps() == 1);
  // set_learning_rate keeps the moments but refuses a rate that is not positive.
  CHECK_THROWS_AS(adam.set_learning_rate(0.0), dial::InvalidArgument);
  CHECK_THROWS_AS(adam.set_learning_rate(-1e-3), dial::InvalidArgument);
  CHECK(adam.config().learning_rate == 0.05);
  adam.set_learning_rate(0.2);
  CHECK(adam.config().learning_rate == 0.2);
  CHECK(adam.steps() == 1);
}

TEST_CASE("mlp: PyTorch's initialisation bounds every layer by 1 / sqrt(fan_in)", "[nn]") {
  // Layer 1 is 4 x 256 (bound 1/2), layer 2 256 x 2 (bound 1/16): fan_in and fan_out differ in both.
  const auto layout = dial::nn::MlpLayout::make(4, {256}, 2, Activation::relu, Activation::identity);
  Generator gen(17);
  dial::nn::Mlp<double> net(layout, gen, {dial::nn::Initialization::Scheme::pytorch_default});
  // 1024 and 512 draws of U(-b, b): the largest magnitude lies within 4 % of b (each misses it with
  // probability 0.96^512 < 1e-9).
  CHECK(net.weight(1).cwiseAbs().maxCoeff() <= 0.5);
  CHECK(net.weight(1).cwiseAbs().maxCoeff() > 0.96 * 0.5);
  CHECK(net.bias(1).cwiseAbs().maxCoeff() <= 0.5);
  CHECK(net.bias(1).cwiseAbs().maxCoeff() > 0.9 * 0.5);
  CHECK(net.weight(2).cwiseAbs().maxCoeff() <= 1.0 / 16.0);
  CHECK(net.weight(2).cwiseAbs().maxCoeff() > 0.96 / 16.0);
  CHECK(net.bias(2).cwiseAbs().maxCoeff() <= 1.0 / 16.0);
}

TEST_CASE("activation codes: 0 to 4 are the five activations, 5 is refused", "[nn]") {
  CHECK(dial::nn::activation_from_code(0) == Activation::identity);
  CHECK(dial::nn::activation_from_code(4) == Activation::sigmoid);
  CHECK_THROWS_AS(dial::nn::activation_from_code(5), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::nn::activation_from_code(-1), dial::InvalidArgument);
  CHECK_NOTHROW(dial::nn::MlpLayout({1, 1}, {Activation::sigmoid}));
  CHECK_THROWS_WITH(dial::nn::MlpLayout({1, 1}, {static_cast<Activation>(5)}),
                    Catch::Contains("unknown code 5"));
  CHECK_THROWS_AS(dial::nn::MlpLayout({1, 1}, {static_cast<Activation>(-1)}), dial::InvalidArgument);
}
