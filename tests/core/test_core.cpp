// Tests of dial/core: errors, random streams, rollout buffer and trajectories, atomic file replacement, the
// tiling check of trajectory views.
#include <catch2/catch.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "dial/core/atomic_file.hpp"
#include "dial/core/error.hpp"
#include "dial/core/parallel.hpp"
#include "dial/core/random.hpp"
#include "dial/core/tiling.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"
#include "temp_path.hpp"

using dial::Generator;
using dial::Index;

TEST_CASE("validation helpers throw dial::Error naming the value", "[core]") {
  CHECK_THROWS_AS(dial::require_in_left_open("lambda", 1.5, 0.0, 1.0), dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::require_in_left_open("lambda", 1.5, 0.0, 1.0), Catch::Contains("lambda") && Catch::Contains("1.5"));
  CHECK_THROWS_WITH(dial::require_in_left_open("lambda", 0.0, 0.0, 1.0), Catch::Contains("(0, 1]"));
  CHECK_NOTHROW(dial::require_in_left_open("lambda", 1.0, 0.0, 1.0));
  CHECK_THROWS_AS(dial::require_positive("budget", -2.0), dial::Error);
  CHECK_THROWS_AS(dial::require_positive("budget", std::nan("")), dial::Error);
  CHECK_THROWS_WITH(dial::require_non_negative("budget", -0.25), Catch::Contains("-0.25"));
  CHECK_THROWS_AS(dial::require_dimension("action", 3, 2), dial::DimensionError);
  CHECK_THROWS_WITH(dial::require_dimension("action", 3, 2), Catch::Contains("action has dimension 3, expected 2"));
  Eigen::Vector3d v(1.0, std::nan(""), 2.0);
  CHECK_THROWS_WITH(dial::require_all_finite("obs", v), Catch::Contains("obs") && Catch::Contains("index 1"));
  CHECK_THROWS_AS(dial::require_all_finite("obs", v), dial::InvalidArgument);
  // The error type is a template parameter; a suffix (a hint on the cause) ends the message.
  CHECK_THROWS_AS(dial::require_all_finite<dial::NumericalError>("obs", v), dial::NumericalError);
  CHECK_THROWS_WITH(dial::require_all_finite<dial::NumericalError>("obs", v, " (hint)"),
                    Catch::Equals("obs must be finite, got nan at index 1 (hint)"));
  Eigen::Matrix2d m;
  m << 1.0, 2.0, INFINITY, 3.0;
  CHECK_THROWS_WITH(dial::require_all_finite<dial::IoError>("m", m),
                    Catch::Equals("m must be finite, got inf at (1, 0)"));
  CHECK_NOTHROW(dial::require_all_finite<dial::NumericalError>("m", Eigen::Matrix2d::Ones(), " (hint)"));
  CHECK_THROWS_AS(dial::require_finite("x", INFINITY), dial::InvalidArgument);
  // The first non-finite entry in storage (column-major) order: (1, 0) comes before (0, 1).
  m << 1.0, NAN, INFINITY, 3.0;
  CHECK_THROWS_WITH(dial::require_all_finite("m", m), Catch::Equals("m must be finite, got inf at (1, 0)"));
  // The bounds of each check: NaN is outside every interval, +inf is not a positive finite value, 0 is
  // non-negative, and the checks of an integer argument take integers.
  CHECK_THROWS_WITH(dial::require_in_closed("p", std::nan(""), 0.0, 1.0),
                    Catch::Equals("p must lie in [0, 1], got nan"));
  CHECK_NOTHROW(dial::require_in_closed("p", 0.0, 0.0, 1.0));
  CHECK_NOTHROW(dial::require_in_closed("p", 1.0, 0.0, 1.0));
  CHECK_THROWS_WITH(dial::require_positive("b", INFINITY), Catch::Equals("b must be positive and finite, got inf"));
  CHECK_THROWS_WITH(dial::require_non_negative("b", INFINITY), Catch::Contains("got inf"));
  CHECK_NOTHROW(dial::require_non_negative("b", 0.0));
  CHECK_NOTHROW(dial::require_non_negative("n", 0));
  CHECK_THROWS_WITH(dial::require_positive("n", 0), Catch::Equals("n must be positive and finite, got 0"));
  // Messages print a double so that it reads back to the same value (max_digits10), and bools as words.
  CHECK_THROWS_WITH(dial::require_non_negative("x", -(0.1 + 0.2)), Catch::Contains("got -0.30000000000000004"));
  CHECK(dial::message("flag=", true, ", other=", false) == "flag=true, other=false");
  CHECK(dial::message("x=", 0.1) == "x=0.10000000000000001");
  // The hierarchy: everything is a dial::Error.
  CHECK_THROWS_AS(dial::require<dial::IoError>(false, "bad file"), dial::Error);
}

TEST_CASE("Generator: same seed, same stream, different seeds differ", "[core]") {
  Generator a(42), b(42), c(43);
  bool any_diff = false;
  for (int i = 0; i < 100; ++i) {
    const auto x = a(), y = b(), z = c();
    CHECK(x == y);
    any_diff = any_diff || (x != z);
  }
  CHECK(any_diff);
  a.reseed(7);
  Generator d(7);
  CHECK(a() == d());
  CHECK(d.seed() == 7);
  // The first output of seed 42, from an independent transcription of the reference xoshiro256++ and SplitMix64
  // (Blackman & Vigna's C code, in Python, 2026-12-16): the engine is the published one, not a look-alike.
  CHECK(Generator(42)() == 0xd0764d4f4476689fULL);
  // reseed also forgets the spare normal of Marsaglia's pair: the next normal is the new seed's first.
  Generator e(1);
  (void)e.normal();  // leaves the pair's second variate cached
  e.reseed(5);
  Generator f(5);
  CHECK(e.normal() == f.normal());
  CHECK(e.normal() == f.normal());
}

TEST_CASE("Generator: spawn gives a new child each call and advances the parent", "[core]") {
  Generator parent(11), twin(11);
  Generator a = parent.spawn(), b = parent.spawn();
  CHECK(a() != b());
  // The child of the k-th spawn is seeded by the parent's k-th output, so the parent's stream moves on.
  (void)twin();
  (void)twin();
  CHECK(parent() == twin());
  Generator again(11);
  CHECK(again.spawn()() == Generator(Generator(11)())());
}

TEST_CASE("Generator: uniform and normal draws have the right moments", "[core]") {
  Generator g(123);
  const int n = 200000;
  double su = 0, su2 = 0, sn = 0, sn2 = 0, sn4 = 0;
  double umin = 1, umax = 0;
  for (int i = 0; i < n; ++i) {
    const double u = g.uniform();
    su += u;
    su2 += u * u;
    umin = std::min(umin, u);
    umax = std::max(umax, u);
    const double z = g.normal();
    sn += z;
    sn2 += z * z;
    sn4 += z * z * z * z;
  }
  CHECK(umin >= 0.0);
  CHECK(umax < 1.0);
  // Standard errors: mean of U ~ 0.29/sqrt(n) = 6.5e-4; of N ~ 2.2e-3.
  CHECK(su / n == Approx(0.5).margin(4 * 6.5e-4));
  CHECK(su2 / n - (su / n) * (su / n) == Approx(1.0 / 12.0).margin(1e-3));
  CHECK(sn / n == Approx(0.0).margin(4 * 2.3e-3));
  CHECK(sn2 / n == Approx(1.0).margin(4 * 3.2e-3));
  CHECK(sn4 / n == Approx(3.0).margin(4 * 2.3e-2));
}

TEST_CASE("Generator: uniform(low, high) and normal(mean, stddev) refuse bad ranges before drawing", "[core]") {
  const double inf = std::numeric_limits<double>::infinity(), nan = std::numeric_limits<double>::quiet_NaN();
  // Valid draws are the stream they were (hex values from the unchecked version of 2026-12-14, Generator(99)).
  Generator g(99);
  CHECK(g.uniform(-1.0, 3.0) == -0x1.3897f7d568a08p-2);
  CHECK(g.normal(2.0, 0.5) == 0x1.5b656dcce0901p+1);
  CHECK(g.normal(2.0, 0.5) == 0x1.f922a65146055p+0);
  // Every refusal leaves the stream where it was: the next draw is the one the unchecked stream gave.
  for (const auto& [low, high] : std::vector<std::pair<double, double>>{
           {nan, 1.0}, {0.0, nan}, {-inf, 0.0}, {0.0, inf}, {-inf, inf}, {1.0, 0.5}, {-1e308, 1e308}}) {
    INFO("low=" << low << " high=" << high);
    CHECK_THROWS_AS(g.uniform(low, high), dial::InvalidArgument);
  }
  CHECK_THROWS_WITH(g.uniform(1.0, 0.5), Catch::Contains("Generator::uniform") && Catch::Contains("low=1") &&
                                             Catch::Contains("high=0.5"));
  CHECK_THROWS_WITH(g.uniform(-1e308, 1e308), Catch::Contains("high - low finite"));
  for (const auto& [mean, stddev] : std::vector<std::pair<double, double>>{
           {nan, 1.0}, {inf, 1.0}, {-inf, 1.0}, {0.0, nan}, {0.0, inf}, {0.0, -1.0}}) {
    INFO("mean=" << mean << " stddev=" << stddev);
    CHECK_THROWS_AS(g.normal(mean, stddev), dial::InvalidArgument);
  }
  CHECK_THROWS_WITH(g.normal(0.0, -0.25), Catch::Contains("Generator::normal") && Catch::Contains("stddev=-0.25"));
  CHECK(g.uniform(-0.05, 0.05) == -0x1.7651654e6af28p-5);
  // Degenerate but valid: an empty-width range gives its bound, a zero deviation the mean.
  CHECK(g.uniform(0.25, 0.25) == 0.25);
  CHECK(g.normal(-3.0, 0.0) == -3.0);
  CHECK(g.uniform(-1e307, 1e307) < 1e307);
}

TEST_CASE("Generator: uniform_index is unbiased and in range", "[core]") {
  Generator g(5);
  std::vector<int> counts(7, 0);
  const int n = 70000;
  for (int i = 0; i < n; ++i) {
    const auto k = g.uniform_index(7);
    REQUIRE(k < 7);
    ++counts[k];
  }
  for (int c : counts) CHECK(c == Approx(10000).margin(4 * std::sqrt(10000 * 6.0 / 7.0)));
  CHECK_THROWS_AS(g.uniform_index(0), dial::InvalidArgument);
  // A bound near 2^64 is where a plain multiply-shift is biased: for n = (2^65 + 1) / 3 the even results would
  // have two 64-bit preimages each and the odd ones one, so P(even) = 2/3 without the rejection step, 1/2 with it
  // (up to 2^-64). 20000 draws: standard error 0.0035, the margin is 6 of them.
  const std::uint64_t big = 0xAAAAAAAAAAAAAAABULL;
  int even = 0;
  const int draws = 20000;
  for (int i = 0; i < draws; ++i) {
    const auto k = g.uniform_index(big);
    REQUIRE(k < big);
    even += k % 2 == 0 ? 1 : 0;
  }
  CHECK(static_cast<double>(even) / draws == Approx(0.5).margin(0.021));
}

TEST_CASE("Generator: split streams are reproducible and distinct", "[core]") {
  const Generator root(2024);
  Generator s0 = root.split(0), s0b = root.split(0), s1 = root.split(1);
  std::set<std::uint64_t> firsts;
  for (std::uint64_t i = 0; i < 64; ++i) firsts.insert(root.split(i)());
  CHECK(firsts.size() == 64);
  for (int i = 0; i < 10; ++i) CHECK(s0() == s0b());
  CHECK(s0() != s1());
  // Splitting depends on the seed, not on how far the parent has advanced.
  Generator advanced(2024);
  for (int i = 0; i < 5; ++i) (void)advanced();
  CHECK(advanced.split(3)() == root.split(3)());
  // The derivation of random.hpp (base = SplitMix64 of the seed xor a constant; stream i seeded by SplitMix64 of
  // base + golden gamma * (i + 1)): golden first outputs from the Python transcription named above.
  CHECK(root.split(0)() == 0x3c39e53be0cffef7ULL);
  CHECK(root.split(1)() == 0x28791491695e61c6ULL);
  // Neighbouring seeds give unrelated streams: no stream of seed 100 starts like one of seed 101.
  for (std::uint64_t i = 0; i < 8; ++i) {
    for (std::uint64_t j = 0; j < 8; ++j) {
      INFO("Generator(100).split(" << i << ") against Generator(101).split(" << j << ")");
      CHECK(Generator(100).split(i)() != Generator(101).split(j)());
    }
  }
  // Child streams are uncorrelated with the parent: sample correlation of uniforms near 0.
  Generator p(9), c = Generator(9).split(0);
  double sxy = 0, sx = 0, sy = 0, sxx = 0, syy = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const double x = p.uniform(), y = c.uniform();
    sx += x; sy += y; sxy += x * y; sxx += x * x; syy += y * y;
  }
  const double cov = sxy / n - sx / n * sy / n;
  const double corr = cov / std::sqrt((sxx / n - sx / n * sx / n) * (syy / n - sy / n * sy / n));
  CHECK(std::abs(corr) < 4.0 / std::sqrt(n));
}

namespace {
dial::Step<Eigen::Vector2d> make_step(double x, double reward, bool terminated, bool truncated) {
  dial::Step<Eigen::Vector2d> s;
  s.observation = Eigen::Vector2d(x, -x);
  s.reward = reward;
  s.cost = dial::CostVector::Constant(1, x > 1.5 ? 1.0 : 0.0);
  s.terminated = terminated;
  s.truncated = truncated;
  return s;
}

/// A valid one-step trajectory in one observation and one action dimension, all zero but its two flags.
dial::Trajectory one_step_trajectory(std::uint8_t terminated, std::uint8_t truncated) {
  dial::Trajectory t;
  t.observations = dial::Matrix::Zero(2, 1);
  t.actions = dial::Matrix::Zero(1, 1);
  t.rewards = dial::Vector::Zero(1);
  t.costs = dial::Matrix::Zero(1, 1);
  t.terminations = {terminated};
  t.truncations = {truncated};
  return t;
}
}  // namespace

TEST_CASE("RolloutBuffer stores transitions and splits trajectories at episode ends", "[core]") {
  dial::RolloutBuffer buffer(2, 1, 1, 16);
  CHECK(buffer.capacity() == 16);
  Eigen::Vector2d obs(0.0, 0.0);
  Eigen::Matrix<double, 1, 1> act;
  // Episode 1: three steps, terminated. Episode 2: two steps, truncated. Episode 3: one step, cut.
  const bool ends[6][2] = {{false, false}, {false, false}, {true, false}, {false, false}, {false, true}, {false, false}};
  for (int t = 0; t < 6; ++t) {
    act(0) = 0.1 * t;
    const auto s = make_step(t + 1.0, 10.0 * t, ends[t][0], ends[t][1]);
    buffer.push(obs, act, s);
    obs = s.done() ? Eigen::Vector2d(0.0, 0.0) : s.observation;
  }
  CHECK(buffer.size() == 6);
  CHECK(buffer.trajectory_count() == 2);
  buffer.cut_trajectory();
  REQUIRE(buffer.trajectory_count() == 3);
  CHECK(buffer.trajectory(0).begin == 0);
  CHECK(buffer.trajectory(0).length == 3);
  CHECK(buffer.trajectory(0).complete);
  CHECK(buffer.trajectory(1).begin == 3);
  CHECK(buffer.trajectory(1).length == 2);
  CHECK(buffer.trajectory(2).length == 1);
  CHECK_FALSE(buffer.trajectory(2).complete);
  CHECK(buffer.terminated(2));
  CHECK(buffer.truncated(4));
  CHECK_FALSE(buffer.terminated(4));
  CHECK(buffer.rewards()(4) == 40.0);
  CHECK(buffer.costs()(1, 0) == 1.0);
  CHECK(buffer.costs()(0, 0) == 0.0);
  CHECK(buffer.next_observations()(1, 0) == 2.0);
  CHECK(buffer.observations()(1, 0) == 1.0);  // obs_1 = next_obs_0
  CHECK(buffer.observations()(3, 0) == 0.0);  // reset after the terminal step
  CHECK_THROWS_AS(buffer.trajectory(3), dial::InvalidArgument);

  const dial::Trajectory traj = buffer.to_trajectory(0);
  CHECK_NOTHROW(traj.validate());
  CHECK(traj.length() == 3);
  CHECK(traj.observations.rows() == 4);
  CHECK(traj.observations(3, 0) == 3.0);
  CHECK(traj.terminations.back() == 1);
  // Every field of every trajectory, row by row against the values pushed (step t: observation obs_t, action
  // 0.1 t, next observation (t + 1, -t - 1), reward 10 t, cost 1 from t = 1 on; the flags of `ends`).
  for (Index k = 0; k < 3; ++k) {
    const dial::Trajectory owned = buffer.to_trajectory(k);
    const auto& view = buffer.trajectory(k);
    INFO("trajectory " << k);
    REQUIRE(owned.length() == view.length);
    REQUIRE(owned.observations.rows() == view.length + 1);
    REQUIRE(owned.terminations.size() == static_cast<std::size_t>(view.length));
    REQUIRE(owned.truncations.size() == static_cast<std::size_t>(view.length));
    CHECK(owned.observations.cols() == 2);
    CHECK(owned.actions.cols() == 1);
    CHECK(owned.costs.cols() == 1);
    CHECK(owned.features.size() == 0);
    // The episode starts from the reset observation (0, 0), then each row is the previous step's next observation.
    CHECK(owned.observations.row(0) == Eigen::RowVector2d(0.0, 0.0));
    for (Index j = 0; j < view.length; ++j) {
      const Index t = view.begin + j;
      INFO("step " << t);
      const auto u = static_cast<std::size_t>(j);
      CHECK(owned.observations.row(j + 1) == Eigen::RowVector2d(t + 1.0, -t - 1.0));
      CHECK(owned.actions(j, 0) == 0.1 * static_cast<double>(t));
      CHECK(owned.rewards(j) == 10.0 * static_cast<double>(t));
      CHECK(owned.costs(j, 0) == (t >= 1 ? 1.0 : 0.0));
      CHECK(owned.terminations[u] == (ends[t][0] ? 1 : 0));
      CHECK(owned.truncations[u] == (ends[t][1] ? 1 : 0));
    }
  }

  // Round trip: appending the owned trajectories (terminated, truncated, cut) reproduces every stored field,
  // the boundaries and the completeness of each.
  dial::RolloutBuffer other(2, 1, 1, 0);
  other.append(traj);
  CHECK(other.size() == 3);
  CHECK(other.trajectory_count() == 1);
  other.append(buffer.to_trajectory(1));
  other.append(buffer.to_trajectory(2));
  REQUIRE(other.size() == 6);
  REQUIRE(other.trajectory_count() == 3);
  CHECK(other.observations() == buffer.observations());
  CHECK(other.next_observations() == buffer.next_observations());
  CHECK(other.actions() == buffer.actions());
  CHECK(other.rewards() == buffer.rewards());
  CHECK(other.costs() == buffer.costs());
  CHECK(other.features().size() == 0);
  for (Index t = 0; t < 6; ++t) {
    INFO("row " << t);
    CHECK(other.terminated(t) == buffer.terminated(t));
    CHECK(other.truncated(t) == buffer.truncated(t));
  }
  for (Index k = 0; k < 3; ++k) {
    INFO("trajectory " << k);
    CHECK(other.trajectory(k).begin == buffer.trajectory(k).begin);
    CHECK(other.trajectory(k).length == buffer.trajectory(k).length);
    CHECK(other.trajectory(k).complete == buffer.trajectory(k).complete);
  }

  buffer.clear();
  CHECK(buffer.size() == 0);
  CHECK(buffer.trajectory_count() == 0);
  CHECK(buffer.capacity() == 16);
}

TEST_CASE("RolloutBuffer rejects malformed input", "[core]") {
  dial::RolloutBuffer buffer(2, 1, 1, 4);
  Eigen::Vector3d wrong_obs = Eigen::Vector3d::Zero();
  Eigen::Matrix<double, 1, 1> act = Eigen::Matrix<double, 1, 1>::Zero();
  const auto s = make_step(0.0, 0.0, false, false);
  CHECK_THROWS_AS(buffer.push(wrong_obs, act, s), dial::DimensionError);
  auto bad_cost = s;
  bad_cost.cost = dial::CostVector::Zero(2);
  CHECK_THROWS_AS(buffer.push(Eigen::Vector2d::Zero(), act, bad_cost), dial::DimensionError);
  // Non-finite values were stored (a NaN reward reached the learner); append() of the same trajectory threw.
  constexpr double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  auto bad_reward = s;
  bad_reward.reward = nan;
  CHECK_THROWS_WITH(buffer.push(Eigen::Vector2d::Zero(), act, bad_reward),
                    Catch::Contains("RolloutBuffer::push reward must be finite, got nan"));
  CHECK_THROWS_WITH(buffer.push(Eigen::Vector2d(0.0, inf), act, s),
                    Catch::Contains("RolloutBuffer::push observation must be finite, got inf at index 1"));
  CHECK_THROWS_AS(buffer.push(Eigen::Vector2d::Zero(), Eigen::Matrix<double, 1, 1>(nan), s), dial::InvalidArgument);
  auto bad_next = s;
  bad_next.observation(0) = -inf;
  CHECK_THROWS_WITH(buffer.push(Eigen::Vector2d::Zero(), act, bad_next), Catch::Contains("next observation"));
  auto nan_cost = s;
  nan_cost.cost(0) = nan;
  CHECK_THROWS_WITH(buffer.push(Eigen::Vector2d::Zero(), act, nan_cost), Catch::Contains("push cost"));
  CHECK(buffer.size() == 0);
  CHECK_THROWS_AS(dial::RolloutBuffer(0, 1, 1, 4), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::RolloutBuffer(2, 1, dial::kMaxConstraints + 1, 4), dial::InvalidArgument);
  dial::Trajectory t;
  t.observations = dial::Matrix::Zero(3, 2);
  t.actions = dial::Matrix::Zero(3, 1);  // needs 4 observation rows
  t.rewards = dial::Vector::Zero(3);
  t.costs = dial::Matrix::Zero(3, 1);
  t.terminations.assign(3, 0);
  t.truncations.assign(3, 0);
  CHECK_THROWS_AS(t.validate(), dial::DimensionError);
  t.observations = dial::Matrix::Zero(4, 2);
  CHECK_NOTHROW(t.validate());
  t.rewards(1) = std::nan("");
  CHECK_THROWS_WITH(t.validate(), Catch::Contains("rewards"));
  // One flag per step, one cost row per step.
  t.rewards(1) = 0.0;
  t.terminations.assign(2, 0);
  CHECK_THROWS_WITH(t.validate(), Catch::Contains("trajectory terminations has dimension 2, expected 3"));
  t.terminations.assign(3, 0);
  t.truncations.assign(4, 0);
  CHECK_THROWS_WITH(t.validate(), Catch::Contains("trajectory truncations has dimension 4, expected 3"));
  t.truncations.assign(3, 0);
  t.costs = dial::Matrix::Zero(2, 1);
  CHECK_THROWS_WITH(t.validate(), Catch::Contains("trajectory cost rows has dimension 2, expected 3"));
  t.costs = dial::Matrix::Zero(3, 1);
  CHECK_NOTHROW(t.validate());
}

TEST_CASE("RolloutBuffer: cut with nothing open, append while a trajectory is open, clear", "[core]") {
  dial::RolloutBuffer buffer(1, 1, 1, 8);
  dial::Step<dial::Vector> step;
  step.observation = dial::Vector::Zero(1);
  step.cost = dial::CostVector::Zero(1);
  auto end = step;
  end.terminated = true;
  const dial::Vector zero = dial::Vector::Zero(1);
  buffer.push(zero, zero, end);
  REQUIRE(buffer.trajectory_count() == 1);
  buffer.cut_trajectory();  // nothing open: no empty trajectory is added
  CHECK(buffer.trajectory_count() == 1);
  buffer.push(zero, zero, step);  // opens a trajectory at row 1
  const dial::Trajectory one = one_step_trajectory(1, 0);
  CHECK_THROWS_WITH(buffer.append(one), Catch::Contains("RolloutBuffer::append called while a trajectory is open"));
  CHECK(buffer.size() == 2);
  CHECK(buffer.trajectory_count() == 1);
  buffer.cut_trajectory();
  REQUIRE(buffer.trajectory_count() == 2);
  CHECK(buffer.trajectory(1).begin == 1);
  CHECK(buffer.trajectory(1).length == 1);
  CHECK_FALSE(buffer.trajectory(1).complete);
  buffer.append(one);  // closed again: append goes on after the cut
  REQUIRE(buffer.trajectory_count() == 3);
  CHECK(buffer.trajectory(2).begin == 2);
  CHECK(buffer.trajectory(2).length == 1);
  CHECK(buffer.trajectory(2).complete);
  // clear forgets where the next trajectory begins: the first step pushed afterwards starts one at row 0.
  buffer.clear();
  buffer.push(zero, zero, end);
  REQUIRE(buffer.trajectory_count() == 1);
  CHECK(buffer.trajectory(0).begin == 0);
  CHECK(buffer.trajectory(0).length == 1);
}

TEST_CASE("RolloutBuffer grows past its reservation without losing data", "[core]") {
  // With features, so that every one of the 8 stored fields has to survive the two reallocations (2 -> 4 -> 8).
  dial::RolloutBuffer buffer(2, 1, 1, 2, 2);
  Eigen::Matrix<double, 1, 1> act;
  for (int t = 0; t < 5; ++t) {
    act(0) = 0.5 * t - 1.0;
    auto s = make_step(t, 3.0 * t + 1.0, t == 1, t == 3);
    s.features = dial::FeatureVector::Zero(2);
    s.features << 0.25 * t, -2.0 * t;
    buffer.push(Eigen::Vector2d(t, 7.0 * t), act, s);
  }
  CHECK(buffer.size() == 5);
  CHECK(buffer.capacity() >= 5);
  REQUIRE(buffer.trajectory_count() == 2);  // rows [0, 2) terminated and [2, 4) truncated; row 4 is still open
  for (int t = 0; t < 5; ++t) {
    INFO("row " << t);
    CHECK(buffer.observations().row(t) == Eigen::RowVector2d(t, 7.0 * t));
    CHECK(buffer.next_observations().row(t) == Eigen::RowVector2d(t, -t));
    CHECK(buffer.actions()(t, 0) == 0.5 * t - 1.0);
    CHECK(buffer.rewards()(t) == 3.0 * t + 1.0);
    CHECK(buffer.costs()(t, 0) == (t > 1.5 ? 1.0 : 0.0));
    CHECK(buffer.features().row(t) == Eigen::RowVector2d(0.25 * t, -2.0 * t));
    CHECK(buffer.terminated(t) == (t == 1));
    CHECK(buffer.truncated(t) == (t == 3));
  }
  // The features go through to_trajectory and append as well.
  dial::RolloutBuffer other(2, 1, 1, 0, 2);
  for (Index k = 0; k < 2; ++k) other.append(buffer.to_trajectory(k));
  REQUIRE(other.size() == 4);
  CHECK(other.features() == buffer.features().topRows(4));
  CHECK(other.actions() == buffer.actions().topRows(4));
  CHECK(other.costs() == buffer.costs().topRows(4));
}

namespace {
/// Ends the program, naming `what`, if it is still alive `limit` after it started: a broken pool deadlocks instead
/// of failing, and CTest's timeout would end it only after 15 minutes.
class Watchdog {
 public:
  Watchdog(const char* what, std::chrono::seconds limit)
      : thread_([this, what, limit] {
          std::unique_lock<std::mutex> lock(mutex_);
          if (!finished_.wait_for(lock, limit, [this] { return done_; })) {
            std::fprintf(stderr, "watchdog: %s did not finish within %lld s\n", what,
                         static_cast<long long>(limit.count()));
            std::fflush(stderr);
            std::_Exit(3);
          }
        }) {}
  Watchdog(const Watchdog&) = delete;
  Watchdog& operator=(const Watchdog&) = delete;
  ~Watchdog() {
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      done_ = true;
    }
    finished_.notify_all();
    thread_.join();
  }

 private:
  std::mutex mutex_;
  std::condition_variable finished_;
  bool done_ = false;
  std::thread thread_;  // last: it starts once the members it waits on exist
};
}  // namespace

TEST_CASE("parallel_for runs every task once on the pool, rethrows a task's error, and does not nest", "[core]") {
  const Watchdog watchdog("the parallel_for test case", std::chrono::seconds(120));
  CHECK(dial::threads() == 1);
  for (const int threads : {1, 2, 3, 4}) {
    INFO("threads " << threads);
    dial::set_threads(threads);
    CHECK(dial::threads() == threads);
    // The pool really runs tasks at once: `threads` tasks that each wait until all of them have started can only
    // finish together when every thread (the caller and threads - 1 workers) runs one. A serial loop would wait
    // forever, so the wait ends at a deadline shared by all tasks (10 s, which only a broken pool reaches); then
    // the peak stays below `threads` and the check fails.
    {
      std::atomic<int> running{0}, peak{0};
      std::vector<std::thread::id> rendezvous(static_cast<std::size_t>(threads));
      const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
      dial::parallel_for(threads, [&](dial::Index i) {
        rendezvous[static_cast<std::size_t>(i)] = std::this_thread::get_id();
        const int now = running.fetch_add(1) + 1;
        int seen = peak.load();
        while (now > seen && !peak.compare_exchange_weak(seen, now)) {
        }
        while (peak.load() < threads && std::chrono::steady_clock::now() < deadline) std::this_thread::yield();
        running.fetch_sub(1);
      });
      CHECK(peak.load() == threads);
      CHECK(std::set<std::thread::id>(rendezvous.begin(), rendezvous.end()).size() ==
            static_cast<std::size_t>(threads));
    }
    std::vector<int> hits(1000, 0);
    std::vector<std::thread::id> who(1000);
    const std::uint64_t loops = dial::pool_loops();
    dial::parallel_for(1000, [&](dial::Index i) {
      ++hits[static_cast<std::size_t>(i)];
      who[static_cast<std::size_t>(i)] = std::this_thread::get_id();
    });
    CHECK(dial::pool_loops() == loops + (threads > 1 ? 1 : 0));  // one loop on the pool; none without workers
    CHECK(std::all_of(hits.begin(), hits.end(), [](int h) { return h == 1; }));
    const std::set<std::thread::id> distinct(who.begin(), who.end());
    CHECK(static_cast<int>(distinct.size()) <= threads);
    // A loop inside a task runs on that task's thread (no Catch2 macro inside tasks: it is not thread-safe).
    std::vector<int> inner(64, 0), same(8, 1);
    dial::parallel_for(8, [&](dial::Index i) {
      const auto id = std::this_thread::get_id();
      dial::parallel_for(8, [&](dial::Index j) {
        if (std::this_thread::get_id() != id) same[static_cast<std::size_t>(i)] = 0;
        ++inner[static_cast<std::size_t>(8 * i + j)];
      });
    });
    CHECK(std::all_of(inner.begin(), inner.end(), [](int h) { return h == 1; }));
    CHECK(std::all_of(same.begin(), same.end(), [](int h) { return h == 1; }));
    CHECK(dial::pool_loops() == loops + (threads > 1 ? 2 : 0));  // the inner loops ran on their task's thread
    // The first error is rethrown after every task has run; the pool stays usable.
    std::vector<int> ran(50, 0);
    CHECK_THROWS_WITH(dial::parallel_for(50,
                                         [&](dial::Index i) {
                                           ran[static_cast<std::size_t>(i)] = 1;
                                           if (i == 17) throw dial::InvalidArgument("task 17 failed");
                                         }),
                      Catch::Contains("task 17 failed"));
    CHECK(std::all_of(ran.begin(), ran.end(), [](int h) { return h == 1; }));
    // Two tasks fail: on one thread the first in task order is rethrown; on the pool the first to fail, either.
    std::string what;
    try {
      dial::parallel_for(20, [](dial::Index i) {
        if (i == 3 || i == 7) throw dial::InvalidArgument("task " + std::to_string(i));
      });
    } catch (const dial::Error& e) {
      what = e.what();
    }
    if (threads == 1) {
      CHECK(what == "task 3");
    } else {
      CHECK((what == "task 3" || what == "task 7"));
    }
    // The error belonged to that loop: the next loop on the pool, whose tasks all succeed, throws nothing.
    std::vector<int> clean(50, 0);
    const std::uint64_t before_clean = dial::pool_loops();
    CHECK_NOTHROW(dial::parallel_for(50, [&](dial::Index i) { ++clean[static_cast<std::size_t>(i)]; }));
    CHECK(std::all_of(clean.begin(), clean.end(), [](int h) { return h == 1; }));
    CHECK(dial::pool_loops() == before_clean + (threads > 1 ? 1 : 0));
    int after = 0;
    const std::uint64_t before_small = dial::pool_loops();
    dial::parallel_for(1, [&](dial::Index) { ++after; });
    dial::parallel_for(0, [&](dial::Index) { ++after; });
    CHECK(after == 1);
    CHECK(dial::pool_loops() == before_small);  // one task or none: run on the caller
  }
  dial::set_threads(1);
  CHECK(dial::threads() == 1);
  CHECK(dial::pool_loops() == 0);
  CHECK_THROWS_AS(dial::set_threads(0), dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::set_threads(-3), Catch::Contains("-3"));
}

namespace {
std::string contents(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}
}  // namespace

TEST_CASE("write_file_atomically replaces a file whole, and a failed write leaves the previous one", "[core]") {
  namespace fs = std::filesystem;
  const dial_test::TempDir temp("core-atomic");
  const fs::path& dir = temp.path();
  const std::string path = (dir / "checkpoint.bin").string();

  dial::write_file_atomically(path, "first", "checkpoint");
  CHECK(contents(path) == "first");
  dial::write_file_atomically(path, std::string("second\0with a zero byte", 23), "checkpoint");
  CHECK(contents(path) == std::string("second\0with a zero byte", 23));
  CHECK_FALSE(fs::exists(path + ".partial"));

  // The partial file cannot be created (a folder stands there): IoError naming what and where; the previous
  // file and the folder are untouched.
  fs::create_directory(path + ".partial");
  CHECK_THROWS_AS(dial::write_file_atomically(path, "third", "checkpoint"), dial::IoError);
  CHECK_THROWS_WITH(dial::write_file_atomically(path, "third", "checkpoint"),
                    Catch::Contains("checkpoint") && Catch::Contains(path));
  CHECK(contents(path) == std::string("second\0with a zero byte", 23));
  CHECK(fs::is_directory(path + ".partial"));
  fs::remove(path + ".partial");

  // The target cannot be replaced (a non-empty folder of that name): IoError, and no partial file is left.
  const std::string folder = (dir / "folder").string();
  fs::create_directories(dir / "folder" / "inside");
  CHECK_THROWS_WITH(dial::write_file_atomically(folder, "x", "metrics"),
                    Catch::Contains("metrics") && Catch::Contains("cannot replace"));
  CHECK_FALSE(fs::exists(folder + ".partial"));
  CHECK(fs::is_directory(dir / "folder" / "inside"));

  // A missing parent folder.
  CHECK_THROWS_AS(dial::write_file_atomically((dir / "no" / "such" / "file").string(), "x", "metrics"),
                  dial::IoError);

  // The replacement is a rename of a new file, not a copy into the old one: a hard link to the previous file
  // keeps the previous bytes.
  const std::string metrics = (dir / "metrics.csv").string(), linked = (dir / "metrics.old").string();
  dial::write_file_atomically(metrics, "old", "metrics");
  fs::create_hard_link(metrics, linked);
  dial::write_file_atomically(metrics, "new", "metrics");
  CHECK(contents(metrics) == "new");
  CHECK(contents(linked) == "old");

  // A write that fails part-way (the partial file is a link to /dev/full, so the flush fails with ENOSPC): IoError,
  // and the target keeps its previous bytes (it is neither replaced by the link nor truncated).
  if (fs::exists("/dev/full")) {
    fs::create_symlink("/dev/full", metrics + ".partial");
    CHECK_THROWS_WITH(dial::write_file_atomically(metrics, std::string(100000, 'x'), "metrics"),
                      Catch::Contains("metrics") && Catch::Contains("failed"));
    REQUIRE_FALSE(fs::is_symlink(metrics));  // reading a link to /dev/full would never end
    CHECK(contents(metrics) == "new");
    CHECK_FALSE(fs::exists(fs::symlink_status(metrics + ".partial")));  // the link is removed, /dev/full is not
    CHECK(fs::exists("/dev/full"));
  } else {
    WARN("no /dev/full on this machine: the failed-write check did not run");
  }
}

TEST_CASE("the tests' TempPath and TempDir are unique and leave nothing behind", "[core]") {
  namespace fs = std::filesystem;
  std::string file_path, dir_path, tree_path;
  {
    const dial_test::TempPath file(".txt", "core"), tree(".d", "core");
    const dial_test::TempDir dir("core");
    file_path = file.str();
    tree_path = tree.str();
    dir_path = dir.path().string();
    const dial_test::TempPath twin(".txt", "core");
    CHECK(twin.str() != file_path);  // the same suffix and stem: another path
    CHECK(fs::path(file_path).parent_path() == fs::temp_directory_path());
    CHECK(fs::path(file_path).filename().string().rfind("dial-test-core-", 0) == 0);
    CHECK(fs::path(file_path).extension() == ".txt");
    CHECK_FALSE(fs::exists(file_path));  // a path, not a file
    REQUIRE(fs::is_directory(dir_path));
    std::ofstream(file_path) << "x";
    std::ofstream(dir.file("inside.bin")) << "y";
    fs::create_directories(fs::path(tree_path) / "a" / "b");  // a test may put a folder at a TempPath
    std::ofstream((fs::path(tree_path) / "a" / "b" / "c").string()) << "z";
    REQUIRE(fs::exists(file_path));
    REQUIRE(fs::exists(dir.file("inside.bin")));
  }
  CHECK_FALSE(fs::exists(file_path));
  CHECK_FALSE(fs::exists(dir_path));
  CHECK_FALSE(fs::exists(tree_path));
}

TEST_CASE("RolloutBuffer::terminated / truncated check the row index", "[core]") {
  dial::RolloutBuffer buffer(1, 1, 1, 4);
  dial::Step<dial::Vector> s;
  s.observation = dial::Vector::Zero(1);
  s.cost = dial::CostVector::Zero(1);
  s.truncated = true;
  buffer.push(dial::Vector::Zero(1), dial::Vector::Zero(1), s);
  CHECK(buffer.truncated(0));
  CHECK_FALSE(buffer.terminated(0));
  CHECK_THROWS_AS(buffer.terminated(100), dial::InvalidArgument);
  CHECK_THROWS_WITH(buffer.truncated(1), Catch::Contains("truncated") && Catch::Contains("1"));  // within capacity
  CHECK_THROWS_WITH(buffer.terminated(-1), Catch::Contains("-1"));
}

TEST_CASE("Trajectory::validate rejects non-finite features", "[core]") {
  dial::Trajectory t = one_step_trajectory(0, 1);
  CHECK_NOTHROW(t.validate());  // no features
  t.features = dial::Matrix::Zero(1, 2);
  CHECK_NOTHROW(t.validate());
  t.features(0, 1) = NAN;
  CHECK_THROWS_AS(t.validate(), dial::InvalidArgument);
  CHECK_THROWS_WITH(t.validate(), Catch::Contains("features") && Catch::Contains("nan"));
}

TEST_CASE("check_tiling: views tile the batch in order, under each rule, with messages and no overflow", "[core]") {
  using View = dial::RolloutBuffer::View;
  using dial::Tiling;
  using Catch::Contains;
  const std::vector<View> tiling{{0, 2, true}, {2, 3, false}};
  CHECK(dial::check_tiling(tiling, 5, Tiling::non_empty, "who") == 2);
  CHECK(dial::check_tiling(tiling, 5, Tiling::empty_allowed, "who") == 2);
  // The message starts with who and what, and names the trajectory at fault.
  CHECK_THROWS_WITH(dial::check_tiling(tiling, 6, Tiling::non_empty, "Model", "::step"),
                    Contains("Model::step: the trajectories cover 5 rows, the batch has 6"));
  const std::vector<View> gap{{0, 2, true}, {3, 2, true}};
  CHECK_THROWS_WITH(dial::check_tiling(gap, 5, Tiling::empty_allowed, "w"),
                    Contains("w: trajectory 1 begins at row 3, expected 2 (length 2;"));
  const std::vector<View> past_end{{0, 2, true}, {2, 4, true}};
  CHECK_THROWS_WITH(dial::check_tiling(past_end, 5, Tiling::empty_allowed, "w"),
                    Contains("trajectory 1 begins at row 2 with length 4, beyond the batch of 5 rows"));
  // An empty trajectory: refused under non_empty, allowed under empty_allowed; a negative length always refused.
  const std::vector<View> with_empty{{0, 2, true}, {2, 0, true}, {2, 3, true}};
  CHECK_THROWS_WITH(dial::check_tiling(with_empty, 5, Tiling::non_empty, "w"),
                    Contains("trajectory 1 has length 0, expected a positive length"));
  CHECK(dial::check_tiling(with_empty, 5, Tiling::empty_allowed, "w") == 3);
  const std::vector<View> negative{{0, -1, true}};
  CHECK_THROWS_WITH(dial::check_tiling(negative, 0, Tiling::empty_allowed, "w"),
                    Contains("trajectory 0 has length -1, expected a non-negative length"));
  // No trajectories: refused under non_empty (even for no rows), allowed for no rows under empty_allowed.
  const std::vector<View> none;
  CHECK_THROWS_WITH(dial::check_tiling(none, 0, Tiling::non_empty, "w"),
                    Contains("no trajectories for the batch of 0"));
  CHECK(dial::check_tiling(none, 0, Tiling::empty_allowed, "w") == 0);
  CHECK_THROWS_WITH(dial::check_tiling(none, 4, Tiling::empty_allowed, "w"), Contains("cover 0 rows, the batch has 4"));
  // Lengths whose sum overflows Index: refused at the first one, before any sum is formed.
  const Index huge = std::numeric_limits<Index>::max();
  const std::vector<View> overflowing_end{{0, 2, true}, {2, huge, true}};
  CHECK_THROWS_WITH(dial::check_tiling(overflowing_end, 5, Tiling::non_empty, "w"),
                    Contains("trajectory 1 begins at row 2 with length " + std::to_string(huge) +
                             ", beyond the batch of 5 rows"));
  const std::vector<View> wrapping{{0, huge, true}, {huge, huge, true}, {-2, 7, true}};
  for (const Tiling rule : {Tiling::non_empty, Tiling::empty_allowed}) {
    CHECK_THROWS_AS(dial::check_tiling(wrapping, 5, rule, "w"), dial::DimensionError);
    CHECK_THROWS_WITH(dial::check_tiling(wrapping, 5, rule, "w"),
                      Contains("trajectory 0 begins at row 0 with length " + std::to_string(huge)));
  }
}
