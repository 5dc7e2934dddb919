// Tests of the k-NN entropy estimator: Eq. 9 against analytic entropies, Eq. 10 and the KL estimator against
// an independent brute-force implementation written here, zero radii, input validation, no allocation.
// Reference: paper Eq. 9-10, DESIGN.md section 4.3.
#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include <boost/math/special_functions/digamma.hpp>
#include <catch2/catch.hpp>

#include "dial/concepts.hpp"
#include "dial/core/random.hpp"
#include "dial/entropy/knn_entropy.hpp"
#include "random_weights.hpp"
#include "allocation_counter.hpp"

namespace {

using dial::Index;
using dial::Matrix;
using dial::Vector;
using dial_test::random_weights;
using dial::entropy::KnnBackend;
using dial::entropy::KnnEntropy;
using dial::entropy::KnnEntropyConfig;

static_assert(dial::EntropyEstimator<KnnEntropy>, "KnnEntropy must satisfy dial::EntropyEstimator");

Matrix uniform_points(Index m, Index d, std::uint64_t seed) {
  dial::Generator gen(seed);
  Matrix x(m, d);
  for (Index i = 0; i < m; ++i) {
    for (Index c = 0; c < d; ++c) x(i, c) = gen.uniform();
  }
  return x;
}

/// Rows x = L z with z standard normal: covariance L L^T, entropy 0.5 ln((2 pi e)^d det(L L^T)).
Matrix gaussian_points(Index m, const Matrix& lower, std::uint64_t seed) {
  dial::Generator gen(seed);
  const Index d = lower.rows();
  Matrix x(m, d);
  Vector z(d);
  for (Index i = 0; i < m; ++i) {
    for (Index c = 0; c < d; ++c) z(c) = gen.normal();
    x.row(i) = (lower * z).transpose();
  }
  return x;
}

Matrix example_cholesky(Index d) {
  Matrix lower = Matrix::Zero(d, d);
  for (Index r = 0; r < d; ++r) {
    lower(r, r) = 0.5 + 0.4 * static_cast<double>(r);
    for (Index c = 0; c < r; ++c) lower(r, c) = 0.3 - 0.1 * static_cast<double>(r - c);
  }
  return lower;
}

double gaussian_entropy(const Matrix& lower) {
  const Index d = lower.rows();
  const double log_det = 2.0 * lower.diagonal().array().log().sum();
  return 0.5 * (static_cast<double>(d) * std::log(2.0 * std::numbers::pi * std::numbers::e) + log_det);
}

/// Independent reference: O(M^2) neighbour search and the formulas of Eq. 9-10 written out directly from
/// the paper (the point itself plus its k-1 nearest others make W_i; R_i is the k-th nearest other).
struct Reference {
  std::vector<std::vector<Index>> groups;
  std::vector<double> log_volume;
  int k = 0;

  Reference(const Matrix& x, int k_) : k(k_) {
    const Index m = x.rows();
    const double d = static_cast<double>(x.cols());
    const double log_ball = 0.5 * d * std::log(std::numbers::pi) - std::lgamma(0.5 * d + 1.0);
    for (Index i = 0; i < m; ++i) {
      std::vector<std::pair<double, Index>> others;
      for (Index j = 0; j < m; ++j) {
        if (j != i) others.emplace_back((x.row(i) - x.row(j)).norm(), j);
      }
      std::sort(others.begin(), others.end());
      std::vector<Index> group{i};
      for (int c = 0; c < k - 1; ++c) group.push_back(others[static_cast<std::size_t>(c)].second);
      groups.push_back(group);
      log_volume.push_back(log_ball + d * std::log(others[static_cast<std::size_t>(k - 1)].first));
    }
  }

  [[nodiscard]] double bias() const { return std::log(k) - boost::math::digamma(static_cast<double>(k)); }

  [[nodiscard]] double eq9() const {
    const double m = static_cast<double>(groups.size());
    double s = 0.0;
    for (double lv : log_volume) s += std::log(k / (m * std::exp(lv)));
    return -s / m + bias();
  }

  /// Eq. 10 for any non-negative weights (not necessarily normalised).
  [[nodiscard]] double eq10(const Vector& w) const {
    double s = 0.0;
    for (std::size_t i = 0; i < groups.size(); ++i) {
      double big_w = 0.0;
      for (Index j : groups[i]) big_w += w(j);
      s += big_w / k * std::log(big_w / std::exp(log_volume[i]));
    }
    return -s + bias();
  }

  [[nodiscard]] double kl(const Vector& w) const {
    const double m = static_cast<double>(groups.size());
    double s = 0.0;
    for (const auto& group : groups) {
      double big_w = 0.0;
      for (Index j : group) big_w += w(j);
      s += std::log(k / (m * big_w));
    }
    return std::max(s / m, 0.0);
  }
};

bool message_contains(const dial::Error& e, const std::string& part) {
  return std::string(e.what()).find(part) != std::string::npos;
}

}  // namespace

TEST_CASE("digamma of integers and unit-ball volumes match Boost and closed forms", "[entropy]") {
  for (int k = 1; k <= 12; ++k) {
    REQUIRE(dial::entropy::digamma_of_integer(k) == Approx(boost::math::digamma(static_cast<double>(k))).epsilon(1e-14));
  }
  REQUIRE(dial::entropy::log_unit_ball_volume(1) == Approx(std::log(2.0)).epsilon(1e-14));
  REQUIRE(dial::entropy::log_unit_ball_volume(2) == Approx(std::log(std::numbers::pi)).epsilon(1e-14));
  REQUIRE(dial::entropy::log_unit_ball_volume(3) == Approx(std::log(4.0 * std::numbers::pi / 3.0)).epsilon(1e-14));
  // d = 36: pi^18 / 18!, evaluated in logs (the volume itself is about 1e-6, R^36 would overflow first).
  double log_factorial = 0.0;
  for (int n = 2; n <= 18; ++n) log_factorial += std::log(static_cast<double>(n));
  REQUIRE(dial::entropy::log_unit_ball_volume(36) ==
          Approx(18.0 * std::log(std::numbers::pi) - log_factorial).epsilon(1e-13));
  // The reentrant lgamma_r (glibc) must give std::lgamma's bits, so estimates did not change with it.
  for (Index d = 1; d <= 400; ++d) {
    const double half = 0.5 * static_cast<double>(d);
    REQUIRE(dial::entropy::log_unit_ball_volume(d) == half * std::log(std::numbers::pi) - std::lgamma(half + 1.0));
  }
}

TEST_CASE("Eq. 9 is within 0.05 nats of the entropy of uniform distributions on [0,1] and [0,1]^2", "[entropy]") {
  for (Index d : {1, 2}) {
    KnnEntropy estimator;
    estimator.prepare(uniform_points(20000, d, 11 + static_cast<std::uint64_t>(d)));
    INFO("d = " << d << ", H = " << estimator.entropy());
    REQUIRE(std::abs(estimator.entropy()) < 0.05);
    REQUIRE(estimator.zero_radius_count() == 0);
  }
}

TEST_CASE("Eq. 9 on the uniform 4-cube: the boundary bias shrinks as M grows", "[entropy]") {
  // A k-NN ball near a face of the cube reaches outside the support, so Eq. 9 overestimates the entropy by
  // O((k/M)^{1/d}): about +0.14 nats at M = 20,000 in d = 4 (measured over 6 seeds: 0.140 +- 0.005), beyond
  // the 0.05 of the lower dimensions. The estimate must approach 0 from above as M grows (theory: the bias
  // falls by 4^{-1/4} = 0.71 per quadrupling of M; measured 0.55 and 0.69 for 2,000 -> 20,000 -> 80,000).
  std::vector<double> bias;
  for (Index m : {2000, 20000, 80000}) {
    KnnEntropy estimator;
    estimator.prepare(uniform_points(m, 4, 404));
    bias.push_back(estimator.entropy());
  }
  INFO("bias at M = 2000, 20000, 80000: " << bias[0] << ", " << bias[1] << ", " << bias[2]);
  REQUIRE(bias[0] > bias[1]);
  REQUIRE(bias[1] > bias[2]);
  REQUIRE(bias[2] > 0.0);
  REQUIRE(bias[1] < 0.2);
  REQUIRE(bias[2] < 0.13);
}

TEST_CASE("Eq. 9 is within 0.05 nats of the entropy of correlated Gaussians (d = 1, 2, 4)", "[entropy]") {
  for (Index d : {1, 2, 4}) {
    const Matrix lower = example_cholesky(d);
    KnnEntropy estimator;
    estimator.prepare(gaussian_points(20000, lower, 21 + static_cast<std::uint64_t>(d)));
    INFO("d = " << d << ", H = " << estimator.entropy() << ", analytic " << gaussian_entropy(lower));
    REQUIRE(estimator.entropy() == Approx(gaussian_entropy(lower)).margin(0.05));
  }
}

TEST_CASE("the Gaussian bias in d = 4 shrinks from M = 2,000 to M = 20,000", "[entropy]") {
  const Matrix lower = example_cholesky(4);
  const double truth = gaussian_entropy(lower);
  double small_bias = 0.0;
  constexpr int kSeeds = 4;
  for (int s = 0; s < kSeeds; ++s) {
    KnnEntropy estimator;
    estimator.prepare(gaussian_points(2000, lower, 500 + static_cast<std::uint64_t>(s)));
    small_bias += (estimator.entropy() - truth) / kSeeds;
  }
  KnnEntropy estimator;
  estimator.prepare(gaussian_points(20000, lower, 600));
  const double large_bias = estimator.entropy() - truth;
  INFO("mean bias at M = 2000: " << small_bias << ", bias at M = 20000: " << large_bias);
  REQUIRE(std::abs(large_bias) < std::abs(small_bias));
}

TEST_CASE("Eq. 9 and Eq. 10 agree with an independent brute-force implementation", "[entropy]") {
  const Matrix x = gaussian_points(300, example_cholesky(3), 77);
  const Reference reference(x, 4);
  for (KnnBackend backend : {KnnBackend::kd_tree, KnnBackend::brute_force}) {
    KnnEntropyConfig config;
    config.backend = backend;
    KnnEntropy estimator(config);
    estimator.prepare(x);
    REQUIRE(estimator.backend_used() == backend);
    REQUIRE(estimator.size() == 300);
    REQUIRE(estimator.entropy() == Approx(reference.eq9()).epsilon(1e-12));
    for (std::uint64_t seed : {1u, 2u, 3u}) {
      const Vector w = random_weights(300, seed);
      REQUIRE(estimator.entropy(w) == Approx(reference.eq10(w)).epsilon(1e-12));
      REQUIRE(estimator.kl(w) == Approx(reference.kl(w)).epsilon(1e-12));
    }
  }
}

TEST_CASE("Eq. 10 with uniform weights equals Eq. 9, and KL is zero exactly there", "[entropy]") {
  for (Index d : {2, 36}) {
    KnnEntropy estimator;
    estimator.prepare(uniform_points(2000, d, 5));
    const Vector uniform = Vector::Constant(2000, 1.0 / 2000.0);
    INFO("d = " << d);
    // Terms of size ~10 cancel to a small H: compare absolutely, at round-off level.
    REQUIRE(estimator.entropy(uniform) == Approx(estimator.entropy()).margin(1e-12));
    REQUIRE(estimator.kl(uniform) == Approx(0.0).margin(1e-13));
  }
}

TEST_CASE("KL is positive for non-uniform weights and infinite when a neighbourhood has no weight", "[entropy]") {
  KnnEntropy estimator;
  estimator.prepare(uniform_points(1000, 2, 6));
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    const Vector w = random_weights(1000, seed, 0.3);
    REQUIRE(estimator.kl(w) > 0.0);
  }
  // Larger departures from uniform give larger divergences.
  REQUIRE(estimator.kl(random_weights(1000, 9, 1.0)) > estimator.kl(random_weights(1000, 9, 0.1)));
  Vector sparse = Vector::Zero(1000);
  sparse(0) = 1.0;
  REQUIRE(std::isinf(estimator.kl(sparse)));
  REQUIRE(std::isfinite(estimator.entropy(sparse)));
}

TEST_CASE("repeated states give finite estimates and a zero-radius count, never NaN", "[entropy]") {
  // Every state appears 6 times, so the 4th nearest other point of each is a copy at distance 0.
  const Matrix base = uniform_points(50, 3, 8);
  Matrix repeated(300, 3);
  for (Index i = 0; i < 300; ++i) repeated.row(i) = base.row(i % 50);
  const Vector w = random_weights(300, 4);
  Vector gradient(300);
  for (KnnBackend backend : {KnnBackend::kd_tree, KnnBackend::brute_force}) {
    KnnEntropyConfig config;
    config.backend = backend;
    KnnEntropy estimator(config);
    estimator.prepare(repeated);
    REQUIRE(estimator.zero_radius_count() == 300);
    REQUIRE(std::isfinite(estimator.entropy()));
    REQUIRE(std::isfinite(estimator.entropy(w)));
    REQUIRE(std::isfinite(estimator.kl(w)));
    estimator.gradient(w, gradient);
    REQUIRE(gradient.allFinite());
    for (Index i = 0; i < 300; ++i) REQUIRE(estimator.neighbours().indices(i, 0) == i);
  }
  // All points equal: no extent to scale the floor by; still finite.
  KnnEntropy estimator;
  estimator.prepare(Matrix::Constant(40, 36, 0.25));
  REQUIRE(estimator.zero_radius_count() == 40);
  REQUIRE(std::isfinite(estimator.entropy()));
  REQUIRE(std::isfinite(estimator.entropy(Vector::Constant(40, 1.0 / 40.0))));
  // Distinct points report no floored radius.
  estimator.prepare(uniform_points(100, 2, 9));
  REQUIRE(estimator.zero_radius_count() == 0);
}

TEST_CASE("KL is clamped at 0 where the estimate is negative, and exact elsewhere", "[entropy]") {
  // A centre and 5 points on the unit circle, k = 2: each particle's group is itself and its nearest other point
  // (the centre for the outer points, at distance 1 < 2 sin 36 deg; an outer point for the centre). With weight wc
  // on the centre and wo = (1 - wc) / 5 on the others every W_i = wc + wo, so the estimate
  // ln(k / M) - mean ln W_i is ln(1/3) - ln(wc + wo): positive for wc = 0.01, negative for 0.5 and 0.9.
  Matrix x(6, 2);
  x.row(0) << 0.0, 0.0;
  for (int i = 0; i < 5; ++i) {
    const double angle = 2 * std::numbers::pi * i / 5;
    x.row(i + 1) << std::cos(angle), std::sin(angle);
  }
  for (KnnBackend backend : {KnnBackend::kd_tree, KnnBackend::brute_force}) {
    KnnEntropyConfig config;
    config.k = 2;
    config.backend = backend;
    KnnEntropy estimator(config);
    estimator.prepare(x);
    for (const double wc : {0.01, 0.5, 0.9}) {
      CAPTURE(wc);
      Vector w = Vector::Constant(6, (1.0 - wc) / 5.0);
      w(0) = wc;
      const double raw = std::log(1.0 / 3.0) - std::log(wc + (1.0 - wc) / 5.0);
      REQUIRE((wc == 0.01 ? raw > 0.4 : raw < -0.5));
      CHECK(estimator.kl(w) == Approx(std::max(raw, 0.0)).margin(1e-14));
    }
  }
}

TEST_CASE("the automatic radius floor is 1e-10 of the coordinate extent, and floored radii enter Eq. 9 at it",
          "[entropy]") {
  // 6 distinct points, each twice: with k = 1 every radius is 0 and floored. The extent is 5 (x from 0 to 5).
  Matrix x(12, 2);
  for (int i = 0; i < 6; ++i) {
    x.row(2 * i) << i, 0.5 * i;
    x.row(2 * i + 1) = x.row(2 * i);
  }
  KnnEntropyConfig automatic;
  automatic.k = 1;
  KnnEntropy estimator(automatic);
  estimator.prepare(x);
  CHECK(estimator.radius_floor() == 1e-10 * 5.0);
  CHECK(estimator.zero_radius_count() == 12);
  // Every ln R_i is ln(floor), so the estimate moves by d ln(floor ratio) against an explicit floor of 1e-6.
  KnnEntropyConfig explicit_floor = automatic;
  explicit_floor.radius_floor = 1e-6;
  KnnEntropy reference(explicit_floor);
  reference.prepare(x);
  CHECK(reference.radius_floor() == 1e-6);
  CHECK(estimator.entropy() - reference.entropy() == Approx(2.0 * std::log(5e-10 / 1e-6)).epsilon(1e-12));
}

TEST_CASE("bad input raises dial::Error naming the value", "[entropy]") {
  KnnEntropyConfig zero_k;
  zero_k.k = 0;
  try {
    KnnEntropy bad(zero_k);
    FAIL("k = 0 accepted");
  } catch (const dial::InvalidArgument& e) {
    REQUIRE(message_contains(e, "got 0"));
  }

  KnnEntropy estimator;
  REQUIRE_THROWS_AS(estimator.entropy(), dial::InvalidArgument);  // before prepare
  // M <= k.
  try {
    estimator.prepare(uniform_points(4, 2, 1));
    FAIL("M = k accepted");
  } catch (const dial::InvalidArgument& e) {
    REQUIRE(message_contains(e, "M = 4"));
  }
  Matrix with_nan = uniform_points(20, 2, 1);
  with_nan(7, 1) = std::numeric_limits<double>::quiet_NaN();
  try {
    estimator.prepare(with_nan);
    FAIL("NaN point accepted");
  } catch (const dial::InvalidArgument& e) {
    REQUIRE(message_contains(e, "nan"));
    REQUIRE(message_contains(e, "(7, 1)"));
  }

  estimator.prepare(uniform_points(20, 2, 1));
  Vector w = Vector::Constant(20, 1.0 / 20.0);
  Vector out(20);
  w(3) = -0.05;
  w(4) += 0.05;
  try {
    (void)estimator.entropy(w);
    FAIL("negative weight accepted");
  } catch (const dial::InvalidArgument& e) {
    REQUIRE(message_contains(e, "-0.05"));
    REQUIRE(message_contains(e, "index 3"));
  }
  w = Vector::Constant(20, 0.06);
  try {
    (void)estimator.kl(w);
    FAIL("weights summing to 1.2 accepted");
  } catch (const dial::InvalidArgument& e) {
    REQUIRE(message_contains(e, "1.2"));
  }
  w = Vector::Constant(20, 1.0 / 20.0);
  w(0) = std::numeric_limits<double>::quiet_NaN();
  REQUIRE_THROWS_AS(estimator.gradient(w, out), dial::InvalidArgument);
  REQUIRE_THROWS_AS(estimator.entropy(Vector::Constant(19, 1.0 / 19.0)), dial::DimensionError);
  Vector short_out(19);
  REQUIRE_THROWS_AS(estimator.gradient(Vector::Constant(20, 1.0 / 20.0), short_out), dial::DimensionError);
}

TEST_CASE("the same points give bit-identical estimates", "[entropy]") {
  const Matrix x = uniform_points(3000, 36, 31);
  const Vector w = random_weights(3000, 32);
  KnnEntropy first;
  KnnEntropy second;
  first.prepare(x);
  second.prepare(x);
  REQUIRE(first.entropy() == second.entropy());
  REQUIRE(first.entropy(w) == second.entropy(w));
  REQUIRE(first.kl(w) == second.kl(w));
  REQUIRE(first.neighbours().indices == second.neighbours().indices);
  first.prepare(x);  // a second prepare on warm buffers changes nothing
  REQUIRE(first.entropy(w) == second.entropy(w));
  // Warm buffers left by another batch of the same size (re-preparing the same x would hide stale state):
  // brute force (d = 36) and KD-tree (d = 2).
  KnnEntropy warm;
  warm.prepare(uniform_points(3000, 36, 99));
  warm.prepare(x);
  REQUIRE(warm.neighbours().indices == second.neighbours().indices);
  REQUIRE(warm.neighbours().squared_distances == second.neighbours().squared_distances);
  REQUIRE(warm.exact_fallback_rows() == second.exact_fallback_rows());
  REQUIRE(warm.entropy(w) == second.entropy(w));
  const Matrix y = uniform_points(3000, 2, 33);
  KnnEntropy fresh_tree, warm_tree;
  fresh_tree.prepare(y);
  warm_tree.prepare(uniform_points(3000, 2, 98));
  warm_tree.prepare(y);
  REQUIRE(warm_tree.backend_used() == KnnBackend::kd_tree);
  REQUIRE(warm_tree.neighbours().indices == fresh_tree.neighbours().indices);
  REQUIRE(warm_tree.neighbours().squared_distances == fresh_tree.neighbours().squared_distances);
  REQUIRE(warm_tree.entropy(w) == fresh_tree.entropy(w));
}

TEST_CASE("the automatic backend follows the dimension and the override wins", "[entropy]") {
  KnnEntropy automatic;
  automatic.prepare(uniform_points(200, 2, 1));
  REQUIRE(automatic.backend_used() == KnnBackend::kd_tree);
  automatic.prepare(uniform_points(200, 36, 1));
  REQUIRE(automatic.backend_used() == KnnBackend::brute_force);
  REQUIRE(automatic.dimension() == 36);
  KnnEntropyConfig config;
  config.backend = KnnBackend::kd_tree;
  KnnEntropy forced(config);
  forced.prepare(uniform_points(200, 36, 1));
  REQUIRE(forced.backend_used() == KnnBackend::kd_tree);
  REQUIRE(forced.entropy() == Approx(automatic.entropy()).epsilon(1e-12));
  config.backend = KnnBackend::automatic;
  config.brute_force_min_dimension = 2;
  KnnEntropy low_threshold(config);
  low_threshold.prepare(uniform_points(200, 2, 1));
  REQUIRE(low_threshold.backend_used() == KnnBackend::brute_force);
}

TEST_CASE("re-evaluating entropy, KL and gradient with new weights does not allocate", "[entropy]") {
  KnnEntropy estimator;
  estimator.prepare(uniform_points(2000, 2, 41));
  const Vector w = random_weights(2000, 42);
  Vector gradient(2000);
  const dial::VectorCRef w_view(w);
  dial::VectorRef gradient_view(gradient);
  Eigen::internal::set_is_malloc_allowed(false);
  double sink = 0.0;
  const long allocations = dial_test::allocations_during([&] {
    for (int repeat = 0; repeat < 3; ++repeat) {
      sink += estimator.entropy(w_view) + estimator.kl(w_view) + estimator.entropy();
      estimator.gradient(w_view, gradient_view);
      sink += estimator.entropy_and_gradient(w_view, gradient_view);
    }
  });
  Eigen::internal::set_is_malloc_allowed(true);
  REQUIRE(std::isfinite(sink));
  REQUIRE(allocations == 0);
  // Control: the counter does see an allocation.
  std::vector<double>* control = nullptr;
  REQUIRE(dial_test::allocations_during([&] { control = new std::vector<double>(8); }) >= 1);
  delete control;
}

TEST_CASE("the brute-force neighbour search of a batch of the last one's size does not allocate", "[entropy]") {
  // Once per safe-IL / safe-TL epoch: BruteForceWorkspace keeps every buffer, the column means included.
  for (const Index d : {2, 12, 36}) {
    INFO("d = " << d);
    const auto seed = static_cast<std::uint64_t>(d);
    const Matrix first = uniform_points(700, d, 50 + seed), second = uniform_points(700, d, 60 + seed);
    dial::entropy::KnnEntropyConfig config;
    config.backend = KnnBackend::brute_force;
    KnnEntropy estimator(config);
    estimator.prepare(first);
    dial::entropy::NeighbourTable table;
    dial::entropy::BruteForceWorkspace workspace;
    (void)dial::entropy::brute_force_neighbours(first, 4, table, workspace);
    Eigen::internal::set_is_malloc_allowed(false);
    const long allocations = dial_test::allocations_during([&] {
      estimator.prepare(second);
      (void)dial::entropy::brute_force_neighbours(second, 4, table, workspace);
    });
    Eigen::internal::set_is_malloc_allowed(true);
    CHECK(allocations == 0);
    CHECK(estimator.backend_used() == KnnBackend::brute_force);
    CHECK(std::isfinite(estimator.entropy()));
  }
}

TEST_CASE("points of huge or tiny magnitude raise NumericalError instead of an infinite or floored entropy",
          "[entropy]") {
  for (const KnnBackend backend : {KnnBackend::kd_tree, KnnBackend::brute_force}) {
    KnnEntropyConfig config;
    config.backend = backend;
    KnnEntropy estimator(config);
    INFO("backend " << dial::entropy::to_string(backend));
    // Two clusters at -1e308 and +1e308 in the first coordinate: the neighbour distances (second coordinate)
    // are finite, the coordinate extent (2e308) is not (the entropy was +inf before).
    Matrix clusters = uniform_points(20, 2, 9);
    for (Index i = 0; i < 20; ++i) clusters(i, 0) = i < 10 ? -1e308 : 1e308;
    try {
      estimator.prepare(clusters);
      FAIL("an overflowing extent accepted, entropy " << estimator.entropy());
    } catch (const dial::NumericalError& e) {
      REQUIRE(message_contains(e, "overflow"));
    }
    // Coordinates of magnitude 1.7e308: the squared distances overflow.
    Matrix huge(8, 1);
    for (Index i = 0; i < 8; ++i) huge(i, 0) = (i % 2 ? 1.7e308 : -1.7e308) * (1.0 - static_cast<double>(i) * 1e-3);
    REQUIRE_THROWS_AS(estimator.prepare(huge), dial::NumericalError);
    // Distinct points 1e-165 apart: the squared distances underflow to 0 and every radius would be floored.
    const Matrix tiny = uniform_points(50, 2, 5) * 1e-165;
    try {
      estimator.prepare(tiny);
      FAIL("underflowed distances accepted, zero radii " << estimator.zero_radius_count());
    } catch (const dial::NumericalError& e) {
      REQUIRE(message_contains(e, "underflows"));
    }
    // With an explicit floor above the underflow the floored radii are the documented result.
    KnnEntropyConfig floored = config;
    floored.radius_floor = 1e-100;
    KnnEntropy with_floor(floored);
    with_floor.prepare(tiny);
    REQUIRE(with_floor.zero_radius_count() == 50);
    // 1e-150 apart is still fine (squared distances near 1e-300, normal doubles): the scaled entropy.
    const Matrix unit = uniform_points(50, 2, 5);
    estimator.prepare(unit);
    const double reference = estimator.entropy();
    estimator.prepare(unit * 1e-150);
    REQUIRE(estimator.entropy() == Approx(reference + 2.0 * std::log(1e-150)).epsilon(1e-12));
  }
}

TEST_CASE("the configuration is validated at construction, whichever backend runs", "[entropy]") {
  KnnEntropyConfig bad_block;
  bad_block.backend = KnnBackend::kd_tree;
  bad_block.brute_force.row_block = 0;
  REQUIRE_THROWS_WITH(KnnEntropy(bad_block), Catch::Contains("block sizes must be positive, got 0"));
  KnnEntropyConfig bad_extra;
  bad_extra.brute_force.extra_candidates = -1;
  REQUIRE_THROWS_AS(KnnEntropy(bad_extra), dial::InvalidArgument);
  KnnEntropyConfig bad_backend;
  bad_backend.backend = static_cast<KnnBackend>(7);
  REQUIRE_THROWS_WITH(KnnEntropy(bad_backend), Catch::Contains("backend") && Catch::Contains("7"));
}

TEST_CASE("the automatic backend keeps the KD-tree up to k = 63 and takes the brute force from k = 64", "[entropy]") {
  // KnnEntropyConfig: lower dimensions use the KD-tree unless k > kKdTreeMaxK = 63.
  const Matrix x = uniform_points(200, 2, 21);
  for (const int k : {62, 63, 64}) {
    INFO("k = " << k);
    KnnEntropyConfig config;
    config.k = k;
    KnnEntropy estimator(config);
    CHECK(estimator.choose_backend(2) == (k <= 63 ? KnnBackend::kd_tree : KnnBackend::brute_force));
    estimator.prepare(x);
    CHECK(estimator.backend_used() == (k <= 63 ? KnnBackend::kd_tree : KnnBackend::brute_force));
  }
}

TEST_CASE("exact_fallback_rows belongs to the last prepare: 0 for a KD-tree search after a brute-force one",
          "[entropy]") {
  // Integer lattice with k = 2: six neighbours at distance 1 fill the k + 1 + 3 candidates, so the brute force
  // cannot certify its rows and re-searches them exactly (fallback rows > 0). A 2-D batch then takes the
  // KD-tree (brute_force_min_dimension = 3), which has no fallback: the count must not carry over.
  Matrix lattice(216, 3);
  for (Index i = 0; i < 216; ++i) {
    lattice.row(i) << static_cast<double>(i % 6), static_cast<double>((i / 6) % 6), static_cast<double>(i / 36);
  }
  KnnEntropyConfig config;
  config.k = 2;
  config.brute_force_min_dimension = 3;
  KnnEntropy estimator(config);
  estimator.prepare(lattice);
  REQUIRE(estimator.backend_used() == KnnBackend::brute_force);
  REQUIRE(estimator.exact_fallback_rows() > 0);
  estimator.prepare(uniform_points(100, 2, 22));
  REQUIRE(estimator.backend_used() == KnnBackend::kd_tree);
  CHECK(estimator.exact_fallback_rows() == 0);
}

TEST_CASE("the gradient skips neighbourhoods without weight: finite, and by hand for a single weighted point",
          "[entropy]") {
  // w = e_0: W_i = 1 when 0 is in N_i, else 0 (those groups contribute w_j * dH/dw_j -> 0). Then
  // dH/dlog w_0 = sum over i with 0 in N_i of -(ln(1 / V_i) + 1) / k = sum (ln V_i - 1) / k, and 0 elsewhere.
  const Matrix x = uniform_points(60, 2, 23);
  const Reference reference(x, 4);
  KnnEntropy estimator;
  estimator.prepare(x);
  Vector w = Vector::Zero(60);
  w(0) = 1.0;
  // Eq. 10 with 0 ln 0 = 0: H = sum over the same i of ln(V_i) / k, plus ln k - psi(k).
  double expected = 0.0, expected_h = reference.bias();
  for (std::size_t i = 0; i < reference.groups.size(); ++i) {
    const auto& group = reference.groups[i];
    if (std::find(group.begin(), group.end(), Index{0}) == group.end()) continue;
    expected += (reference.log_volume[i] - 1.0) / 4;
    expected_h += reference.log_volume[i] / 4;
  }
  Vector gradient(60);
  const double h = estimator.entropy_and_gradient(w, gradient);
  REQUIRE(gradient.allFinite());
  CHECK(gradient(0) == Approx(expected).epsilon(1e-12));
  CHECK(gradient.tail(59).cwiseAbs().maxCoeff() == 0.0);
  CHECK(h == Approx(expected_h).epsilon(1e-12));
}
