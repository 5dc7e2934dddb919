// Tests of the Gaussian policy, the value function, parameter files and the no-allocation guarantee.
// Reference: include/dial/nn/{gaussian_policy,value_function,serialization}.hpp; DESIGN 4.4 and 5.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>

#include "dial/concepts.hpp"
#include "dial/core/parallel.hpp"
#include "dial/nn/adam.hpp"
#include "dial/nn/gaussian_policy.hpp"
#include "dial/nn/gemm.hpp"
#include "dial/nn/serialization.hpp"
#include "dial/nn/value_function.hpp"
#include "allocation_counter.hpp"
#include "no_allocation.hpp"
#include "temp_path.hpp"

using dial::Generator;
using dial::Index;
using dial::Matrix;
using dial::Vector;
using dial::nn::GaussianPolicy;
using VecD = dial::VectorOf<double>;

static_assert(dial::Policy<GaussianPolicy<double>>);
static_assert(dial::Policy<GaussianPolicy<float>>);

namespace {

struct AllocationGuard {
  long start;
  AllocationGuard() : start(dial_test::allocations()) { Eigen::internal::set_is_malloc_allowed(false); }
  ~AllocationGuard() { Eigen::internal::set_is_malloc_allowed(true); }
  [[nodiscard]] long count() const { return dial_test::allocations() - start; }
};

Matrix random_rows(Index rows, Index cols, Generator& gen, double scale = 1.0) {
  Matrix m(rows, cols);
  for (Index i = 0; i < rows; ++i)
    for (Index j = 0; j < cols; ++j) m(i, j) = scale * gen.normal();
  return m;
}

dial::nn::GaussianPolicyConfig small_config() {
  dial::nn::GaussianPolicyConfig c;
  c.hidden = {6, 5};
  c.initial_std = 0.4;
  c.init = {dial::nn::Initialization::Scheme::pytorch_default};
  return c;
}

// A file in this process's own temporary folder, removed with the folder when the test process exits.
std::string temp_path(const std::string& name) {
  static const dial_test::TempDir dir("nn");
  return dir.file(name);
}

}  // namespace

TEST_CASE("gaussian policy: log-probability equals the closed-form diagonal Gaussian density", "[nn]") {
  Generator gen(7);
  Vector low(2), high(2);
  low << -2.0, 0.0;
  high << 2.0, 1.0;
  GaussianPolicy<double> policy(3, low, high, gen, small_config());
  const Matrix obs = random_rows(5, 3, gen);
  const Matrix act = random_rows(5, 2, gen, 0.5);
  VecD lp(5);
  policy.log_prob(obs, act, lp);
  const Vector sigma = policy.stddev();
  CHECK(sigma(0) == Approx(2.0 * 0.4).epsilon(1e-12));  // initial std is relative to the half-width
  CHECK(sigma(1) == Approx(0.5 * 0.4).epsilon(1e-12));
  for (Index i = 0; i < 5; ++i) {
    Vector mode(2);
    policy.act_deterministic(obs.row(i).transpose(), mode);
    CHECK(mode(0) > -2.0);
    CHECK(mode(0) < 2.0);
    CHECK(mode(1) > 0.0);
    CHECK(mode(1) < 1.0);
    double expected = 0.0;
    for (Index j = 0; j < 2; ++j) {
      const double z = (act(i, j) - mode(j)) / sigma(j);
      expected += -0.5 * z * z - std::log(sigma(j)) - 0.5 * std::log(2 * std::numbers::pi);
    }
    CHECK(lp(i) == Approx(expected).epsilon(1e-12));
    CHECK(policy.log_prob(obs.row(i).transpose(), act.row(i).transpose()) == Approx(expected).epsilon(1e-12));
  }
  // Entropy: closed form and Monte Carlo -E[log pi].
  const double h = 0.5 * 2 * (1 + std::log(2 * std::numbers::pi)) + std::log(sigma(0)) + std::log(sigma(1));
  CHECK(policy.entropy() == Approx(h).epsilon(1e-12));
  double mc = 0.0, mean0 = 0.0, sq0 = 0.0;
  const int draws = 20000;
  const Vector s0 = obs.row(0).transpose();
  Vector mode(2), a(2);
  policy.act_deterministic(s0, mode);
  for (int k = 0; k < draws; ++k) {
    policy.act(s0, gen, a);
    mc -= policy.log_prob(s0, a) / draws;
    mean0 += a(0) / draws;
    sq0 += (a(0) - mode(0)) * (a(0) - mode(0)) / draws;
  }
  CHECK(mc == Approx(h).margin(0.03));
  CHECK(mean0 == Approx(mode(0)).margin(4 * sigma(0) / std::sqrt(double(draws))));
  CHECK(std::sqrt(sq0) == Approx(sigma(0)).epsilon(0.03));
}

TEMPLATE_TEST_CASE("gaussian policy: gradient of weighted log-prob + entropy matches central differences", "[nn]",
                   double) {
  Generator gen(9);
  Vector low(2), high(2);
  low << -1.0, -3.0;
  high << 1.0, 1.0;
  GaussianPolicy<TestType> policy(3, low, high, gen, small_config());
  policy.parameters().array() += 0.03;  // off the ReLU kinks
  policy.rho()(1) = -0.7;
  const Matrix obs = random_rows(6, 3, gen);
  const Matrix act = random_rows(6, 2, gen, 0.8);
  VecD coef(6);
  for (Index i = 0; i < 6; ++i) coef(i) = gen.normal();
  const double entropy_coef = 0.37;
  auto objective = [&](const GaussianPolicy<TestType>& p) {
    VecD lp(6);
    p.log_prob(obs, act, lp);
    return coef.dot(lp) + entropy_coef * p.entropy();
  };
  auto ws = policy.make_workspace(6);
  VecD lp(6);
  policy.evaluate(obs, act, ws, lp);
  VecD grad = VecD::Zero(policy.parameter_count());
  policy.backward(ws, coef, entropy_coef, grad);
  const double h = 1e-6;
  double worst = 0.0;
  for (Index p = 0; p < policy.parameter_count(); ++p) {
    auto plus = policy, minus = policy;
    plus.parameters()(p) += h;
    minus.parameters()(p) -= h;
    const double fd = (objective(plus) - objective(minus)) / (2 * h);
    worst = std::max(worst, std::abs(fd - grad(p)) / (1.0 + std::abs(fd)));
  }
  CHECK(worst < 1e-6);
  CHECK(grad.tail(2).cwiseAbs().minCoeff() > 0.0);
}

TEST_CASE("gaussian policy: bad input raises dial errors naming the value", "[nn]") {
  Generator gen(1);
  Vector low = Vector::Constant(1, -1.0), high = Vector::Constant(1, 1.0);
  GaussianPolicy<double> policy(2, low, high, gen, small_config());
  Vector obs(2), out(1), wrong(3);
  obs << 0.1, std::nan("");
  CHECK_THROWS_WITH(policy.act_deterministic(obs, out), Catch::Contains("nan"));
  CHECK_THROWS_AS(policy.act(wrong, gen, out), dial::DimensionError);
  Vector out2(2);
  obs << 0.1, 0.2;
  CHECK_THROWS_AS(policy.act(obs, gen, out2), dial::DimensionError);
  Vector bad_action = Vector::Constant(1, std::numeric_limits<double>::infinity());
  CHECK_THROWS_WITH(policy.log_prob(obs, bad_action), Catch::Contains("inf"));
  CHECK_THROWS_AS(GaussianPolicy<double>(2, high, low, gen), dial::InvalidArgument);
  CHECK_THROWS_AS(GaussianPolicy<double>(0, low, high, gen), dial::InvalidArgument);
  dial::nn::GaussianPolicyConfig c;
  c.initial_std = -0.1;
  CHECK_THROWS_AS(GaussianPolicy<double>(2, low, high, gen, c), dial::InvalidArgument);
}

TEST_CASE("gaussian policy: min_std must be positive, also after rounding to the scalar type", "[nn]") {
  Generator gen(4);
  const Vector low = Vector::Constant(1, -1.0), high = Vector::Constant(1, 1.0);
  auto c = small_config();
  c.min_std = 0.0;  // accepted before: sigma = half * softplus(rho) underflows to 0 for rho < -745
  CHECK_THROWS_AS(GaussianPolicy<double>(2, low, high, gen, c), dial::InvalidArgument);
  CHECK_THROWS_WITH(GaussianPolicy<double>(2, low, high, gen, c),
                    Catch::Contains("min_std") && Catch::Contains("got 0"));
  c.min_std = -1e-3;
  CHECK_THROWS_WITH(GaussianPolicy<double>(2, low, high, gen, c), Catch::Contains("-0.001"));
  c.min_std = std::nan("");
  CHECK_THROWS_AS(GaussianPolicy<double>(2, low, high, gen, c), dial::InvalidArgument);
  c.min_std = 1e-50;  // positive in double, 0 in float
  CHECK_NOTHROW(GaussianPolicy<double>(2, low, high, gen, c));
  CHECK_THROWS_WITH(GaussianPolicy<float>(2, low, high, gen, c), Catch::Contains("min_std 1e-50"));
  c.min_std = 1e-30;  // half * min_std = 1e-330 underflows in double
  CHECK_THROWS_AS(GaussianPolicy<double>(2, Vector::Zero(1), Vector::Constant(1, 2e-300), gen, c),
                  dial::InvalidArgument);
  c.min_std = 1e-3;  // the default floor keeps sigma positive however small softplus(rho) gets
  GaussianPolicy<double> policy(2, low, high, gen, c);
  policy.rho().setConstant(-1000.0);
  CHECK(policy.stddev(0) == 1e-3);
  CHECK(std::isfinite(policy.log_prob(Vector::Zero(2), Vector::Zero(1))));
}

TEST_CASE("gaussian policy: same seed gives bit-identical parameters and samples, float matches double", "[nn]") {
  Vector low = Vector::Constant(2, -1.0), high = Vector::Constant(2, 1.0);
  Generator ga(5), gb(5);
  GaussianPolicy<double> pa(4, low, high, ga), pb(4, low, high, gb);
  CHECK(pa.parameters() == pb.parameters());
  Vector obs(4), a1(2), a2(2);
  obs << 0.3, -0.2, 1.0, 0.5;
  Generator s1(99), s2(99);
  for (int k = 0; k < 5; ++k) {
    pa.act(obs, s1, a1);
    pb.act(obs, s2, a2);
    CHECK(a1 == a2);
  }
  GaussianPolicy<float> pf(4, low, high, ga);
  pf.parameters() = pa.parameters().cast<float>();
  Vector mf(2), md(2);
  pf.act_deterministic(obs, mf);
  pa.act_deterministic(obs, md);
  CHECK((mf - md).cwiseAbs().maxCoeff() < 1e-5);
}

TEST_CASE("gaussian policy: input normalisation is applied before the network", "[nn]") {
  Generator gen(3);
  Vector low = Vector::Constant(1, -1.0), high = Vector::Constant(1, 1.0);
  GaussianPolicy<double> plain(2, low, high, gen, small_config());
  auto shifted = plain;
  Vector mean(2), sd(2);
  mean << 1.0, -2.0;
  sd << 2.0, 0.5;
  shifted.input_normalization().set(mean, sd);
  Vector raw(2), normalized(2), out1(1), out2(1);
  raw << 3.0, -1.0;
  normalized << (3.0 - 1.0) / 2.0, (-1.0 + 2.0) / 0.5;
  shifted.act_deterministic(raw, out1);
  plain.act_deterministic(normalized, out2);
  CHECK(out1(0) == Approx(out2(0)).epsilon(1e-14));
  Vector zero_sd = Vector::Ones(2);
  zero_sd(1) = 0.0;
  CHECK_THROWS_AS(shifted.input_normalization().set(mean, zero_sd), dial::InvalidArgument);
  CHECK_THROWS_WITH(shifted.input_normalization().set(mean, zero_sd), Catch::Contains("stddev entry 1") &&
                                                                          Catch::Contains("got 0"));
}

TEST_CASE("value function: gradient matches central differences, predict chunks large batches", "[nn]") {
  Generator gen(12);
  dial::nn::ValueFunctionConfig cfg;
  cfg.hidden = {7, 6};
  cfg.init = {dial::nn::Initialization::Scheme::pytorch_default};
  dial::nn::ValueFunction<double> value(3, gen, cfg);
  value.parameters().array() += 0.02;
  const Matrix obs = random_rows(5, 3, gen);
  VecD coef(5);
  for (Index i = 0; i < 5; ++i) coef(i) = gen.normal();
  auto ws = value.make_workspace(5);
  value.forward(obs, ws);
  VecD grad = VecD::Zero(value.parameter_count());
  value.backward(ws, coef, grad);
  auto objective = [&](const dial::nn::ValueFunction<double>& v) {
    auto w = v.make_workspace(5);
    VecD out(5);
    v.predict(obs, w, out);
    return coef.dot(out);
  };
  double worst = 0.0;
  for (Index p = 0; p < value.parameter_count(); ++p) {
    auto plus = value, minus = value;
    plus.parameters()(p) += 1e-6;
    minus.parameters()(p) -= 1e-6;
    const double fd = (objective(plus) - objective(minus)) / 2e-6;
    worst = std::max(worst, std::abs(fd - grad(p)) / (1.0 + std::abs(fd)));
  }
  CHECK(worst < 1e-6);
  // predict over 23 rows with a 4-row workspace equals one big pass.
  const Matrix many = random_rows(23, 3, gen);
  auto small_ws = value.make_workspace(4);
  auto big_ws = value.make_workspace(23);
  VecD chunked(23), whole(23);
  value.predict(many, small_ws, chunked);
  value.forward(many, big_ws);
  whole = big_ws.output().col(0);
  CHECK((chunked - whole).cwiseAbs().maxCoeff() < 1e-14);
}

TEST_CASE("parameter files: round trip, and corrupt / truncated / foreign files raise IoError", "[nn]") {
  Generator gen(21);
  Vector low = Vector::Constant(2, -1.0), high = Vector::Constant(2, 2.0);
  GaussianPolicy<float> policy(3, low, high, gen, small_config());
  Vector mean(3), sd(3);
  mean << 0.5, 1.0, -1.0;
  sd << 1.0, 2.0, 3.0;
  policy.input_normalization().set(mean, sd);
  const std::string path = temp_path("policy.bin");
  dial::nn::save_parameters(path, policy);

  Generator other(22);
  GaussianPolicy<float> loaded(3, low, high, other, small_config());
  CHECK(loaded.parameters() != policy.parameters());
  dial::nn::load_parameters(path, loaded);
  CHECK(loaded.parameters() == policy.parameters());
  CHECK(loaded.input_normalization().shift == policy.input_normalization().shift);
  CHECK(loaded.input_normalization().inv_scale == policy.input_normalization().inv_scale);
  // The loaded policy acts as the saved one (so both halves of the normalisation came back).
  for (int i = 0; i < 3; ++i) {
    const Vector obs = Vector::Random(3) * 3.0;
    Vector a(2), b(2);
    policy.act_deterministic(obs, a);
    loaded.act_deterministic(obs, b);
    CHECK(a == b);
  }
  // A float file loads into a double policy of the same architecture.
  GaussianPolicy<double> as_double(3, low, high, other, small_config());
  dial::nn::load_parameters(path, as_double);
  CHECK(as_double.parameters().cast<float>() == policy.parameters());
  CHECK(as_double.input_normalization().shift.cast<float>() == policy.input_normalization().shift);
  CHECK(as_double.input_normalization().inv_scale.cast<float>() == policy.input_normalization().inv_scale);

  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }
  auto write = [&](const std::string& content) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(content.data(), static_cast<std::streamsize>(content.size()));
  };
  std::string flipped = bytes;
  flipped[bytes.size() / 2] = static_cast<char>(flipped[bytes.size() / 2] ^ 0x10);
  write(flipped);
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, loaded), Catch::Contains("checksum") && Catch::Contains(path));
  write(bytes.substr(0, bytes.size() - 20));
  CHECK_THROWS_AS(dial::nn::load_parameters(path, loaded), dial::IoError);
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, loaded), Catch::Contains(path));
  write("not a parameter file at all");
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, loaded), Catch::Contains("magic") && Catch::Contains(path));
  CHECK_THROWS_AS(dial::nn::load_parameters(temp_path("missing.bin"), loaded), dial::IoError);
  CHECK_THROWS_WITH(dial::nn::load_parameters(temp_path("missing.bin"), loaded),
                    Catch::Contains(temp_path("missing.bin")) && Catch::Contains("cannot open"));
  {
    // Valid checksums over truncated bodies (written by hand): the header ends before the first block, and a
    // block name runs past the end.
    auto with_checksum = [](std::string b) {
      const std::uint64_t sum = dial::nn::detail::fnv1a(b);
      b.append(reinterpret_cast<const char*>(&sum), 8);
      return b;
    };
    auto put32 = [](std::string& b, std::uint32_t v) { b.append(reinterpret_cast<const char*>(&v), 4); };
    std::string header("DIALPARM", 8);
    put32(header, dial::nn::kParameterFileVersion);
    put32(header, 1);  // one block
    write(with_checksum(header));
    CHECK_THROWS_WITH(dial::nn::load_parameters(path, loaded),
                      Catch::Contains(path) && Catch::Contains("truncated while reading a block name length"));
    std::string long_name = header;
    put32(long_name, 100);
    long_name += "policy";
    write(with_checksum(long_name));
    CHECK_THROWS_WITH(dial::nn::load_parameters(path, loaded),
                      Catch::Contains(path) && Catch::Contains("truncated in block 0"));
  }

  // A save that fails (here: its partial file cannot be created) leaves the previous file loadable.
  write(bytes);
  std::filesystem::create_directory(path + ".partial");
  const GaussianPolicy<float> fresh(3, low, high, other, small_config());
  REQUIRE(fresh.parameters() != policy.parameters());
  CHECK_THROWS_AS(dial::nn::save_parameters(path, fresh), dial::IoError);
  std::filesystem::remove(path + ".partial");
  dial::nn::load_parameters(path, loaded);
  CHECK(loaded.parameters() == policy.parameters());

  // Another architecture or action box is refused, and the target stays unchanged.
  write(bytes);
  auto cfg = small_config();
  cfg.hidden = {6, 6};
  GaussianPolicy<float> wider(3, low, high, other, cfg);
  const auto before = wider.parameters();
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, wider), Catch::Contains("layout"));
  CHECK(wider.parameters() == before);
  GaussianPolicy<float> other_box(3, low, Vector::Constant(2, 3.0), other, small_config());
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, other_box), Catch::Contains("action box"));

  // Value functions, and a version this build does not read.
  dial::nn::ValueFunction<double> value(3, gen);
  value.input_normalization().set(mean, sd);  // not the identity, so both blocks must come back
  dial::nn::save_parameters(path, value);
  dial::nn::ValueFunction<double> value2(3, other);
  dial::nn::load_parameters(path, value2);
  CHECK(value2.parameters() == value.parameters());
  CHECK(value2.input_normalization().shift == value.input_normalization().shift);
  CHECK(value2.input_normalization().inv_scale == value.input_normalization().inv_scale);
  {
    const Matrix obs = Matrix::Random(4, 3) * 3.0;
    auto ws = value.make_workspace(4);
    VecD v1(4), v2(4);
    value.predict(obs, ws, v1);
    value2.predict(obs, ws, v2);
    CHECK(v1 == v2);
  }
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, loaded), Catch::Contains("no block"));
  std::vector<dial::nn::ParameterBlock> blocks{{"x", {1.0, 2.0}}};
  dial::nn::write_parameter_file(path, blocks);
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }
  bytes[8] = 9;  // version 9, then fix the checksum so that only the version is wrong
  std::string body = bytes.substr(0, bytes.size() - 8);
  const std::uint64_t sum = dial::nn::detail::fnv1a(body);
  body.append(reinterpret_cast<const char*>(&sum), 8);
  write(body);
  CHECK_THROWS_WITH(dial::nn::read_parameter_file(path), Catch::Contains("version 9"));
  std::remove(path.c_str());
}

TEST_CASE("no heap allocation in forward, backward, Adam, clipping and single-sample policy calls", "[nn]") {
  Generator gen(31);
  const auto layout = dial::nn::MlpLayout::make(4, {256, 256}, 2, dial::nn::Activation::relu,
                                                dial::nn::Activation::tanh);
  dial::nn::Mlp<double> net_d(layout, gen);
  dial::nn::Mlp<float> net_f(layout, gen);
  auto ws_d = net_d.make_workspace(4000);
  auto ws_f = net_f.make_workspace(4000);
  const Matrix x_big = random_rows(4000, 4, gen), g_big = random_rows(4000, 2, gen);
  VecD grad_d = VecD::Zero(net_d.parameter_count());
  dial::VectorOf<float> grad_f = dial::VectorOf<float>::Zero(net_f.parameter_count());
  dial::nn::Adam<double> adam_d(net_d.parameter_count(), {});
  dial::nn::Adam<float> adam_f(net_f.parameter_count(), {});

  Vector low = Vector::Constant(2, -1.0), high = Vector::Constant(2, 1.0);
  GaussianPolicy<float> policy(4, low, high, gen);
  auto pws = policy.make_workspace(64);
  dial::VectorOf<float> lp(64), coef = dial::VectorOf<float>::Ones(64);
  dial::VectorOf<float> pgrad = dial::VectorOf<float>::Zero(policy.parameter_count());
  Vector obs = Vector::Constant(4, 0.2), action(2);
  const Matrix obs64 = random_rows(64, 4, gen), act64 = random_rows(64, 2, gen);
  dial::nn::ValueFunction<float> value(4, gen);
  auto vws = value.make_workspace(64);
  dial::VectorOf<float> values(4000);

  long news = 0;
  bool threw = false;
  std::string where;
  try {
    AllocationGuard guard;
    for (Index rows : {Index(1), Index(64), Index(4000)}) {
      net_d.forward(x_big.topRows(rows), ws_d);
      net_d.backward(ws_d, g_big.topRows(rows), grad_d, true);
      net_f.forward(x_big.topRows(rows), ws_f);
      net_f.backward(ws_f, g_big.topRows(rows), grad_f, true);
    }
    dial::nn::clip_gradient_norm(grad_d, 0.5);
    adam_d.step(net_d.parameters(), grad_d);
    adam_f.step(net_f.parameters(), grad_f);
    policy.act(obs, gen, action);
    policy.act_deterministic(obs, action);
    (void)policy.log_prob(obs, action);
    policy.evaluate(obs64, act64, pws, lp);
    policy.backward(pws, coef, 0.01f, pgrad);
    value.predict(x_big, vws, values);
    news = guard.count();
  } catch (const std::exception& e) {
    threw = true;
    where = e.what();
  }
  INFO(where);
  CHECK_FALSE(threw);  // Eigen's EIGEN_RUNTIME_NO_MALLOC check throws on any Eigen heap allocation
  CHECK(news == 0);    // and the allocation counter sees every other one
}

TEST_CASE("set_threads: forward, backward and the products give the same bits with 1, 2 and 3 threads, without "
          "allocating", "[nn]") {
  // nn::gemm splits large products by output tile; every tile is the same Eigen calls on any thread, so the
  // results must be bit-identical, and the pool hands out tasks without allocating.
  Generator gen(41);
  const auto layout = dial::nn::MlpLayout::make(5, {256, 256}, 3, dial::nn::Activation::relu,
                                                dial::nn::Activation::tanh);
  dial::nn::Mlp<double> net_d(layout, gen);
  dial::nn::Mlp<float> net_f(layout, gen);
  const Matrix x = random_rows(3000, 5, gen), g = random_rows(3000, 3, gen);
  const Matrix a = random_rows(700, 600, gen), b = random_rows(600, 300, gen);
  struct Result {
    Matrix out_d, product;
    dial::MatrixOf<float> out_f;
    VecD grad_d;
    dial::VectorOf<float> grad_f;
    std::uint64_t pool_loops = 0;  // loops the passes and the product handed to the pool's workers
  };
  auto compute = [&](int threads) {
    dial::set_threads(threads);
    CHECK(dial::threads() == threads);
    auto ws_d = net_d.make_workspace(3000);
    auto ws_f = net_f.make_workspace(3000);
    Result r;
    r.product.resize(700, 300);
    r.grad_d = VecD::Zero(net_d.parameter_count());
    r.grad_f = dial::VectorOf<float>::Zero(net_f.parameter_count());
    long news = 0;
    bool threw = false;
    const std::uint64_t loops_before = dial::pool_loops();
    {
      AllocationGuard guard;
      try {
        net_d.forward(x, ws_d);
        net_d.backward(ws_d, g, r.grad_d, true);
        net_f.forward(x, ws_f);
        net_f.backward(ws_f, g, r.grad_f, true);
        dial::nn::gemm(a, b, r.product, false);
      } catch (const std::exception&) {
        threw = true;
      }
      news = guard.count();
    }
    CHECK_FALSE(threw);
    CHECK(news == 0);
    r.pool_loops = dial::pool_loops() - loops_before;
    r.out_d = ws_d.output();
    r.out_f = ws_f.output();
    return r;
  };
  const Result one = compute(1), two = compute(2), three = compute(3);
  dial::set_threads(1);
  // The comparisons below mean something only if the threaded runs did split their products.
  CHECK(one.pool_loops == 0);
  CHECK(two.pool_loops > 0);
  CHECK(three.pool_loops == two.pool_loops);
  for (const Result* r : {&two, &three}) {
    CHECK(r->out_d == one.out_d);
    CHECK(r->out_f == one.out_f);
    CHECK(r->grad_d == one.grad_d);
    CHECK(r->grad_f == one.grad_f);
    CHECK(r->product == one.product);
  }
  CHECK((one.product - a * b).cwiseAbs().maxCoeff() < 1e-10);  // and the product is the product
}

TEST_CASE("nn::gemm splits a product over the pool exactly when it has two tiles and kParallelGemmWork", "[nn]") {
  Generator gen(43);
  const Matrix a = random_rows(700, 600, gen), b = random_rows(600, 300, gen);  // 1.26e8 multiply-adds
  const Matrix s = random_rows(64, 256, gen), w = random_rows(256, 256, gen);   // 4.2e6: below the gate
  const Matrix t = random_rows(1, 8400, gen), u = random_rows(8400, 1000, gen);  // 8.4e6, one row
  const Matrix p = random_rows(64, 4096, gen), q = random_rows(4096, 64, gen);   // 1.7e7, but one output tile
  Matrix ab(700, 300), sw(64, 256), tu(1, 1000), pq(64, 64);
  REQUIRE(dial::nn::detail::stack_elements<double>() / 256 >= 64);  // 64 x 64 outputs fit one tile
  REQUIRE(700.0 * 600.0 * 300.0 >= dial::nn::kParallelGemmWork);
  REQUIRE(64.0 * 256.0 * 256.0 < dial::nn::kParallelGemmWork);
  REQUIRE(8400.0 * 1000.0 >= dial::nn::kParallelGemmWork);
  for (const int threads : {1, 2}) {
    INFO("threads " << threads);
    dial::set_threads(threads);
    const std::uint64_t start = dial::pool_loops();
    dial::nn::gemm(a, b, ab, false);
    CHECK(dial::pool_loops() == start + (threads > 1 ? 1 : 0));
    dial::nn::gemm(s, w, sw, false);  // too small to pay for a wake of the pool
    CHECK(dial::pool_loops() == start + (threads > 1 ? 1 : 0));
    dial::nn::gemm(t, u, tu, false);  // large, and split by columns when one row is all it has
    CHECK(dial::pool_loops() == start + (threads > 1 ? 2 : 0));
    dial::nn::gemm(p, q, pq, false);  // one tile: nothing to split
    CHECK(dial::pool_loops() == start + (threads > 1 ? 2 : 0));
    CHECK((ab - a * b).cwiseAbs().maxCoeff() < 1e-10);
    CHECK((pq - p * q).cwiseAbs().maxCoeff() < 1e-8);
    CHECK((sw - s * w).cwiseAbs().maxCoeff() < 1e-10);
    CHECK((tu - t * u).cwiseAbs().maxCoeff() < 1e-8);
  }
  dial::set_threads(1);
}

TEST_CASE("allocation guards: both detectors fire on an allocation", "[nn]") {
  bool eigen_threw = false;
  long news = 0;
  {
    AllocationGuard guard;
    try {
      Matrix m(50, 50);
      m.setZero();
    } catch (const std::logic_error&) {
      eigen_threw = true;
    }
    Eigen::internal::set_is_malloc_allowed(true);
    std::vector<int> v(100, 1);
    news = guard.count();
  }
  CHECK(eigen_threw);
  CHECK(news >= 1);
}

TEST_CASE("gaussian policy and value function: observation width, indices, box and coefficients are checked", "[nn]") {
  Generator gen(5);
  const Vector low = Vector::Constant(1, -1.0), high = Vector::Constant(1, 1.0);
  GaussianPolicy<double> policy(2, low, high, gen, small_config());
  auto ws = policy.make_workspace(4);
  VecD lp(3);
  CHECK_THROWS_AS(policy.evaluate(Matrix::Zero(3, 1), Matrix::Zero(3, 1), ws, lp), dial::DimensionError);
  Vector out(3);
  CHECK_THROWS_WITH(policy.log_prob(Matrix::Zero(3, 5), Matrix::Zero(3, 1), out), Catch::Contains("5"));
  CHECK_THROWS_AS((void)policy.log_prob(Vector::Zero(5), Vector::Zero(1)), dial::DimensionError);
  // An empty batch on a fresh policy (its internal workspace never sized) is an empty result, not a crash.
  GaussianPolicy<double> fresh(2, low, high, gen, small_config());
  Vector none(0);
  fresh.log_prob(Matrix(0, 2), Matrix(0, 1), none);
  CHECK(none.size() == 0);

  CHECK_THROWS_WITH((void)policy.stddev(5), Catch::Contains("5"));
  CHECK_THROWS_AS((void)policy.stddev(-1), dial::InvalidArgument);
  CHECK(policy.stddev(0) == policy.stddev()(0));

  CHECK_THROWS_WITH(GaussianPolicy<double>(1, Vector::Constant(1, -1e308), Vector::Constant(1, 1e308), gen),
                    Catch::Contains("too wide"));
  CHECK_THROWS_AS(GaussianPolicy<float>(1, Vector::Constant(1, -1e39), Vector::Constant(1, 1e39), gen),
                  dial::InvalidArgument);
  CHECK_THROWS_AS(GaussianPolicy<float>(1, Vector::Constant(1, 0.0), Vector::Constant(1, 1e-50), gen),
                  dial::InvalidArgument);

  policy.evaluate(Matrix::Zero(2, 2), Matrix::Zero(2, 1), ws, lp.head(2));
  VecD grad = VecD::Zero(policy.parameter_count());
  CHECK_THROWS_AS(policy.backward(ws, VecD::Constant(2, std::nan("")), 0.0, grad), dial::InvalidArgument);
  CHECK_THROWS_AS(policy.backward(ws, VecD::Ones(2), std::nan(""), grad), dial::InvalidArgument);
  typename GaussianPolicy<double>::Workspace unconfigured;
  CHECK_THROWS_AS(policy.backward(unconfigured, VecD(0), 0.0, grad), dial::DimensionError);

  dial::nn::ValueFunctionConfig vc;
  vc.hidden = {4};
  dial::nn::ValueFunction<double> v(2, gen, vc);
  auto vws = v.make_workspace(4);
  CHECK_THROWS_AS(v.forward(Matrix::Ones(3, 5), vws), dial::DimensionError);
  VecD values(3);
  CHECK_THROWS_AS(v.predict(Matrix::Ones(3, 1), vws, values), dial::DimensionError);
  dial::nn::MlpWorkspace<double> never;
  CHECK_THROWS_AS(v.predict(Matrix::Ones(3, 2), never, values), dial::DimensionError);  // looped forever before
  dial::nn::InputNormalization<double> norm;
  norm.reset(2);
  CHECK_THROWS_AS((void)norm.apply(Matrix::Ones(1, 3)), dial::DimensionError);
}

TEST_CASE("parameter files: empty blocks, directories, out-of-range and non-positive entries", "[nn]") {
  const std::string path = temp_path("edge.bin");
  dial::nn::write_parameter_file(path, {{"x", {}}, {"y", {1.0, 2.0}}});
  const auto blocks = dial::nn::read_parameter_file(path);
  REQUIRE(blocks.size() == 2);
  CHECK(blocks[0].values.empty());
  CHECK(blocks[1].values == std::vector<double>{1.0, 2.0});
  const std::string dir = std::filesystem::temp_directory_path().string();
  CHECK_THROWS_AS(dial::nn::read_parameter_file(dir), dial::IoError);

  Generator gen(31);
  const Vector low = Vector::Constant(1, -1.0), high = Vector::Constant(1, 1.0);
  GaussianPolicy<float> policy(2, low, high, gen, small_config());
  dial::nn::save_parameters(path, policy);
  const auto saved = dial::nn::read_parameter_file(path);
  auto with = [&](const std::string& name, std::size_t i, double value) {
    auto b = saved;
    for (auto& block : b)
      if (block.name == name) block.values[i] = value;
    dial::nn::write_parameter_file(path, b);
  };
  GaussianPolicy<float> target = policy;
  const auto before = target.parameters();
  with("policy.parameters", 0, 1e300);  // finite in double, inf in float
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, target), Catch::Contains("entry 0"));
  with("policy.input_inv_scale", 1, 0.0);
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, target), Catch::Contains("entry 1") && Catch::Contains("positive"));
  with("policy.input_inv_scale", 0, -1.0);
  CHECK_THROWS_AS(dial::nn::load_parameters(path, target), dial::IoError);
  with("policy.input_inv_scale", 0, 1e-300);  // flushes to 0 in float
  CHECK_THROWS_AS(dial::nn::load_parameters(path, target), dial::IoError);
  CHECK(target.parameters() == before);
  with("policy.input_inv_scale", 0, 0.5);
  dial::nn::load_parameters(path, target);
  CHECK(target.input_normalization().inv_scale(0) == 0.5f);
  std::filesystem::remove(path);
}

TEST_CASE("parameter files: duplicate block names are refused on write and on read", "[nn]") {
  const std::string path = temp_path("duplicate.bin");
  std::filesystem::remove(path);
  CHECK_THROWS_AS(dial::nn::write_parameter_file(path, {{"a", {1.0}}, {"b", {}}, {"a", {2.0}}}),
                  dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::nn::write_parameter_file(path, {{"a", {1.0}}, {"a", {2.0}}}),
                    Catch::Contains("duplicate.bin") && Catch::Contains("'a'"));
  CHECK_FALSE(std::filesystem::exists(path));  // nothing written
  // A file holding a repeated name (written by hand: same bytes write_parameter_file would produce).
  std::string bytes("DIALPARM", 8);
  auto put32 = [&](std::uint32_t v) { bytes.append(reinterpret_cast<const char*>(&v), 4); };
  auto put64 = [&](std::uint64_t v) { bytes.append(reinterpret_cast<const char*>(&v), 8); };
  put32(dial::nn::kParameterFileVersion);
  put32(3);
  for (const char* name : {"policy.parameters", "x", "policy.parameters"}) {
    put32(static_cast<std::uint32_t>(std::string(name).size()));
    bytes += name;
    put64(1);
    const double v = 0.25;
    bytes.append(reinterpret_cast<const char*>(&v), 8);
  }
  put64(dial::nn::detail::fnv1a(bytes));
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  }
  CHECK_THROWS_AS(dial::nn::read_parameter_file(path), dial::IoError);
  CHECK_THROWS_WITH(dial::nn::read_parameter_file(path),
                    Catch::Contains("duplicate.bin") && Catch::Contains("'policy.parameters' twice"));
  // Distinct names still round trip.
  dial::nn::write_parameter_file(path, {{"a", {1.0}}, {"b", {2.0}}});
  CHECK(dial::nn::read_parameter_file(path).size() == 2);
  std::filesystem::remove(path);
}

TEST_CASE("parameter files: the action box is compared exactly, across float and double as saved", "[nn]") {
  const std::string path = temp_path("box.bin");
  Generator gen(8);
  // Bounds that are not floats, so the float policy's box differs from the double policy's.
  const Vector low = (Vector(2) << -0.1, -7.3).finished(), high = (Vector(2) << 0.3, 1e-3).finished();
  const GaussianPolicy<double> d(2, low, high, gen, small_config());
  const GaussianPolicy<float> f(2, low, high, gen, small_config());
  REQUIRE(d.action_low() != f.action_low());
  for (int saver = 0; saver < 2; ++saver) {  // every combination of saved and loading precision loads
    if (saver == 0) dial::nn::save_parameters(path, d);
    if (saver == 1) dial::nn::save_parameters(path, f);
    GaussianPolicy<double> into_d(2, low, high, gen, small_config());
    GaussianPolicy<float> into_f(2, low, high, gen, small_config());
    CHECK_NOTHROW(dial::nn::load_parameters(path, into_d));
    CHECK_NOTHROW(dial::nn::load_parameters(path, into_f));
  }
  // A double box 1e-9 away (relative) passed the former 1e-6 tolerance; it is another box.
  dial::nn::save_parameters(path, d);
  const Vector shifted = (Vector(2) << 0.3 * (1 + 1e-9), 1e-3).finished();
  GaussianPolicy<double> other(2, low, shifted, gen, small_config());
  const auto before = other.parameters();
  CHECK_THROWS_AS(dial::nn::load_parameters(path, other), dial::IoError);
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, other), Catch::Contains("action box (high entry 0"));
  CHECK(other.parameters() == before);
  // A float policy cannot tell boxes apart below its resolution, but does refuse a box 1e-6 away.
  const Vector shifted_f = (Vector(2) << 0.3 * (1 + 1e-6), 1e-3).finished();
  GaussianPolicy<float> other_f(2, low, shifted_f, gen, small_config());
  CHECK_THROWS_AS(dial::nn::load_parameters(path, other_f), dial::IoError);
  std::filesystem::remove(path);
}

TEST_CASE("a parameters() vector resized by the user raises DimensionError before any pass reads it", "[nn]") {
  // parameters() hands out the vector itself (values may change); a wrong size used to reach the passes, which
  // map every layer's block from it: out-of-bounds reads.
  Generator gen(12);
  const Vector low = Vector::Constant(2, -1.0), high = Vector::Constant(2, 1.0);
  GaussianPolicy<double> policy(3, low, high, gen, small_config());
  const Index count = policy.parameter_count();
  REQUIRE(count == policy.layout().parameter_count() + 2);
  const Matrix obs = Matrix::Zero(4, 3), act = Matrix::Zero(4, 2);
  Vector action(2), out(4);
  policy.parameters() = dial::VectorOf<double>::Zero(10);
  CHECK(policy.parameter_count() == count);  // the expected count, not the vector's size
  CHECK_THROWS_WITH(policy.act(obs.row(0).transpose(), gen, action),
                    Catch::Contains("GaussianPolicy parameters") && Catch::Contains("dimension 10, expected " +
                                                                                   std::to_string(count)));
  CHECK_THROWS_AS(policy.act_deterministic(obs.row(0).transpose(), action), dial::DimensionError);
  CHECK_THROWS_AS(policy.log_prob(obs, act, out), dial::DimensionError);
  CHECK_THROWS_AS(policy.entropy(), dial::DimensionError);
  CHECK_THROWS_AS(policy.stddev(), dial::DimensionError);
  auto ws = policy.make_workspace(4);
  dial::VectorOf<double> coef = dial::VectorOf<double>::Ones(4), grad = dial::VectorOf<double>::Zero(count);
  CHECK_THROWS_AS(policy.backward(ws, coef, 0.0, grad), dial::DimensionError);
  policy.parameters() = dial::VectorOf<double>::Zero(count);  // the right size works again
  CHECK_NOTHROW(policy.act_deterministic(obs.row(0).transpose(), action));
  CHECK(action == Vector::Zero(2));  // zero weights: tanh(0) = 0, the box's centre

  dial::nn::ValueFunctionConfig vc;
  vc.hidden = {8};
  dial::nn::ValueFunction<double> critic(3, gen, vc);
  const Index critic_count = critic.parameter_count();
  critic.parameters().conservativeResize(critic_count - 1);
  auto cws = critic.make_workspace(4);
  dial::VectorOf<double> values(4);
  CHECK_THROWS_WITH(critic.predict(obs, cws, values),
                    Catch::Contains("MLP parameters") &&
                        Catch::Contains("dimension " + std::to_string(critic_count - 1)));
  dial::nn::Mlp<double> mlp(dial::nn::MlpLayout::make(3, {8}, 1, dial::nn::Activation::relu,
                                                      dial::nn::Activation::identity),
                            gen);
  mlp.parameters().resize(mlp.parameter_count() + 1);
  CHECK_THROWS_AS(mlp.weight(1), dial::DimensionError);
  CHECK_THROWS_AS(mlp.bias(1), dial::DimensionError);
  auto mws = mlp.make_workspace(4);
  CHECK_THROWS_AS(mlp.forward(obs, mws), dial::DimensionError);
}

TEST_CASE("parameter files: trailing bytes and a block claiming more values than the file holds", "[nn]") {
  const std::string path = temp_path("claims.bin");
  auto write = [&](const std::string& content) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(content.data(), static_cast<std::streamsize>(content.size()));
  };
  auto with_checksum = [](std::string b) {
    const std::uint64_t sum = dial::nn::detail::fnv1a(b);
    b.append(reinterpret_cast<const char*>(&sum), 8);
    return b;
  };
  // A valid file with three bytes appended before its (recomputed) checksum.
  dial::nn::write_parameter_file(path, {{"x", {1.0, 2.0}}});
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }
  REQUIRE(dial::nn::read_parameter_file(path).size() == 1);
  write(with_checksum(bytes.substr(0, bytes.size() - 8) + "abc"));
  CHECK_THROWS_AS(dial::nn::read_parameter_file(path), dial::IoError);
  CHECK_THROWS_WITH(dial::nn::read_parameter_file(path), Catch::Contains("3 unexpected trailing bytes"));
  // Hand-written: one block "x" that claims N values but holds one (N = 2, and N = 2^62).
  for (const std::uint64_t claimed : {std::uint64_t(2), std::uint64_t(1) << 62}) {
    std::string b("DIALPARM", 8);
    auto put32 = [&](std::uint32_t v) { b.append(reinterpret_cast<const char*>(&v), 4); };
    put32(dial::nn::kParameterFileVersion);
    put32(1);
    put32(1);
    b += "x";
    b.append(reinterpret_cast<const char*>(&claimed), 8);
    const double v = 0.5;
    b.append(reinterpret_cast<const char*>(&v), 8);
    write(with_checksum(b));
    INFO("claimed " << claimed);
    CHECK_THROWS_AS(dial::nn::read_parameter_file(path), dial::IoError);
    CHECK_THROWS_WITH(dial::nn::read_parameter_file(path), Catch::Contains("claims " + std::to_string(claimed)));
  }
  std::filesystem::remove(path);
}

TEST_CASE("parameter files: a value function's layout and positive inverse scale are checked on load", "[nn]") {
  const std::string path = temp_path("value_checks.bin");
  Generator gen(41);
  dial::nn::ValueFunctionConfig relu, tanh_cfg;
  relu.hidden = {5};
  tanh_cfg.hidden = {5};
  tanh_cfg.hidden_activation = dial::nn::Activation::tanh;
  dial::nn::ValueFunction<double> saved(2, gen, relu);
  dial::nn::save_parameters(path, saved);
  // Same widths and parameter count, another hidden activation: another network.
  dial::nn::ValueFunction<double> other(2, gen, tanh_cfg);
  REQUIRE(other.parameter_count() == saved.parameter_count());
  const VecD before = other.parameters();
  CHECK_THROWS_WITH(dial::nn::load_parameters(path, other), Catch::Contains("value layout"));
  CHECK(other.parameters() == before);
  // An inverse scale of 0 or below is refused (InputNormalization::set needs stddev > 0).
  const auto blocks = dial::nn::read_parameter_file(path);
  for (const double bad : {0.0, -2.0}) {
    auto b = blocks;
    for (auto& block : b) {
      if (block.name == "value.input_inv_scale") block.values[1] = bad;
    }
    dial::nn::write_parameter_file(path, b);
    dial::nn::ValueFunction<double> target(2, gen, relu);
    const VecD target_before = target.parameters();
    INFO("inverse scale " << bad);
    CHECK_THROWS_AS(dial::nn::load_parameters(path, target), dial::IoError);
    CHECK_THROWS_WITH(dial::nn::load_parameters(path, target), Catch::Contains("entry 1") &&
                                                                   Catch::Contains("positive"));
    CHECK(target.parameters() == target_before);
    CHECK(target.input_normalization().inv_scale(1) == 1.0);
  }
  std::filesystem::remove(path);
}

TEST_CASE("input normalisation and initialisation refuse non-finite statistics and gains", "[nn]") {
  dial::nn::InputNormalization<double> norm;
  norm.reset(2);
  Vector mean(2);
  mean << 0.5, std::nan("");
  CHECK_THROWS_WITH(norm.set(mean, Vector::Ones(2)), Catch::Contains("mean"));
  mean(1) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_AS(norm.set(mean, Vector::Ones(2)), dial::InvalidArgument);
  CHECK(norm.shift(0) == 0.0);  // unchanged
  mean(1) = -1.0;
  norm.set(mean, Vector::Constant(2, 4.0));
  CHECK(norm.shift(1) == -1.0);
  CHECK(norm.inv_scale(1) == 0.25);
  // Both gains of the orthogonal initialisation must be finite.
  Generator gen(2);
  const auto layout = dial::nn::MlpLayout::make(2, {3}, 1, dial::nn::Activation::relu, dial::nn::Activation::identity);
  dial::nn::Initialization bad;
  bad.hidden_gain = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(dial::nn::Mlp<double>(layout, gen, bad), Catch::Contains("hidden_gain"));
  bad.hidden_gain = std::nan("");
  CHECK_THROWS_AS(dial::nn::Mlp<double>(layout, gen, bad), dial::InvalidArgument);
}
