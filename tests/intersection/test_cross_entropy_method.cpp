// Tests of the constrained cross-entropy method on analytic problems with known constrained optima.
// Reference: Wen & Topcu 2018 (constrained cross-entropy method); DESIGN.md 4.4.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "dial/rl/cross_entropy_method.hpp"

using dial::Generator;
using dial::Vector;
using namespace dial::rl;

namespace {

Vector vec(std::initializer_list<double> v) {
  Vector out(static_cast<dial::Index>(v.size()));
  dial::Index i = 0;
  for (double x : v) out(i++) = x;
  return out;
}

// maximise -(x - 3)^2 - (y - 2)^2 subject to x + y <= 4: the optimum is the projection of (3, 2) on the half-plane,
// (2.5, 1.5), with reward -0.5 (closed form: Lagrange multiplier 1).
CrossEntropyEvaluation half_plane(const Vector& p, Generator&) {
  CrossEntropyEvaluation e;
  e.reward = -(p(0) - 3.0) * (p(0) - 3.0) - (p(1) - 2.0) * (p(1) - 2.0);
  e.constraints.resize(1);
  e.constraints(0) = p(0) + p(1) - 4.0;
  return e;
}

}  // namespace

TEST_CASE("cross_entropy_method finds the constrained optimum of a quadratic on a half-plane", "[rl]") {
  CrossEntropyMethodConfig cfg;
  cfg.iterations = 30;
  Generator gen(1);
  const auto r = cross_entropy_method(half_plane, vec({0, 0}), vec({2, 2}), vec({-10, -10}), vec({10, 10}), gen, cfg);
  REQUIRE(r.feasible);
  CHECK(r.best_evaluation.constraints(0) <= 0.0);
  CHECK(r.best_parameters(0) == Approx(2.5).margin(0.05));
  CHECK(r.best_parameters(1) == Approx(1.5).margin(0.05));
  CHECK(r.best_evaluation.reward == Approx(-0.5).margin(0.02));
  // the unconstrained optimum (3, 2) has reward 0: the method must not return it
  CHECK(r.best_evaluation.reward < -0.45);
  CHECK(r.evaluations == 30 * 80);
  CHECK(r.history.size() == 30);
  // the best feasible reward never decreases
  for (std::size_t i = 1; i < r.history.size(); ++i) CHECK(r.history[i].best_reward >= r.history[i - 1].best_reward);
}

TEST_CASE("cross_entropy_method with the paper's defaults (80 / 20 / 5) returns a feasible improvement", "[rl]") {
  Generator gen(2);
  const auto r = cross_entropy_method(half_plane, vec({-3, -3}), vec({3, 3}), vec({-10, -10}), vec({10, 10}), gen);
  REQUIRE(r.feasible);
  CHECK(r.best_parameters.sum() <= 4.0);
  CHECK(r.best_evaluation.reward > -(6.0 * 6.0 + 5.0 * 5.0));  // better than the initial mean
  CHECK(r.best_evaluation.reward > -3.0);
  CHECK(r.evaluations == 400);
}

TEST_CASE("cross_entropy_method respects the bounds and is reproducible with a seed", "[rl]") {
  const auto objective = [](const Vector& p, Generator& g) {
    CrossEntropyEvaluation e;
    e.reward = p(0) + 0.01 * g.normal();  // wants to go up, bounded at 1
    e.constraints.resize(0);
    return e;
  };
  CrossEntropyMethod search(vec({0.0}), vec({5.0}), vec({-1.0}), vec({1.0}));
  Generator gen(3);
  while (!search.done()) {
    search.iterate(objective, gen);
    CHECK(search.candidates().maxCoeff() <= 1.0);
    CHECK(search.candidates().minCoeff() >= -1.0);
  }
  const auto r = search.result();
  CHECK(r.feasible);  // no constraints: every candidate is feasible
  CHECK(r.best_parameters(0) > 0.9);
  Generator g1(9), g2(9);
  const auto a = cross_entropy_method(objective, vec({0.0}), vec({5.0}), vec({-1.0}), vec({1.0}), g1);
  const auto b = cross_entropy_method(objective, vec({0.0}), vec({5.0}), vec({-1.0}), vec({1.0}), g2);
  CHECK(a.best_parameters(0) == b.best_parameters(0));
  CHECK(a.best_evaluation.reward == b.best_evaluation.reward);
  CHECK(a.mean(0) == b.mean(0));
  CHECK_THROWS_AS(search.iterate(objective, gen), dial::InvalidArgument);
}

TEST_CASE("ranking: fewer violated constraints first, then less total violation, then reward", "[rl]") {
  const auto rank = [](double reward, std::initializer_list<double> g) {
    CrossEntropyEvaluation e;
    e.reward = reward;
    e.constraints = vec(g);
    return CrossEntropyRank::of(e);
  };
  const auto feasible_low = rank(1.0, {-1.0, 0.0});
  const auto feasible_high = rank(5.0, {-0.5, -0.1});
  const auto one_big = rank(100.0, {10.0, -1.0});
  const auto two_small = rank(100.0, {0.1, 0.1});
  const auto one_small = rank(-100.0, {0.2, -1.0});
  CHECK(feasible_low.feasible());
  CHECK(feasible_high < feasible_low);
  CHECK(feasible_low < one_small);  // any feasible beats any infeasible, whatever the reward
  CHECK(one_small < one_big);       // same count: less violation first
  CHECK(one_big < two_small);       // one violation beats two, even a much larger one
  CHECK(two_small.violated == 2);
  CHECK(two_small.violation == Approx(0.2));
  CHECK_FALSE(feasible_low < feasible_low);
}

TEST_CASE("cross_entropy_method on an infeasible problem returns the least-violating candidate", "[rl]") {
  // constraint x^2 + 1 <= 0 can never hold: the best candidate minimises the violation, x -> 0
  const auto objective = [](const Vector& p, Generator&) {
    CrossEntropyEvaluation e;
    e.reward = p(0);
    e.constraints = vec({p(0) * p(0) + 1.0});
    return e;
  };
  CrossEntropyMethodConfig cfg;
  cfg.iterations = 10;
  Generator gen(4);
  const auto r = cross_entropy_method(objective, vec({3.0}), vec({2.0}), vec({-5.0}), vec({5.0}), gen, cfg);
  CHECK_FALSE(r.feasible);
  CHECK(std::abs(r.best_parameters(0)) < 0.1);
  CHECK(r.history.back().feasible_candidates == 0);
}

TEST_CASE("cross_entropy_method with two constraints meets both at the optimum", "[rl]") {
  // maximise x + y subject to x <= 1 and y <= 2 (box corner (1, 2), reward 3)
  const auto objective = [](const Vector& p, Generator&) {
    CrossEntropyEvaluation e;
    e.reward = p(0) + p(1);
    e.constraints = vec({p(0) - 1.0, p(1) - 2.0});
    return e;
  };
  CrossEntropyMethodConfig cfg;
  cfg.iterations = 25;
  Generator gen(5);
  const auto r = cross_entropy_method(objective, vec({0, 0}), vec({3, 3}), vec({-10, -10}), vec({10, 10}), gen, cfg);
  REQUIRE(r.feasible);
  CHECK(r.best_parameters(0) <= 1.0);
  CHECK(r.best_parameters(1) <= 2.0);
  CHECK(r.best_evaluation.reward == Approx(3.0).margin(0.05));
}

TEST_CASE("cross_entropy_method validates its configuration and the callback's output", "[rl]") {
  Generator gen(6);
  CrossEntropyMethodConfig cfg;
  cfg.elites = 100;  // more than samples = 80
  CHECK_THROWS_WITH(CrossEntropyMethod(vec({0}), vec({1}), vec({-1}), vec({1}), cfg), Catch::Contains("elites") &&
                                                                                          Catch::Contains("100"));
  cfg = {};
  cfg.iterations = 0;
  CHECK_THROWS_AS(CrossEntropyMethod(vec({0}), vec({1}), vec({-1}), vec({1}), cfg), dial::InvalidArgument);
  cfg = {};
  cfg.smoothing = 1.5;
  CHECK_THROWS_AS(CrossEntropyMethod(vec({0}), vec({1}), vec({-1}), vec({1}), cfg), dial::InvalidArgument);
  CHECK_THROWS_AS(CrossEntropyMethod(vec({0, 0}), vec({1}), vec({-1, -1}), vec({1, 1})), dial::DimensionError);
  CHECK_THROWS_WITH(CrossEntropyMethod(vec({0}), vec({-1}), vec({-1}), vec({1})), Catch::Contains("-1"));
  CHECK_THROWS_AS(CrossEntropyMethod(vec({0}), vec({1}), vec({2}), vec({1})), dial::InvalidArgument);
  CHECK_THROWS_AS(CrossEntropyMethod(vec({std::nan("")}), vec({1}), vec({-1}), vec({1})), dial::InvalidArgument);
  // An unbounded entry is fine; a box that holds no finite value is not (the mean became -inf).
  const double inf = std::numeric_limits<double>::infinity();
  CHECK_NOTHROW(CrossEntropyMethod(vec({0}), vec({1}), vec({-inf}), vec({inf})));
  CHECK_THROWS_WITH(CrossEntropyMethod(vec({0}), vec({1}), vec({-inf}), vec({-inf})),
                    Catch::Contains("bounds must hold a finite value, got [-inf, -inf] at index 0"));
  CHECK_THROWS_AS(CrossEntropyMethod(vec({0}), vec({1}), vec({inf}), vec({inf})), dial::InvalidArgument);
  const auto nan_reward = [](const Vector&, Generator&) {
    CrossEntropyEvaluation e;
    e.reward = std::nan("");
    return e;
  };
  CHECK_THROWS_AS(cross_entropy_method(nan_reward, vec({0}), vec({1}), vec({-1}), vec({1}), gen), dial::NumericalError);
  int calls = 0;
  const auto changing = [&calls](const Vector&, Generator&) {
    CrossEntropyEvaluation e;
    e.constraints.resize(calls++ == 0 ? 1 : 2);
    e.constraints.setZero();
    return e;
  };
  CHECK_THROWS_AS(cross_entropy_method(changing, vec({0}), vec({1}), vec({-1}), vec({1}), gen), dial::DimensionError);
}

TEST_CASE("common random numbers: every candidate of an iteration sees the same evaluation stream", "[rl]") {
  std::vector<double> draws;
  const auto record = [&draws](const Vector&, Generator& g) {
    draws.push_back(g.uniform());
    CrossEntropyEvaluation e;
    return e;
  };
  CrossEntropyMethodConfig cfg;
  cfg.samples = 4;
  cfg.elites = 2;
  cfg.iterations = 2;
  Generator gen(7);
  (void)cross_entropy_method(record, vec({0}), vec({1}), vec({-1}), vec({1}), gen, cfg);
  REQUIRE(draws.size() == 8);
  CHECK(draws[0] == draws[3]);
  CHECK(draws[4] == draws[7]);
  CHECK(draws[0] != draws[4]);
  draws.clear();
  cfg.common_random_numbers = false;
  Generator gen2(7);
  (void)cross_entropy_method(record, vec({0}), vec({1}), vec({-1}), vec({1}), gen2, cfg);
  CHECK(draws[0] != draws[1]);
}
