// Throughput of the exact Beta risk kernels (VaR, CVaR, CVaR + gradient, KL + gradient) against the Python peers'
// Monte-Carlo CVaR with 1,000 Beta samples per row. Reference: DESIGN.md 4.1; results in docs/performance.md.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <cmath>
#include <vector>

#include "dial/core/random.hpp"
#include "dial/math/beta.hpp"
#include "dial/math/beta_sampling.hpp"

namespace {

constexpr Eigen::Index kRows = 8192;

/// One batch of rows: a, b log-uniform on [lo, hi], lambda uniform on [1e-4, 1], from a fixed seed.
struct Batch {
  Eigen::ArrayXd a, b, lambda, value, d_a, d_b;
  Batch(double lo, double hi) : a(kRows), b(kRows), lambda(kRows), value(kRows), d_a(kRows), d_b(kRows) {
    dial::Generator g(2024);
    for (Eigen::Index i = 0; i < kRows; ++i) {
      a[i] = std::exp(g.uniform(std::log(lo), std::log(hi)));
      b[i] = std::exp(g.uniform(std::log(lo), std::log(hi)));
      lambda[i] = g.uniform(1e-4, 1.0);
    }
  }
};

/// range(0) selects the parameter range: 0 = the test grid's [0.05, 200], 1 = [0.5, 20] (typical network output).
const Batch& batch(const benchmark::State& state) {
  static const Batch wide(0.05, 200.0), moderate(0.5, 20.0);
  return state.range(0) == 0 ? wide : moderate;
}

void label(benchmark::State& state) {
  state.SetItemsProcessed(state.iterations() * kRows);
  state.SetLabel(state.range(0) == 0 ? "a,b in [0.05,200]" : "a,b in [0.5,20]");
}

void BM_beta_var(benchmark::State& state) {
  auto batch_copy = batch(state);
  for (auto _ : state) {
    dial::math::beta_var(batch_copy.a, batch_copy.b, batch_copy.lambda, batch_copy.value);
    benchmark::DoNotOptimize(batch_copy.value.data());
    benchmark::ClobberMemory();
  }
  label(state);
}

void BM_beta_cvar(benchmark::State& state) {
  auto batch_copy = batch(state);
  for (auto _ : state) {
    dial::math::beta_cvar(batch_copy.a, batch_copy.b, batch_copy.lambda, batch_copy.value);
    benchmark::DoNotOptimize(batch_copy.value.data());
    benchmark::ClobberMemory();
  }
  label(state);
}

void BM_beta_cvar_with_gradient(benchmark::State& state) {
  auto batch_copy = batch(state);
  for (auto _ : state) {
    dial::math::beta_cvar_with_gradient(batch_copy.a, batch_copy.b, batch_copy.lambda, batch_copy.value,
                                        batch_copy.d_a, batch_copy.d_b);
    benchmark::DoNotOptimize(batch_copy.d_b.data());
    benchmark::ClobberMemory();
  }
  label(state);
}

// One lambda for the whole batch, as the constraint model calls it.
void BM_beta_cvar_with_gradient_one_lambda(benchmark::State& state) {
  auto batch_copy = batch(state);
  for (auto _ : state) {
    dial::math::beta_cvar_with_gradient(batch_copy.a, batch_copy.b, 0.37, batch_copy.value, batch_copy.d_a,
                                        batch_copy.d_b);
    benchmark::DoNotOptimize(batch_copy.d_b.data());
    benchmark::ClobberMemory();
  }
  label(state);
}

void BM_beta_upper_cvar_with_gradient(benchmark::State& state) {
  auto batch_copy = batch(state);
  for (auto _ : state) {
    dial::math::beta_upper_cvar_with_gradient(batch_copy.a, batch_copy.b, batch_copy.lambda, batch_copy.value,
                                              batch_copy.d_a, batch_copy.d_b);
    benchmark::DoNotOptimize(batch_copy.d_b.data());
    benchmark::ClobberMemory();
  }
  label(state);
}

// KL of every row against the paper's feasibility prior Beta(0.9, 0.1) (DESIGN 4.2).
void BM_beta_kl_with_gradient(benchmark::State& state) {
  auto batch_copy = batch(state);
  for (auto _ : state) {
    dial::math::beta_kl_with_gradient(batch_copy.a, batch_copy.b, 0.9, 0.1, batch_copy.value, batch_copy.d_a,
                                      batch_copy.d_b);
    benchmark::DoNotOptimize(batch_copy.d_b.data());
    benchmark::ClobberMemory();
  }
  label(state);
}

// The peers' estimator: 1,000 Beta samples per row (two Gamma draws each), mean of the ceil(lambda n) smallest.
// Value only (the peers then differentiate through the samples, which costs more still).
void BM_monte_carlo_cvar_1000_samples(benchmark::State& state) {
  auto batch_copy = batch(state);
  std::vector<double> workspace(1000);
  dial::Generator g(11);
  for (auto _ : state) {
    for (Eigen::Index i = 0; i < kRows; ++i) {
      batch_copy.value[i] =
          dial::math::beta_cvar_monte_carlo(batch_copy.a[i], batch_copy.b[i], batch_copy.lambda[i], g, workspace);
    }
    benchmark::DoNotOptimize(batch_copy.value.data());
    benchmark::ClobberMemory();
  }
  label(state);
}

}  // namespace

BENCHMARK(BM_beta_var)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_beta_cvar)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_beta_cvar_with_gradient)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_beta_cvar_with_gradient_one_lambda)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_beta_upper_cvar_with_gradient)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_beta_kl_with_gradient)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_monte_carlo_cvar_1000_samples)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
