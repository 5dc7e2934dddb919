// Tests of the k-NN backends (KD-tree vs brute force vs a naive search) and of the gradients: dH/dlog w and
// the end-to-end map from per-step log-probabilities to H, both against central differences.
// Reference: paper Eq. 10, DESIGN.md section 4.3.
#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>

#include "dial/core/random.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/entropy/knn_entropy.hpp"
#include "random_weights.hpp"

namespace {

using dial::Index;
using dial::Matrix;
using dial::Vector;
using dial_test::random_weights;
using dial::entropy::BruteForceWorkspace;
using dial::entropy::KnnBackend;
using dial::entropy::KnnEntropy;
using dial::entropy::KnnEntropyConfig;
using dial::entropy::NeighbourTable;

Matrix random_points(Index m, Index d, std::uint64_t seed, bool gaussian) {
  dial::Generator gen(seed);
  Matrix x(m, d);
  for (Index i = 0; i < m; ++i) {
    for (Index c = 0; c < d; ++c) x(i, c) = gaussian ? gen.normal() : gen.uniform();
  }
  return x;
}

/// Naive exact search: sorts all squared distances of each row (self first at distance 0).
NeighbourTable naive_neighbours(const Matrix& x, int k) {
  NeighbourTable table;
  table.resize(x.rows(), k);
  for (Index i = 0; i < x.rows(); ++i) {
    std::vector<std::pair<double, Index>> all;
    for (Index j = 0; j < x.rows(); ++j) {
      if (j != i) all.emplace_back((x.row(i) - x.row(j)).squaredNorm(), j);
    }
    std::partial_sort(all.begin(), all.begin() + k, all.end());
    table.indices(i, 0) = static_cast<dial::entropy::NeighbourIndex>(i);
    table.squared_distances(i, 0) = 0.0;
    for (int c = 0; c < k; ++c) {
      table.indices(i, c + 1) = static_cast<dial::entropy::NeighbourIndex>(all[static_cast<std::size_t>(c)].second);
      table.squared_distances(i, c + 1) = all[static_cast<std::size_t>(c)].first;
    }
  }
  return table;
}

void require_same_distances(const NeighbourTable& a, const NeighbourTable& b) {
  REQUIRE(a.points() == b.points());
  REQUIRE(a.k() == b.k());
  for (Index i = 0; i < a.points(); ++i) {
    for (int c = 0; c <= a.k(); ++c) {
      REQUIRE(a.squared_distances(i, c) == Approx(b.squared_distances(i, c)).epsilon(1e-12).margin(1e-300));
    }
  }
}

/// Eq. 10 with free (unnormalised) weights, from the estimator's neighbour table and log-volumes: what
/// gradient() differentiates. Written out here, independently of the estimator's own loop.
double eq10_free(const KnnEntropy& estimator, const Vector& w) {
  const auto& table = estimator.neighbours();
  const int k = estimator.k();
  double h = 0.0;
  for (Index i = 0; i < table.points(); ++i) {
    double big_w = 0.0;
    for (int c = 0; c < k; ++c) big_w += w(table.indices(i, c));
    h -= big_w / k * (std::log(big_w) - estimator.log_volumes()(i));
  }
  return h + estimator.bias_correction();
}

struct Span {
  Index begin;
  Index length;
};

}  // namespace

TEST_CASE("KD-tree and brute force find the same neighbours as a naive search", "[entropy]") {
  for (bool gaussian : {false, true}) {
    for (Index d : {1, 2, 3, 4, 5, 8, 12, 36}) {
      const Matrix x = random_points(700, d, 100 + static_cast<std::uint64_t>(d), gaussian);
      const NeighbourTable expected = naive_neighbours(x, 4);
      NeighbourTable tree;
      NeighbourTable brute;
      BruteForceWorkspace workspace;
      dial::entropy::kd_tree_neighbours(x, 4, tree);
      // Small blocks so that several diagonal and off-diagonal blocks and the tails are exercised.
      dial::entropy::BruteForceConfig config;
      config.row_block = 64;
      config.column_block = 100;
      const auto stats = dial::entropy::brute_force_neighbours(x, 4, brute, workspace, config);
      INFO("d = " << d << (gaussian ? " gaussian" : " uniform") << ", fallback rows " << stats.exact_fallback_rows);
      REQUIRE(tree.indices == expected.indices);
      REQUIRE(brute.indices == expected.indices);
      require_same_distances(tree, expected);
      require_same_distances(brute, expected);
      // Dense low-dimensional data has neighbour gaps near the float error bound, so some rows fall back to
      // the exact search there (still exact); from d = 8 on the screening certifies every row.
      if (d >= 8) REQUIRE(stats.exact_fallback_rows == 0);
    }
  }
}

TEST_CASE("brute force: a column block narrower than the row block still finds the exact neighbours", "[entropy]") {
  // The block buffer must hold the row_block x row_block diagonal block even when column_block is smaller.
  const Matrix x = random_points(300, 5, 77, false);
  const NeighbourTable expected = naive_neighbours(x, 4);
  dial::entropy::BruteForceConfig config;
  config.row_block = 64;
  config.column_block = 16;
  NeighbourTable brute;
  BruteForceWorkspace workspace;
  (void)dial::entropy::brute_force_neighbours(x, 4, brute, workspace, config);
  REQUIRE(brute.indices == expected.indices);
  require_same_distances(brute, expected);
}

TEST_CASE("both backends agree on 20,000 points in 2-D and 8-D", "[entropy][heavy]") {
  // [heavy]: a 20,000-point brute force is 4e8 distances, slow under the sanitizers at -O1.
  for (Index d : {2, 8}) {
    const Matrix x = random_points(20000, d, 7 + static_cast<std::uint64_t>(d), true);
    NeighbourTable tree;
    NeighbourTable brute;
    BruteForceWorkspace workspace;
    dial::entropy::kd_tree_neighbours(x, 4, tree);
    (void)dial::entropy::brute_force_neighbours(x, 4, brute, workspace);
    INFO("d = " << d);
    REQUIRE(tree.indices == brute.indices);
    require_same_distances(tree, brute);
  }
}

TEST_CASE("the backends read strided views and survive large offsets and tiny scales", "[entropy]") {
  const Matrix wide = random_points(400, 9, 3, true);
  const Matrix x = wide.middleCols(2, 5);  // contiguous copy of a strided block
  const NeighbourTable expected = naive_neighbours(x, 3);
  NeighbourTable tree;
  NeighbourTable brute;
  BruteForceWorkspace workspace;
  dial::entropy::kd_tree_neighbours(wide.middleCols(2, 5), 3, tree);
  (void)dial::entropy::brute_force_neighbours(wide.middleCols(2, 5), 3, brute, workspace);
  REQUIRE(tree.indices == expected.indices);
  REQUIRE(brute.indices == expected.indices);

  // Offset 1e6, spread 1e-3: the squared norms would cancel catastrophically in float without centring.
  const Matrix shifted = (x.array() * 1e-3 + 1e6).matrix();
  const NeighbourTable shifted_expected = naive_neighbours(shifted, 3);
  (void)dial::entropy::brute_force_neighbours(shifted, 3, brute, workspace);
  REQUIRE(brute.indices == shifted_expected.indices);
  require_same_distances(brute, shifted_expected);
  // Coordinates near 1e-200: far below float's range, fine after the power-of-two scaling.
  const Matrix tiny = x * 1e-200;
  (void)dial::entropy::brute_force_neighbours(tiny, 3, brute, workspace);
  REQUIRE(brute.indices == expected.indices);
}

TEST_CASE("ties and duplicates: exact distances, the point itself first", "[entropy]") {
  // Integer lattice: many equal distances, so neighbour sets are defined only up to ties. With k = 2 the
  // 6 lattice neighbours at distance 1 fill all k+1+3 candidates, the float screening cannot certify the
  // rows and they are re-searched exactly.
  Matrix lattice(216, 3);
  for (Index i = 0; i < 216; ++i) lattice.row(i) << static_cast<double>(i % 6), static_cast<double>((i / 6) % 6),
                                  static_cast<double>(i / 36);
  const NeighbourTable expected = naive_neighbours(lattice, 2);
  NeighbourTable tree;
  NeighbourTable brute;
  BruteForceWorkspace workspace;
  dial::entropy::kd_tree_neighbours(lattice, 2, tree);
  const auto stats = dial::entropy::brute_force_neighbours(lattice, 2, brute, workspace);
  require_same_distances(tree, expected);
  require_same_distances(brute, expected);
  REQUIRE(stats.exact_fallback_rows > 0);
  for (Index i = 0; i < 216; ++i) {
    REQUIRE(tree.indices(i, 0) == i);
    REQUIRE(brute.indices(i, 0) == i);
  }
  // Exact duplicates (each row 8 times): the point itself is still listed first, the others at distance 0.
  Matrix copies(80, 2);
  for (Index i = 0; i < 80; ++i) copies.row(i) << static_cast<double>(i / 8), 0.5;
  dial::entropy::kd_tree_neighbours(copies, 4, tree);
  (void)dial::entropy::brute_force_neighbours(copies, 4, brute, workspace);
  for (Index i = 0; i < 80; ++i) {
    for (const NeighbourTable* table : {&tree, &brute}) {
      REQUIRE(table->indices(i, 0) == i);
      REQUIRE(table->squared_distances(i, 4) == 0.0);
      for (int c = 1; c <= 4; ++c) {
        REQUIRE(table->indices(i, c) != i);
        REQUIRE(table->indices(i, c) / 8 == i / 8);
      }
    }
  }
}

TEST_CASE("dH/dlog w matches central differences of Eq. 10 with free weights", "[entropy]") {
  for (KnnBackend backend : {KnnBackend::kd_tree, KnnBackend::brute_force}) {
    KnnEntropyConfig config;
    config.backend = backend;
    config.k = 3;
    KnnEntropy estimator(config);
    estimator.prepare(random_points(60, 2, 12, true));
    const Vector w = random_weights(60, 13);
    Vector gradient(60);
    const double h = estimator.entropy_and_gradient(w, gradient);
    REQUIRE(h == Approx(estimator.entropy(w)).epsilon(1e-14));
    REQUIRE(h == Approx(eq10_free(estimator, w)).epsilon(1e-12));
    constexpr double kStep = 1e-5;
    for (Index j = 0; j < 60; ++j) {
      Vector up = w;
      Vector down = w;
      up(j) *= std::exp(kStep);
      down(j) *= std::exp(-kStep);
      const double numeric = (eq10_free(estimator, up) - eq10_free(estimator, down)) / (2.0 * kStep);
      INFO("j = " << j);
      REQUIRE(gradient(j) == Approx(numeric).epsilon(1e-6).margin(1e-10));
    }
  }
}

TEST_CASE("importance weights are normalised prefix products, computed without overflow", "[entropy]") {
  const std::vector<Span> spans{{0, 3}, {3, 2}};
  Vector log_ratios(5);
  log_ratios << 0.1, -0.2, 0.3, 0.5, -1.0;
  Vector w(5);
  (void)dial::entropy::importance_weights(log_ratios, spans, w);
  Vector expected(5);
  expected << std::exp(0.1), std::exp(-0.1), std::exp(0.2), std::exp(0.5), std::exp(-0.5);
  expected /= expected.sum();
  for (Index j = 0; j < 5; ++j) REQUIRE(w(j) == Approx(expected(j)).epsilon(1e-14));

  // 400 steps of log ratio 5 each: exp(2000) overflows a double, log-sum-exp does not.
  const std::vector<Span> long_span{{0, 400}, {400, 400}};
  Vector big = Vector::Constant(800, 5.0);
  big.tail(400).setConstant(-5.0);
  Vector wb(800);
  const double log_normaliser = dial::entropy::importance_weights(big, long_span, wb);
  REQUIRE(wb.allFinite());
  REQUIRE(wb.sum() == Approx(1.0).epsilon(1e-14));
  REQUIRE(wb(399) > 0.99);  // the last state of the favoured trajectory dominates
  // sum_j exp(prefix_j) = e^2000 (1 + e^-5 + e^-10 + ...) + (negligible second trajectory).
  REQUIRE(log_normaliser == Approx(2000.0 - std::log1p(-std::exp(-5.0))).epsilon(1e-12));

  // Errors: views that do not tile the batch, NaN ratios, wrong output size.
  const std::vector<Span> gap{{0, 2}, {3, 2}};
  REQUIRE_THROWS_AS(dial::entropy::importance_weights(log_ratios, gap, w), dial::DimensionError);
  const std::vector<Span> short_cover{{0, 4}};
  REQUIRE_THROWS_AS(dial::entropy::importance_weights(log_ratios, short_cover, w), dial::DimensionError);
  Vector nan_ratios = log_ratios;
  nan_ratios(2) = std::numeric_limits<double>::quiet_NaN();
  REQUIRE_THROWS_AS(dial::entropy::importance_weights(nan_ratios, spans, w), dial::InvalidArgument);
  Vector small(4);
  REQUIRE_THROWS_AS(dial::entropy::importance_weights(log_ratios, spans, small), dial::DimensionError);
}

TEST_CASE("importance weights: a cumulative log ratio that overflows raises NumericalError", "[entropy]") {
  // Every ratio is finite, but the prefix sum 1e308 + 1e308 is +inf: exp(inf - inf) would be NaN weights.
  const std::vector<Span> one{{0, 2}};
  Vector log_ratios(2);
  log_ratios << 1e308, 1e308;
  Vector w(2);
  REQUIRE_THROWS_AS(dial::entropy::importance_weights(log_ratios, one, w), dial::NumericalError);
  // The same magnitudes in two trajectories do not overflow: prefixes 1e308 and 1e308, weights 1/2 each.
  const std::vector<Span> two{{0, 1}, {1, 1}};
  const double log_normaliser = dial::entropy::importance_weights(log_ratios, two, w);
  CHECK(w(0) == 0.5);
  CHECK(w(1) == 0.5);
  CHECK(log_normaliser == Approx(1e308).epsilon(1e-15));
}

TEST_CASE("end to end: dH/dlog pi(a_t|s_t) matches central differences through the weights", "[entropy]") {
  // Four trajectories of different lengths in a RolloutBuffer; particles are the next-states in buffer order.
  dial::Generator gen(99);
  dial::RolloutBuffer buffer(2, 1, 1, 64);
  const Index lengths[] = {5, 9, 7, 12};
  for (Index length : lengths) {
    Vector s(2);
    s << gen.normal(), gen.normal();
    for (Index t = 0; t < length; ++t) {
      dial::Step<Vector> step;
      step.observation = s + 0.4 * Vector::NullaryExpr(2, [&] { return gen.normal(); });
      step.cost = dial::CostVector::Zero(1);
      step.truncated = (t + 1 == length);
      Vector action = Vector::Constant(1, gen.normal());
      buffer.push(s, action, step);
      s = step.observation;
    }
  }
  const Index n = buffer.size();
  REQUIRE(buffer.trajectory_count() == 4);
  for (KnnBackend backend : {KnnBackend::kd_tree, KnnBackend::brute_force}) {
    KnnEntropyConfig config;
    config.backend = backend;
    KnnEntropy estimator(config);
    estimator.prepare(buffer.next_observations());
    Vector log_ratios(n);
    for (Index t = 0; t < n; ++t) log_ratios(t) = 0.3 * gen.normal();
    const auto entropy_of = [&](const Vector& r) {
      Vector w(n);
      (void)dial::entropy::importance_weights(r, buffer.trajectories(), w);
      return estimator.entropy(w);
    };
    Vector w(n);
    Vector dh_dlogw(n);
    Vector coefficients(n);
    (void)dial::entropy::importance_weights(log_ratios, buffer.trajectories(), w);
    estimator.gradient(w, dh_dlogw);
    dial::entropy::log_prob_coefficients(w, dh_dlogw, buffer.trajectories(), coefficients);
    constexpr double kStep = 1e-5;
    for (Index t = 0; t < n; ++t) {
      Vector up = log_ratios;
      Vector down = log_ratios;
      up(t) += kStep;
      down(t) -= kStep;
      const double numeric = (entropy_of(up) - entropy_of(down)) / (2.0 * kStep);
      INFO("backend " << dial::entropy::to_string(backend) << ", step " << t);
      REQUIRE(coefficients(t) == Approx(numeric).epsilon(1e-6).margin(1e-9));
    }
    // Shifting every log ratio of one trajectory's first step by the same amount reweights whole
    // trajectories; shifting all rows' prefixes uniformly (every trajectory's first step) changes nothing.
    Vector shifted = log_ratios;
    for (const auto& view : buffer.trajectories()) shifted(view.begin) += 0.7;
    REQUIRE(entropy_of(shifted) == Approx(entropy_of(log_ratios)).epsilon(1e-12));
  }
}

TEST_CASE("the documented example compiles and runs", "[entropy]") {
  // Set-up the snippet in docs/entropy.md assumes: a buffer of trajectories and per-step log-ratios.
  dial::Generator gen(5);
  dial::RolloutBuffer buffer(2, 1, 1, 256);
  for (int episode = 0; episode < 4; ++episode) {
    Vector s = Vector::Zero(2);
    for (int t = 0; t < 50; ++t) {
      dial::Step<Vector> step;
      step.observation = s + Vector::NullaryExpr(2, [&] { return 0.1 * gen.normal(); });
      step.cost = dial::CostVector::Zero(1);
      step.truncated = (t == 49);
      buffer.push(s, Vector::Constant(1, gen.normal()), step);
      s = step.observation;
    }
  }
  const Index n = buffer.size();
  Vector log_ratios(n);
  for (Index t = 0; t < n; ++t) log_ratios(t) = 0.01 * gen.normal();
  const double delta = 0.1;

  // --- docs/entropy.md, verbatim ---
  dial::entropy::KnnEntropy estimator;                 // k = 4, backend chosen by dimension
  estimator.prepare(buffer.next_observations());       // rows = particles s_1..s_T of every trajectory
  const double h0 = estimator.entropy();               // Eq. 9

  dial::Vector w(n), dh_dlogw(n), c(n);
  dial::entropy::importance_weights(log_ratios, buffer.trajectories(), w);  // log pi - log pi_old per step
  if (estimator.kl(w) <= delta) {                                             // trust region
    const double h = estimator.entropy_and_gradient(w, dh_dlogw);            // Eq. 10 and dH/dlog w
    dial::entropy::log_prob_coefficients(w, dh_dlogw, buffer.trajectories(), c);
    // policy gradient of H: sum_t c(t) * grad_theta log pi_theta(a_t | s_t)
    REQUIRE(std::abs(h - h0) < 0.1);  // small log-ratios: a small change of the estimate
  }
  // --- end of the snippet ---
  REQUIRE(estimator.kl(w) <= delta);
  REQUIRE(c.allFinite());
}

TEST_CASE("the smallest batches (M = k+1, k+2) work on both backends", "[entropy]") {
  for (Index m : {5, 6, 9}) {
    for (Index d : {1, 3, 36}) {
      const Matrix x = random_points(m, d, 300 + static_cast<std::uint64_t>(m * d), true);
      const NeighbourTable expected = naive_neighbours(x, 4);
      NeighbourTable tree;
      NeighbourTable brute;
      BruteForceWorkspace workspace;
      dial::entropy::kd_tree_neighbours(x, 4, tree);
      const auto stats = dial::entropy::brute_force_neighbours(x, 4, brute, workspace);
      INFO("M = " << m << ", d = " << d);
      REQUIRE(tree.indices == expected.indices);
      REQUIRE(brute.indices == expected.indices);
      require_same_distances(brute, expected);
      if (m <= 8) REQUIRE(stats.exact_fallback_rows == 0);  // M <= k+1+3: every point is a candidate
    }
  }
}

TEST_CASE("squared distances that overflow raise NumericalError on both backends, never garbage", "[entropy]") {
  // Spacing 1e155: every squared distance overflows to +inf; nanoflann then finds only the point itself.
  Matrix spread(8, 1);
  for (Index i = 0; i < 8; ++i) spread(i, 0) = static_cast<double>(i - 4) * 1e155;
  NeighbourTable table;
  BruteForceWorkspace workspace;
  REQUIRE_THROWS_AS(dial::entropy::kd_tree_neighbours(spread, 4, table), dial::NumericalError);
  REQUIRE_THROWS_WITH(dial::entropy::kd_tree_neighbours(spread, 4, table), Catch::Contains("overflow"));
  REQUIRE_THROWS_AS(dial::entropy::brute_force_neighbours(spread, 4, table, workspace), dial::NumericalError);
  // Finite coordinates of magnitude 1.7e308: the column mean or the differences overflow.
  Matrix huge(8, 1);
  for (Index i = 0; i < 8; ++i) huge(i, 0) = (i % 2 ? 1.7e308 : -1.7e308) * (1.0 - static_cast<double>(i) * 1e-3);
  REQUIRE_THROWS_AS(dial::entropy::kd_tree_neighbours(huge, 4, table), dial::NumericalError);
  REQUIRE_THROWS_AS(dial::entropy::brute_force_neighbours(huge, 4, table, workspace), dial::NumericalError);
  // Just below the overflow the backends still agree with the naive search.
  const Matrix x = random_points(40, 2, 17, true);
  const Matrix big = x * 1e153;
  const NeighbourTable expected = naive_neighbours(big, 4);
  dial::entropy::kd_tree_neighbours(big, 4, table);
  REQUIRE(table.indices == expected.indices);
  (void)dial::entropy::brute_force_neighbours(big, 4, table, workspace);
  REQUIRE(table.indices == expected.indices);
}

TEST_CASE("brute force: extra_candidates near INT_MAX does not overflow", "[entropy]") {
  const Matrix x = random_points(30, 3, 23, true);
  const NeighbourTable expected = naive_neighbours(x, 4);
  NeighbourTable table;
  BruteForceWorkspace workspace;
  dial::entropy::BruteForceConfig config;
  config.extra_candidates = std::numeric_limits<int>::max();  // k + 1 + extra overflowed int before
  (void)dial::entropy::brute_force_neighbours(x, 4, table, workspace, config);
  REQUIRE(table.indices == expected.indices);
  require_same_distances(table, expected);
}

TEST_CASE("importance weights: a trajectory length near INT64_MAX is a DimensionError naming it", "[entropy]") {
  Vector log_ratios = Vector::Zero(1);
  Vector w(1);
  const Index huge = std::numeric_limits<Index>::max();
  const std::vector<Span> first{{1, huge}};
  REQUIRE_THROWS_AS(dial::entropy::importance_weights(log_ratios, first, w), dial::DimensionError);
  REQUIRE_THROWS_WITH(dial::entropy::importance_weights(log_ratios, first, w),
                      Catch::Contains("length 9223372036854775807"));
  // begin matches, but next + length would overflow (it wrapped to a negative row count before).
  const std::vector<Span> second{{0, 1}, {1, huge}};
  REQUIRE_THROWS_WITH(dial::entropy::importance_weights(log_ratios, second, w),
                      Catch::Contains("length 9223372036854775807") && Catch::Contains("beyond the batch of 1 rows"));
  Vector g = Vector::Zero(1), c(1);
  REQUIRE_THROWS_AS(dial::entropy::log_prob_coefficients(log_ratios, g, second, c), dial::DimensionError);
}
