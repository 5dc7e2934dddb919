// Benchmarks of the k-NN entropy: prepare (neighbour search) per backend and one weighted re-evaluation.
// Reference: paper Eq. 9-10, DESIGN.md sections 4.3 and 6; results in docs/performance.md ("entropy").
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "dial/core/random.hpp"
#include "dial/entropy/knn_entropy.hpp"

namespace {

using dial::Index;
using dial::Matrix;
using dial::Vector;
using dial::entropy::KnnBackend;
using dial::entropy::KnnEntropy;
using dial::entropy::KnnEntropyConfig;

// Uniform points on [0,1]^d: the hard case for a KD-tree in high dimension (no low-dimensional structure).
Matrix points(Index m, Index d) {
  dial::Generator gen(2024);
  Matrix x(m, d);
  for (Index i = 0; i < m; ++i) {
    for (Index c = 0; c < d; ++c) x(i, c) = gen.uniform();
  }
  return x;
}

Vector weights(Index m) {
  dial::Generator gen(7);
  Vector w(m);
  for (Index j = 0; j < m; ++j) w(j) = std::exp(0.3 * gen.normal());
  return w / w.sum();
}

void prepare(benchmark::State& state, KnnBackend backend) {
  const Index d = state.range(0);
  const Index m = state.range(1);
  const Matrix x = points(m, d);
  KnnEntropyConfig config;
  config.backend = backend;
  KnnEntropy estimator(config);
  for (auto _ : state) {
    estimator.prepare(x);
    benchmark::DoNotOptimize(estimator.entropy());
  }
  state.counters["fallback_rows"] = static_cast<double>(estimator.exact_fallback_rows());
}

void BM_PrepareKdTree(benchmark::State& state) { prepare(state, KnnBackend::kd_tree); }
void BM_PrepareBruteForce(benchmark::State& state) { prepare(state, KnnBackend::brute_force); }

// Baseline: a plain brute force in double precision, full distance matrix in 256-row GEMM blocks
// (||x||^2 + ||y||^2 - 2 x.y) with a per-row selection of the k+1 smallest, as DESIGN 6 measured (~1.2 s).
void BM_PrepareDoubleGemmBaseline(benchmark::State& state) {
  const Index d = state.range(0);
  const Index m = state.range(1);
  const Matrix x = points(m, d);
  constexpr int kk = 5;
  constexpr Index kBlock = 256;
  Matrix block(kBlock, m);
  const Vector norms = x.rowwise().squaredNorm();
  dial::MatrixOf<dial::entropy::NeighbourIndex> indices(m, kk);
  Matrix distances(m, kk);
  for (auto _ : state) {
    for (Index i0 = 0; i0 < m; i0 += kBlock) {
      const Index rows = std::min(kBlock, m - i0);
      block.topRows(rows).noalias() = x.middleRows(i0, rows) * x.transpose();
      for (Index r = 0; r < rows; ++r) {
        double* best_d = distances.row(i0 + r).data();
        dial::entropy::NeighbourIndex* best_i = indices.row(i0 + r).data();
        int kept = 0;
        for (Index j = 0; j < m; ++j) {
          const double d2 = std::max(0.0, norms(i0 + r) + norms(j) - 2.0 * block(r, j));
          dial::entropy::detail::insert_sorted(best_d, best_i, kept, kk, d2,
                                               static_cast<dial::entropy::NeighbourIndex>(j));
        }
      }
    }
    benchmark::DoNotOptimize(distances.data());
  }
}

// One weighted re-evaluation as the trust-region loop does it: Eq. 10 with its gradient, then the KL.
void BM_Reevaluate(benchmark::State& state) {
  const Index d = state.range(0);
  const Index m = state.range(1);
  KnnEntropy estimator;
  estimator.prepare(points(m, d));
  const Vector w = weights(m);
  Vector gradient(m);
  for (auto _ : state) {
    benchmark::DoNotOptimize(estimator.entropy_and_gradient(w, gradient));
    benchmark::DoNotOptimize(estimator.kl(w));
    benchmark::ClobberMemory();
  }
}

void BM_EntropyOnly(benchmark::State& state) {
  const Index d = state.range(0);
  const Index m = state.range(1);
  KnnEntropy estimator;
  estimator.prepare(points(m, d));
  const Vector w = weights(m);
  for (auto _ : state) benchmark::DoNotOptimize(estimator.entropy(w));
}

void sizes(benchmark::internal::Benchmark* b) {
  for (Index d : {2, 4, 36}) {
    for (Index m : {8000, 20000}) b->Args({d, m});
  }
}

}  // namespace

BENCHMARK(BM_PrepareKdTree)->Args({2, 8000})->Args({2, 20000})->Args({4, 8000})->Args({4, 20000})
    ->Unit(benchmark::kMillisecond);
// A KD-tree in 36-D takes seconds per search: one iteration each.
BENCHMARK(BM_PrepareKdTree)->Args({36, 8000})->Args({36, 20000})->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK(BM_PrepareBruteForce)->Apply(sizes)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_PrepareDoubleGemmBaseline)->Args({36, 8000})->Args({36, 20000})->Unit(benchmark::kMillisecond)
    ->Iterations(1);
BENCHMARK(BM_Reevaluate)->Apply(sizes)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_EntropyOnly)->Args({2, 20000})->Args({36, 20000})->Unit(benchmark::kMicrosecond);
