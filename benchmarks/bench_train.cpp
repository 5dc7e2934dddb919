// Throughput of PPO-Lagrangian on CartPole (collect + update, 2x256 policy and critics) beside the plain-GEMM floor.
// Reference: issue 5 "Benchmark" (rollout 4,000, 10 epochs, minibatch 64); DESIGN 4.4; docs/performance.md.
#include <benchmark/benchmark.h>

#include <ctime>

#include "dial/envs/cart_pole.hpp"
#include "dial/nn/gemm.hpp"
#include "dial/nn/mlp.hpp"
#include "dial/rl/ppo_lagrangian.hpp"
#include "dial/rl/rollout.hpp"

namespace {

using dial::Index;
using dial::envs::CartPole;

constexpr Index kRollout = 4000;

/// CPU seconds of this thread: the machine is shared, so wall time measures the neighbours as much as us.
double cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
constexpr Index kHidden = 256;

dial::rl::PpoLagrangianConfig train_config() {
  dial::rl::PpoLagrangianConfig cfg;
  cfg.epochs = 10;
  cfg.minibatch_size = 64;
  cfg.horizon = 400;
  cfg.cost_budget = dial::rl::cost_budget_epsilon(5.0, cfg.gamma, 400);
  cfg.target_kl = 0.0;  // always all 10 epochs, as the PyTorch loop it is compared with
  return cfg;
}

/// Floating-point operations of one update (prepare + epochs) for the three networks, counted from the layer
/// shapes: forward 2*MA per row, backward 2*MA (weights) + 2*(MA - first layer) (inputs of layers 2..L).
double update_flops(const dial::nn::MlpLayout& layout, Index rows, Index epochs, Index networks) {
  const double ma = static_cast<double>(layout.multiply_adds());
  const double first = static_cast<double>(layout.width(0) * layout.width(1));
  const double per_row_train = 2 * ma + 2 * ma + 2 * (ma - first);
  const double per_row_predict = 2 * ma;
  return static_cast<double>(networks) * static_cast<double>(rows) *
         (static_cast<double>(epochs) * per_row_train + per_row_predict);
}

/// Collect + update, the end-to-end loop. Its counters are in CPU seconds of the benchmark thread.
template <class Scalar>
void BM_TrainCartPole(benchmark::State& state) {
  CartPole env;
  const auto cfg = train_config();
  dial::rl::PpoLagrangian<Scalar> ppo(env.observation_dim(), env.action_low(), env.action_high(), cfg, 1);
  dial::rl::RolloutCollector<CartPole> collector(env, 1, 2);
  dial::RolloutBuffer buffer(4, 1, 1, kRollout);
  dial::Vector costs(kRollout);
  double collect_s = 0, update_s = 0;
  for (auto _ : state) {
    const double t0 = cpu_seconds();
    buffer.clear();
    collector.collect(ppo.policy(), kRollout, buffer);
    const double t1 = cpu_seconds();
    costs = buffer.costs().col(0);
    auto stats = ppo.update(buffer, buffer.rewards(), costs);
    benchmark::DoNotOptimize(stats);
    const double t2 = cpu_seconds();
    collect_s += t1 - t0;
    update_s += t2 - t1;
  }
  const double iters = static_cast<double>(state.iterations());
  const double steps = iters * static_cast<double>(kRollout);
  state.counters["env_steps_per_s"] = steps / (collect_s + update_s);
  state.counters["s_per_100k_steps"] = (collect_s + update_s) / steps * 1e5;
  state.counters["rollout_s_per_100k"] = collect_s / steps * 1e5;
  state.counters["update_GFLOPs"] =
      update_flops(ppo.policy().layout(), kRollout, cfg.epochs, 3) * iters / update_s * 1e-9;
}
BENCHMARK_TEMPLATE(BM_TrainCartPole, float)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK_TEMPLATE(BM_TrainCartPole, double)->Unit(benchmark::kMillisecond)->Iterations(2);

/// The rollout alone: 4,000 CartPole steps with one single-row policy forward each.
template <class Scalar>
void BM_Rollout(benchmark::State& state) {
  CartPole env;
  dial::Generator gen(3);
  dial::nn::GaussianPolicy<Scalar> policy(4, env.action_low(), env.action_high(), gen);
  dial::rl::RolloutCollector<CartPole> collector(env, 1, 4);
  dial::RolloutBuffer buffer(4, 1, 1, kRollout);
  for (auto _ : state) {
    buffer.clear();
    collector.collect(policy, kRollout, buffer);
    benchmark::DoNotOptimize(buffer.rewards().data());
  }
  const double steps = static_cast<double>(state.iterations()) * static_cast<double>(kRollout);
  state.counters["rollout_s_per_100k"] = benchmark::Counter(steps / 1e5, benchmark::Counter::kIsRate |
                                                                             benchmark::Counter::kInvert);
}
BENCHMARK_TEMPLATE(BM_Rollout, float)->Unit(benchmark::kMillisecond);
BENCHMARK_TEMPLATE(BM_Rollout, double)->Unit(benchmark::kMillisecond);

/// One update on a fixed buffer (no rollout): its FLOP rate is the number compared with the GEMM floor.
template <class Scalar>
void BM_Update(benchmark::State& state) {
  CartPole env;
  const auto cfg = train_config();
  dial::rl::PpoLagrangian<Scalar> ppo(env.observation_dim(), env.action_low(), env.action_high(), cfg, 1);
  dial::rl::RolloutCollector<CartPole> collector(env, 1, 2);
  dial::RolloutBuffer buffer(4, 1, 1, kRollout);
  collector.collect(ppo.policy(), kRollout, buffer);
  const dial::Vector costs = buffer.costs().col(0);
  const dial::Vector rewards = buffer.rewards();
  for (auto _ : state) {
    auto stats = ppo.update(buffer, rewards, costs);
    benchmark::DoNotOptimize(stats);
  }
  state.counters["GFLOPs"] = benchmark::Counter(update_flops(ppo.policy().layout(), kRollout, cfg.epochs, 3) * 1e-9,
                                                benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK_TEMPLATE(BM_Update, float)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK_TEMPLATE(BM_Update, double)->Unit(benchmark::kMillisecond)->Iterations(2);

/// Forward + backward of one 2x256 network on a minibatch of 64 rows (4 inputs, 1 output).
template <class Scalar>
void BM_MlpForwardBackward(benchmark::State& state) {
  const Index batch = state.range(0);
  dial::Generator gen(5);
  const auto layout = dial::nn::MlpLayout::make(4, {kHidden, kHidden}, 1, dial::nn::Activation::relu,
                                                dial::nn::Activation::identity);
  dial::nn::Mlp<Scalar> net(layout, gen);
  auto ws = net.make_workspace(batch);
  const dial::MatrixOf<Scalar> x = dial::MatrixOf<Scalar>::Random(batch, 4);
  const dial::MatrixOf<Scalar> g = dial::MatrixOf<Scalar>::Random(batch, 1);
  dial::VectorOf<Scalar> grad = dial::VectorOf<Scalar>::Zero(net.parameter_count());
  for (auto _ : state) {
    net.forward(x, ws);
    net.backward(ws, g, grad);
    benchmark::DoNotOptimize(grad.data());
  }
  const double ma = static_cast<double>(layout.multiply_adds());
  const double flops = static_cast<double>(batch) * (2 * ma + 2 * ma + 2 * (ma - 4.0 * kHidden));
  state.counters["GFLOPs"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK_TEMPLATE(BM_MlpForwardBackward, float)->Arg(64)->Arg(1);
BENCHMARK_TEMPLATE(BM_MlpForwardBackward, double)->Arg(64)->Arg(1);

/// The three 256x256 products of a minibatch step for `rows` rows: forward rows x 256 * 256x256, weight gradient
/// 256 x rows * rows x 256, input gradient rows x 256 * (256x256)^T; through nn::gemm (Tiled) or as single Eigen
/// products.
template <class Scalar, bool Tiled>
void layer_products(benchmark::State& state, Index rows) {
  using Mat = dial::MatrixOf<Scalar>;
  const Index h = kHidden;
  const Mat x = Mat::Random(rows, h), w = Mat::Random(h, h), dz = Mat::Random(rows, h);
  Mat y(rows, h), gw = Mat::Zero(h, h), dx(rows, h);
  for (auto _ : state) {
    if constexpr (Tiled) {
      dial::nn::gemm(x, w, y, false);
      dial::nn::gemm(x.transpose(), dz, gw, true);
      dial::nn::gemm(dz, w.transpose(), dx, false);
    } else {
      y.noalias() = x * w;
      gw.noalias() += x.transpose() * dz;
      dx.noalias() = dz * w.transpose();
    }
    benchmark::DoNotOptimize(y.data());
    benchmark::DoNotOptimize(gw.data());
    benchmark::DoNotOptimize(dx.data());
  }
  state.counters["GFLOPs"] = benchmark::Counter(3.0 * 2.0 * double(rows) * double(h) * double(h) * 1e-9,
                                                benchmark::Counter::kIsIterationInvariantRate);
}

/// The floor: Eigen's plain GEMM (one call each, no tiling, no activations) at the three 256x256 shapes of a
/// minibatch step of 64 rows.
template <class Scalar>
void BM_PlainGemm(benchmark::State& state) {
  layer_products<Scalar, false>(state, 64);
}
BENCHMARK_TEMPLATE(BM_PlainGemm, float);
BENCHMARK_TEMPLATE(BM_PlainGemm, double);

/// The cost of nn::gemm's tiling (which keeps Eigen's packing blocks on the stack, so no product allocates):
/// the same three products for `rows` rows (64: a PPO minibatch; 4096: a large batch, such as the constraint
/// network's passes over a safe-IL epoch), through nn::gemm (Tiled = true) and as single Eigen products (false).
template <class Scalar, bool Tiled>
void BM_GemmTiling(benchmark::State& state) {
  layer_products<Scalar, Tiled>(state, state.range(0));
}
BENCHMARK_TEMPLATE(BM_GemmTiling, float, false)->Arg(64)->Arg(4096);
BENCHMARK_TEMPLATE(BM_GemmTiling, float, true)->Arg(64)->Arg(4096);
BENCHMARK_TEMPLATE(BM_GemmTiling, double, false)->Arg(64)->Arg(4096);
BENCHMARK_TEMPLATE(BM_GemmTiling, double, true)->Arg(64)->Arg(4096);

}  // namespace
