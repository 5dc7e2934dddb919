// Micro-benchmarks of the evaluation loop (against a hand-written rollout), the visitation histogram and CSV rows.
// Reference: DESIGN.md 4.6 (metrics) and 5 (no allocation per step); docs/performance.md, section "metrics and io".
#include <benchmark/benchmark.h>

#include <filesystem>
#include <string>

#include "dial/envs/mountain_car.hpp"
#include "dial/io/csv.hpp"
#include "dial/metrics/evaluate.hpp"

namespace {

using dial::envs::MountainCar;

// Baseline: the rollout loop a user would write by hand, summing reward and cost only.
void BM_ManualRollout_MountainCar(benchmark::State& state) {
  MountainCar env;
  dial::Generator gen(1);
  const MountainCar::Action action(0.3);
  std::int64_t steps = 0;
  for (auto _ : state) {
    auto observation = env.reset(gen);
    double rr = 0.0, cr = 0.0;
    for (dial::Index t = 0; t < env.max_episode_steps(); ++t) {
      const auto step = env.step(action);
      rr += step.reward;
      cr += step.cost(0);
      observation = step.observation;
      ++steps;
      if (step.terminated || step.truncated) break;
    }
    benchmark::DoNotOptimize(rr);
    benchmark::DoNotOptimize(cr);
    benchmark::DoNotOptimize(observation);
  }
  state.SetItemsProcessed(steps);
}
BENCHMARK(BM_ManualRollout_MountainCar);

// metrics::evaluate on the same episodes: finiteness checks, per-episode SE histogram (state_entropy = arg).
void BM_Evaluate_MountainCar(benchmark::State& state) {
  MountainCar env;
  dial::Generator gen(1);
  const MountainCar::Action action(0.3);
  dial::metrics::EvaluationOptions options;
  options.state_entropy = state.range(0) != 0;
  std::int64_t steps = 0;
  for (auto _ : state) {
    const auto stats = dial::metrics::evaluate(
        env, [&action](const MountainCar::Observation&, MountainCar::Action& out) { out = action; }, gen, 1, options);
    steps += stats[0].length;
    benchmark::DoNotOptimize(stats[0].reward_return);
  }
  state.SetItemsProcessed(steps);
}
BENCHMARK(BM_Evaluate_MountainCar)->Arg(0)->Arg(1)->ArgName("state_entropy");

void BM_VisitationHistogram_Add(benchmark::State& state) {
  const MountainCar env;
  dial::metrics::VisitationHistogram h(env.primary_dimensions());
  dial::Generator gen(2);
  Eigen::Vector2d point;
  for (auto _ : state) {
    point << gen.uniform(-1.3, 0.7), gen.uniform(-0.08, 0.08);
    h.add(point);
  }
  benchmark::DoNotOptimize(h.total());
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_VisitationHistogram_Add);

// One learning-curve row of 6 doubles; arg 1 flushes every row (the default), arg 0 does not.
void BM_CsvWriter_Row(benchmark::State& state) {
  const auto path = (std::filesystem::temp_directory_path() / "dial-bench-metrics.csv").string();
  {
    dial::io::CsvWriter writer(path, {"step", "RR", "CR", "kappa", "entropy", "kl"}, state.range(0) != 0);
    double step = 0.0;
    for (auto _ : state) {
      step += 1.0;
      writer.write_row({step, 92.93456789, 0.0123456789, 1.25, 4.0345, 1e-3 * step});
    }
    writer.close();
  }
  std::filesystem::remove(path);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_CsvWriter_Row)->Arg(0)->Arg(1)->ArgName("flush");

}  // namespace
