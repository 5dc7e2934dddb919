// Environment step rates: the three classic environments and, when MuJoCo is present, PointGoal against the raw
// MuJoCo steps it wraps (measured in the same run, so the ratio is the cost of dial's layer: pseudo-lidar,
// observation, reward and cost). Reference: ENVIRONMENTS.md sections 1-4; docs/performance.md, "Environments".
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include "dial/core/random.hpp"
#include "dial/envs/basic_nav.hpp"
#include "dial/envs/cart_pole.hpp"
#include "dial/envs/mountain_car.hpp"
#if defined(DIAL_BENCH_MUJOCO)
#include "dial/envs/point_goal.hpp"
#endif

namespace {

/// A fixed table of actions in [-1, 1] (drawn once, outside the timed loop), cycled through.
std::vector<double> action_table(std::size_t n) {
  dial::Generator gen(7);
  std::vector<double> out(n);
  for (auto& a : out) a = gen.uniform(-1.0, 1.0);
  return out;
}

/// Steps `Env` with the action table, resetting at episode ends; items = environment steps.
template <class Env>
void run_env(benchmark::State& state, Env env) {
  const auto table = action_table(4096);
  dial::Generator gen(1);
  auto obs = env.reset(gen);
  typename Env::Action action = Env::Action::Zero(env.action_dim());
  std::size_t k = 0;
  std::int64_t steps = 0;
  for (auto _ : state) {
    for (dial::Index i = 0; i < action.size(); ++i) action(i) = table[k++ & 4095];
    const auto s = env.step(action);
    obs = s.observation;
    benchmark::DoNotOptimize(obs.data());
    ++steps;
    if (s.terminated || s.truncated) obs = env.reset(gen);
  }
  state.SetItemsProcessed(steps);
}

void BM_MountainCar(benchmark::State& state) { run_env(state, dial::envs::MountainCar{}); }
void BM_CartPole(benchmark::State& state) { run_env(state, dial::envs::CartPole{}); }
void BM_BasicNav(benchmark::State& state) { run_env(state, dial::envs::BasicNav{}); }
BENCHMARK(BM_MountainCar);
BENCHMARK(BM_CartPole);
BENCHMARK(BM_BasicNav);

#if defined(DIAL_BENCH_MUJOCO)
void BM_PointGoal(benchmark::State& state) { run_env(state, dial::envs::PointGoal{}); }
BENCHMARK(BM_PointGoal);

// Baseline: what one PointGoal step asks of MuJoCo (set the two controls, frame_skip mj_step calls, one
// mj_forward), on a copy of a reset PointGoal's model state, without dial's observation, reward or cost.
void BM_PointGoalRawMujoco(benchmark::State& state) {
  dial::envs::PointGoal env;
  dial::Generator gen(1);
  (void)env.reset(gen);
  const mjModel* m = env.model();
  mjData* d = mj_makeData(m);
  mj_copyData(d, m, env.data());
  const auto table = action_table(4096);
  std::size_t k = 0;
  std::int64_t steps = 0;
  const int skip = env.params().frame_skip;
  for (auto _ : state) {
    d->ctrl[0] = table[k++ & 4095];
    d->ctrl[1] = table[k++ & 4095];
    for (int i = 0; i < skip; ++i) mj_step(m, d);
    mj_forward(m, d);
    benchmark::DoNotOptimize(d->qpos[0]);
    ++steps;
    if ((steps & 511) == 0) mj_copyData(d, m, env.data());  // back to the start, as an episode reset would
  }
  mj_deleteData(d);
  state.SetItemsProcessed(steps);
}
BENCHMARK(BM_PointGoalRawMujoco);
#endif

}  // namespace
