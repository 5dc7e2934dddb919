// Tests of the metric functions (budget conversion, RR/CR/CV summaries, binning, SE, value maps) against hand values.
// Reference: paper Section "Metrics" and Appendix A; DESIGN.md 4.6.
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "dial/metrics/maps.hpp"
#include "dial/metrics/statistics.hpp"

using Catch::Matchers::Contains;
using dial::Index;
using dial::PrimaryDimension;
using dial::PrimaryDimensions;
namespace metrics = dial::metrics;

TEST_CASE("budget_to_epsilon matches the closed form of Appendix A", "[metrics]") {
  // gamma = 0.5, T = 2, d = 3: (0.5 * 3) / (1 - 0.25) = 2 exactly.
  CHECK(metrics::budget_to_epsilon(3.0, 0.5, 2) == Approx(2.0).epsilon(1e-15));
  // gamma = 0.99, T = 200 (the paper's robot-control horizon), d = 0.5, computed in long double here.
  const long double g = 0.99L;
  const long double expected = (1.0L - g) * 0.5L / (1.0L - std::pow(g, 200.0L));
  CHECK(metrics::budget_to_epsilon(0.5, 0.99, 200) == Approx(static_cast<double>(expected)).epsilon(1e-13));
  // T = 1: the whole budget is the per-step budget, for any gamma.
  CHECK(metrics::budget_to_epsilon(5.0, 0.9, 1) == Approx(5.0).epsilon(1e-15));
  // gamma = 1 is the limit d / T, and gamma -> 1 approaches it continuously (no cancellation).
  CHECK(metrics::budget_to_epsilon(10.0, 1.0, 400) == 10.0 / 400.0);
  CHECK(metrics::budget_to_epsilon(10.0, 1.0 - 1e-12, 400) == Approx(10.0 / 400.0).epsilon(1e-9));
  // gamma = 0: only the first step counts.
  CHECK(metrics::budget_to_epsilon(2.0, 0.0, 50) == 2.0);
  CHECK(metrics::budget_to_epsilon(0.0, 0.99, 50) == 0.0);
}

TEST_CASE("budget_to_epsilon rejects bad budgets, discounts and horizons naming the value", "[metrics]") {
  CHECK_THROWS_AS(metrics::budget_to_epsilon(-1.0, 0.99, 10), dial::InvalidArgument);
  CHECK_THROWS_WITH(metrics::budget_to_epsilon(-1.0, 0.99, 10), Contains("budget d") && Contains("-1"));
  CHECK_THROWS_WITH(metrics::budget_to_epsilon(NAN, 0.99, 10), Contains("nan"));
  CHECK_THROWS_WITH(metrics::budget_to_epsilon(1.0, 1.5, 10), Contains("gamma") && Contains("1.5"));
  CHECK_THROWS_WITH(metrics::budget_to_epsilon(1.0, -0.1, 10), Contains("gamma"));
  CHECK_THROWS_WITH(metrics::budget_to_epsilon(1.0, 0.9, 0), Contains("horizon") && Contains("0"));
}

TEST_CASE("mean_std is the mean and the population standard deviation", "[metrics]") {
  const std::vector<double> v{1.0, 2.0, 3.0, 4.0};
  const auto s = metrics::mean_std(v);
  CHECK(s.mean == 2.5);
  CHECK(s.std == Approx(std::sqrt(1.25)).epsilon(1e-15));  // sum of squares 5 over n = 4
  const std::vector<double> one{7.0};
  CHECK(metrics::mean_std(one).std == 0.0);
  CHECK(std::isnan(metrics::mean_std(std::vector<double>{}).mean));
}

namespace {
metrics::EpisodeStats episode(double rr, double c0, double c1, Index length) {
  metrics::EpisodeStats s;
  s.reward_return = rr;
  s.cost_return = dial::CostVector::Zero(2);
  s.cost_return << c0, c1;
  s.length = length;
  return s;
}
}  // namespace

TEST_CASE("summarize computes RR, CR and CV (summed over constraints) by hand", "[metrics]") {
  // T = 10, epsilon = (0.1, 0.3): constraint 0 is violated when CR_0 > 1, constraint 1 when CR_1 > 3.
  std::vector<metrics::EpisodeStats> eps{
      episode(10.0, 0.0, 0.0, 10),  // no violation
      episode(20.0, 2.0, 0.0, 10),  // constraint 0
      episode(30.0, 2.0, 4.0, 5),   // both
      episode(40.0, 1.0, 3.0, 10),  // CR/T == epsilon exactly on both: not a violation (strict >)
  };
  dial::CostVector epsilon(2);
  epsilon << 0.1, 0.3;
  const auto s = metrics::summarize(eps, epsilon, 10);
  CHECK(s.episodes == 4);
  CHECK(s.reward_return.mean == 25.0);
  CHECK(s.reward_return.std == Approx(std::sqrt(125.0)).epsilon(1e-14));  // (225+25+25+225)/4
  // Total CR per episode: 0, 2, 6, 4 -> mean 3, variance (9 + 1 + 9 + 1) / 4 = 5.
  CHECK(s.cost_return.mean == 3.0);
  CHECK(s.cost_return.std == Approx(std::sqrt(5.0)).epsilon(1e-14));
  REQUIRE(s.cost_return_per_constraint.size() == 2);
  CHECK(s.cost_return_per_constraint[0].mean == 1.25);
  CHECK(s.cost_return_per_constraint[1].mean == 1.75);
  // Violation counts 0, 1, 2, 0: CV = 3 / 4 = 2/4 (constraint 0) + 1/4 (constraint 1).
  CHECK(s.constraint_violation.mean == 0.75);
  CHECK(s.constraint_violation.std == Approx(std::sqrt((0.5625 + 0.0625 + 1.5625 + 0.5625) / 4.0)).epsilon(1e-14));
  REQUIRE(s.violation_rate_per_constraint.size() == 2);
  CHECK(s.violation_rate_per_constraint[0] == 0.5);
  CHECK(s.violation_rate_per_constraint[1] == 0.25);
  CHECK(s.length.mean == 8.75);
  CHECK(std::isnan(s.state_entropy.mean));  // not computed for these episodes

  // A shared epsilon broadcasts over the constraints.
  const auto shared = metrics::summarize(eps, 0.1, 10);
  CHECK(shared.violation_rate_per_constraint[0] == 0.5);  // 0.2, 0.2 > 0.1; 0.1 is not
  CHECK(shared.violation_rate_per_constraint[1] == 0.5);  // 0.4, 0.3 > 0.1
}

TEST_CASE("violation_count compares CR / T with epsilon over the horizon, not the episode length", "[metrics]") {
  // An episode that ended after 5 of T = 10 steps with cost 1.5: 1.5 / 10 = 0.15 <= 0.2, not 1.5 / 5 = 0.3.
  const auto e = episode(0.0, 1.5, 0.0, 5);
  dial::CostVector epsilon(2);
  epsilon << 0.2, 0.0;
  CHECK(metrics::violation_count(e, epsilon, 10) == 0);
  CHECK(metrics::violation_count(e, epsilon, 5) == 1);
  CHECK_THROWS_AS(metrics::violation_count(e, dial::CostVector::Zero(1), 10), dial::DimensionError);
}

TEST_CASE("summarize rejects empty input, negative budgets and mismatched constraint counts", "[metrics]") {
  std::vector<metrics::EpisodeStats> none;
  CHECK_THROWS_WITH(metrics::summarize(none, 0.1, 10), Contains("no episodes"));
  std::vector<metrics::EpisodeStats> eps{episode(1.0, 0.0, 0.0, 1)};
  CHECK_THROWS_WITH(metrics::summarize(eps, -0.5, 10), Contains("epsilon") && Contains("-0.5"));
  dial::CostVector two(2);
  two << 0.1, std::nan("");
  CHECK_THROWS_WITH(metrics::summarize(eps, two, 10), Contains("epsilon(1)") && Contains("nan"));
  CHECK_THROWS_AS(metrics::summarize(eps, dial::CostVector::Zero(3), 10), dial::DimensionError);
  CHECK_THROWS_WITH(metrics::summarize(eps, 0.1, 0), Contains("horizon"));
}

TEST_CASE("bin_index puts out-of-range values in the edge bins", "[metrics]") {
  const PrimaryDimension axis{0, -1.0, 1.0, 4, "position"};  // bins of width 0.5
  CHECK(metrics::bin_index(axis, -1.0) == 0);
  CHECK(metrics::bin_index(axis, -0.5000001) == 0);
  CHECK(metrics::bin_index(axis, -0.5) == 1);
  CHECK(metrics::bin_index(axis, 0.0) == 2);
  CHECK(metrics::bin_index(axis, 0.999) == 3);
  CHECK(metrics::bin_index(axis, 1.0) == 3);  // the upper edge belongs to the last bin
  CHECK(metrics::bin_index(axis, -7.0) == 0);
  CHECK(metrics::bin_index(axis, 42.0) == 3);
  CHECK(metrics::bin_index(axis, -INFINITY) == 0);
  CHECK(metrics::bin_index(axis, INFINITY) == 3);
  CHECK_THROWS_WITH(metrics::bin_index(axis, NAN), Contains("position") && Contains("NaN"));
  CHECK(metrics::cell_center(axis, 0) == -0.75);
  CHECK(metrics::cell_center(axis, 3) == 0.75);
}

TEST_CASE("axes are validated naming the field", "[metrics]") {
  PrimaryDimensions axes{PrimaryDimension{0, 0.0, 1.0, 4, "x"}, PrimaryDimension{1, 0.0, 1.0, 0, "y"}};
  CHECK_THROWS_WITH(metrics::VisitationHistogram(axes), Contains("y axis") && Contains("bins") && Contains("0"));
  axes[1].bins = 2;
  axes[0].high = -1.0;
  CHECK_THROWS_WITH(metrics::VisitationHistogram(axes), Contains("x axis") && Contains("low < high"));
  axes[0].high = 1.0;
  axes[0].index = -2;
  CHECK_THROWS_WITH(metrics::VisitationHistogram(axes), Contains("index") && Contains("-2"));
}

TEST_CASE("histogram_entropy on known histograms", "[metrics]") {
  Eigen::Matrix<double, 1, 3> counts{1.0, 1.0, 2.0};  // p = 1/4, 1/4, 1/2: H = 1.5 ln 2
  CHECK(metrics::histogram_entropy(counts) == Approx(1.5 * std::log(2.0)).epsilon(1e-15));
  CHECK(metrics::histogram_entropy(dial::Matrix::Constant(24, 22, 3.0)) == Approx(std::log(528.0)).epsilon(1e-14));
  dial::Matrix single = dial::Matrix::Zero(5, 5);
  single(2, 3) = 17.0;
  CHECK(metrics::histogram_entropy(single) == 0.0);
  CHECK(metrics::histogram_entropy(dial::Matrix::Zero(2, 2)) == 0.0);
  Eigen::Vector2d bad{1.0, -1.0};
  CHECK_THROWS_WITH(metrics::histogram_entropy(bad), Contains("(1, 0)") && Contains("-1"));
}

TEST_CASE("SE of a trajectory counts its N + 1 states on the primary grid", "[metrics]") {
  // States (x, y) on a 4 x 2 grid over [0, 1]^2: x bins of width 0.25, y bins of width 0.5.
  const PrimaryDimensions axes{PrimaryDimension{0, 0.0, 1.0, 4, "x"}, PrimaryDimension{2, 0.0, 1.0, 2, "y"}};
  dial::Trajectory t;
  t.observations.resize(5, 3);
  t.observations << 0.1, 9.0, 0.1,   // cell (0, 0)
      0.2, 9.0, 0.2,                 // cell (0, 0)
      0.6, 9.0, 0.9,                 // cell (2, 1)
      5.0, 9.0, 0.7,                 // x out of range -> edge cell (3, 1)
      -3.0, 9.0, -4.0;               // both out of range -> cell (0, 0)
  t.actions = dial::Matrix::Zero(4, 1);
  t.rewards = dial::Vector::Zero(4);
  t.costs = dial::Matrix::Zero(4, 1);
  t.terminations.assign(4, 0);
  t.truncations.assign(4, 0);
  // Counts 3, 1, 1 out of 5: H = -(0.6 ln 0.6 + 2 * 0.2 ln 0.2).
  const double expected = -(0.6 * std::log(0.6) + 0.4 * std::log(0.2));
  CHECK(metrics::state_entropy(t, axes) == Approx(expected).epsilon(1e-14));

  metrics::VisitationHistogram h(axes);
  h.add(t);
  CHECK(h.total() == 5.0);
  CHECK(h.counts()(0, 0) == 3.0);
  CHECK(h.counts()(2, 1) == 1.0);
  CHECK(h.counts()(3, 1) == 1.0);
  const auto freq = h.map(true);
  CHECK(freq.values.sum() == Approx(1.0).epsilon(1e-15));
  CHECK(freq.values(0, 0) == Approx(0.6).epsilon(1e-15));

  // The average over episodes is the mean of per-episode entropies, not the entropy of the pooled histogram.
  dial::Trajectory still = t;
  still.observations.setConstant(0.1);  // all five states in cell (0, 0): SE 0
  const std::vector<dial::Trajectory> both{t, still};
  CHECK(metrics::mean_state_entropy(both, axes) == Approx(expected / 2.0).epsilon(1e-14));

  metrics::VisitationHistogram short_obs(PrimaryDimensions{PrimaryDimension{0, 0.0, 1.0, 2, "x"},
                                                           PrimaryDimension{7, 0.0, 1.0, 2, "far"}});
  CHECK_THROWS_AS(short_obs.add(t), dial::DimensionError);
}

TEST_CASE("merge adds the counts of histograms over the same grid", "[metrics]") {
  const PrimaryDimensions axes{PrimaryDimension{0, 0.0, 1.0, 2, "x"}, PrimaryDimension{1, 0.0, 1.0, 2, "y"}};
  metrics::VisitationHistogram a(axes), b(axes);
  a.add(Eigen::Vector2d{0.1, 0.1});
  b.add(Eigen::Vector2d{0.9, 0.1}, 3.0);
  a.merge(b);
  CHECK(a.total() == 4.0);
  CHECK(a.counts()(1, 0) == 3.0);
  // p = 1/4, 3/4
  CHECK(a.entropy() == Approx(-(0.25 * std::log(0.25) + 0.75 * std::log(0.75))).epsilon(1e-15));
  metrics::VisitationHistogram c(PrimaryDimensions{PrimaryDimension{0, 0.0, 1.0, 3, "x"}, axes[1]});
  CHECK_THROWS_AS(a.merge(c), dial::DimensionError);
  CHECK_THROWS_AS(a.add(Eigen::Vector2d{0.1, 0.1}, -1.0), dial::InvalidArgument);
}

TEST_CASE("value_map evaluates f at the cell centres with the other entries fixed", "[metrics]") {
  const PrimaryDimensions axes{PrimaryDimension{2, -1.0, 1.0, 4, "x"}, PrimaryDimension{0, 0.0, 3.0, 3, "y"}};
  const dial::Vector base = (dial::Vector(3) << 100.0, 7.0, 100.0).finished();
  int calls = 0;
  const auto map = metrics::value_map(axes, base, [&calls](const dial::Vector& s) {
    ++calls;
    return s(2) + 10.0 * s(0) + 1000.0 * s(1);  // s(1) stays at the caller's 7
  });
  CHECK(calls == 12);
  REQUIRE(map.x_bins() == 4);
  REQUIRE(map.y_bins() == 3);
  for (Index i = 0; i < 4; ++i) {
    for (Index j = 0; j < 3; ++j) {
      const double x = -0.75 + 0.5 * static_cast<double>(i);
      const double y = 0.5 + static_cast<double>(j);
      CHECK(map.values(i, j) == Approx(x + 10.0 * y + 7000.0).epsilon(1e-15));
      CHECK(map.x_center(i) == x);
      CHECK(map.y_center(j) == y);
    }
  }
  CHECK_THROWS_AS(metrics::value_map(axes, base, [](const dial::Vector& s) { return s(0) > 1.0 ? NAN : 0.0; }),
                  dial::NumericalError);
  CHECK_THROWS_WITH(metrics::value_map(axes, base, [](const dial::Vector& s) { return s(0) > 1.0 ? NAN : 0.0; }),
                    Contains("cell (0, 1)"));
  CHECK_THROWS_AS(metrics::value_map(axes, dial::Vector::Zero(2), [](const dial::Vector&) { return 0.0; }),
                  dial::DimensionError);
}

TEST_CASE("a default-constructed histogram refuses add() instead of writing out of bounds", "[metrics]") {
  metrics::VisitationHistogram h;
  CHECK_THROWS_WITH(h.add(Eigen::Vector2d{0.0, 0.0}), Contains("default-constructed"));
  CHECK(h.total() == 0.0);
}

TEST_CASE("merge rejects histograms over other axes even with the same grid size", "[metrics]") {
  const PrimaryDimensions a{PrimaryDimension{0, 0.0, 1.0, 2, "x"}, PrimaryDimension{1, 0.0, 1.0, 2, "y"}};
  metrics::VisitationHistogram ha(a);
  for (int field = 0; field < 3; ++field) {
    PrimaryDimensions b = a;
    if (field == 0) b[0].low = -100.0;
    if (field == 1) b[1].high = 6.0;
    if (field == 2) b[1].index = 2;
    metrics::VisitationHistogram hb(b);
    CHECK_THROWS_AS(ha.merge(hb), dial::DimensionError);
    CHECK_THROWS_WITH(ha.merge(hb), Contains("axis"));
  }
  CHECK(ha.total() == 0.0);
}

TEST_CASE("an axis whose width overflows is rejected", "[metrics]") {
  PrimaryDimensions axes{PrimaryDimension{0, -1e308, 1e308, 10, "wide"}, PrimaryDimension{1, 0.0, 1.0, 2, "y"}};
  CHECK_THROWS_WITH(metrics::VisitationHistogram(axes), Contains("wide") && Contains("overflows"));
  axes[0].low = -1e307;
  axes[0].high = 1e307;
  metrics::VisitationHistogram ok(axes);
  CHECK(metrics::bin_index(axes[0], 1e307) == 9);
}

TEST_CASE("histogram_entropy and mean_std survive values near DBL_MAX", "[metrics]") {
  Eigen::Vector2d huge{1e308, 1e308};
  CHECK(metrics::histogram_entropy(huge) == Approx(std::log(2.0)).epsilon(1e-15));
  Eigen::Vector3d mixed{1e308, 1e308, 0.0};
  CHECK(metrics::histogram_entropy(mixed) == Approx(std::log(2.0)).epsilon(1e-15));
  const std::vector<double> same{1e308, 1e308};
  const auto s = metrics::mean_std(same);
  CHECK(s.mean == Approx(1e308).epsilon(1e-15));
  CHECK(s.std == 0.0);
  const std::vector<double> spread{1e308, -1e308};
  const auto t = metrics::mean_std(spread);
  CHECK(t.mean == 0.0);
  CHECK(t.std == Approx(1e308).epsilon(1e-15));
  // NaN stays NaN.
  const std::vector<double> nan{1.0, NAN};
  CHECK(std::isnan(metrics::mean_std(nan).mean));
}

TEST_CASE("violation_count rejects a NaN or negative epsilon and a NaN cost return", "[metrics]") {
  const auto e = episode(0.0, 100.0, 0.0, 10);
  dial::CostVector epsilon(2);
  epsilon << NAN, 0.1;
  CHECK_THROWS_WITH(metrics::violation_count(e, epsilon, 10), Contains("epsilon 0") && Contains("nan"));
  epsilon << 0.1, -1.0;
  CHECK_THROWS_WITH(metrics::violation_count(e, epsilon, 10), Contains("epsilon 1") && Contains("-1"));
  epsilon << 0.1, 0.1;
  const auto bad = episode(0.0, NAN, 0.0, 10);
  CHECK_THROWS_WITH(metrics::violation_count(bad, epsilon, 10), Contains("cost return 0") && Contains("nan"));
}

TEST_CASE("summarize rejects non-finite returns and negative lengths naming the episode and field", "[metrics]") {
  std::vector<metrics::EpisodeStats> eps{episode(1.0, 0.0, 0.0, 10), episode(1.0, 1000.0, 0.0, 10)};
  eps[1].cost_return(1) = NAN;
  CHECK_THROWS_WITH(metrics::summarize(eps, 0.1, 10),
                    Contains("episode 1") && Contains("cost_return 1") && Contains("nan"));
  eps[1].cost_return(1) = 0.0;
  eps[0].reward_return = INFINITY;
  CHECK_THROWS_WITH(metrics::summarize(eps, 0.1, 10), Contains("episode 0") && Contains("reward_return"));
  eps[0].reward_return = 1.0;
  eps[1].length = -5;
  CHECK_THROWS_WITH(metrics::summarize(eps, 0.1, 10), Contains("episode 1") && Contains("length") && Contains("-5"));
  eps[1].length = 10;
  eps[0].state_entropy = INFINITY;
  CHECK_THROWS_WITH(metrics::summarize(eps, 0.1, 10), Contains("episode 0") && Contains("state_entropy"));
  eps[0].state_entropy = 0.5;  // one computed, one NaN: still accepted
  CHECK(metrics::summarize(eps, 0.1, 10).constraint_violation.mean == 0.5);
}

TEST_CASE("histogram_entropy of unequal counts near DBL_MAX keeps the normalisation and stays finite", "[metrics]") {
  // Counts 1.5e308 and 1e308 sum past DBL_MAX: p = 3/5, 2/5, H = -(0.6 ln 0.6 + 0.4 ln 0.4).
  Eigen::Vector2d two{1.5e308, 1e308};
  CHECK(metrics::histogram_entropy(two) == Approx(-(0.6 * std::log(0.6) + 0.4 * std::log(0.4))).epsilon(1e-14));
  // Counts 1e308, 1e308, 5e307, 0: p = 2/5, 2/5, 1/5, H = ln 5 - (4/5) ln 2.
  Eigen::Vector4d four{1e308, 1e308, 5e307, 0.0};
  CHECK(metrics::histogram_entropy(four) == Approx(std::log(5.0) - 0.8 * std::log(2.0)).epsilon(1e-14));
  // A finite total whose sum of n ln n overflows (n ln n > DBL_MAX from n of about 2.5e305 on) gave -inf.
  // {1e308, 5e307}: p = 2/3, 1/3, H = ln 3 - (2/3) ln 2; {3e305, 3e305}: ln 2; one cell: 0.
  Eigen::Vector2d finite_total{1e308, 5e307};
  CHECK(metrics::histogram_entropy(finite_total) == Approx(std::log(3.0) - 2.0 / 3.0 * std::log(2.0)).epsilon(1e-14));
  Eigen::Vector2d equal{3e305, 3e305};
  CHECK(metrics::histogram_entropy(equal) == Approx(std::log(2.0)).epsilon(1e-14));
  Eigen::Matrix<double, 1, 1> one{1e307};
  CHECK(metrics::histogram_entropy(one) == 0.0);
  // Below the overflow of n ln n the direct sum ln N - sum n ln n / N is used: it cancels ln N = 692 down to
  // H = 0.64, so it holds about 13 digits here.
  Eigen::Vector2d below{1e300, 2e300};
  CHECK(metrics::histogram_entropy(below) == Approx(std::log(3.0) - 2.0 / 3.0 * std::log(2.0)).epsilon(1e-12));
}

TEST_CASE("summarize: a zero-length episode is valid, and the per-constraint rates divide CR by T, not the length",
          "[metrics]") {
  // T = 10, epsilon = 0.1. Episode 0 ended after 5 steps with CR_0 = 0.8: 0.8 / 10 = 0.08 <= 0.1 (no violation,
  // although 0.8 / 5 = 0.16 > 0.1). Episode 1: 1.5 / 10 = 0.15 > 0.1. Episode 2 has no steps and no cost.
  std::vector<metrics::EpisodeStats> eps{episode(1.0, 0.8, 0.0, 5), episode(2.0, 1.5, 0.0, 10),
                                         episode(0.0, 0.0, 0.0, 0)};
  metrics::EvaluationSummary s;
  REQUIRE_NOTHROW(s = metrics::summarize(eps, 0.1, 10));
  REQUIRE(s.violation_rate_per_constraint.size() == 2);
  CHECK(s.violation_rate_per_constraint[0] == Approx(1.0 / 3.0).epsilon(1e-15));
  CHECK(s.violation_rate_per_constraint[1] == 0.0);
  CHECK(s.constraint_violation.mean == Approx(1.0 / 3.0).epsilon(1e-15));
  CHECK(s.length.mean == 5.0);  // (5 + 10 + 0) / 3
}

TEST_CASE("value_map refuses a base state that lacks the y entry as well as the x one", "[metrics]") {
  const PrimaryDimensions axes{PrimaryDimension{0, 0.0, 1.0, 2, "x"}, PrimaryDimension{2, 0.0, 1.0, 2, "y"}};
  const auto zero = [](const dial::Vector&) { return 0.0; };
  CHECK_THROWS_AS(metrics::value_map(axes, dial::Vector::Zero(2), zero), dial::DimensionError);
  CHECK_THROWS_WITH(metrics::value_map(axes, dial::Vector::Zero(2), zero), Contains("entries 0 and 2"));
  CHECK(metrics::value_map(axes, dial::Vector::Zero(3), zero).values.size() == 4);
}

TEST_CASE("action_grid holds the midpoints of the action box, the last dimension fastest", "[metrics]") {
  const dial::Vector low = (dial::Vector(2) << -1.0, 0.0).finished();
  const dial::Vector high = (dial::Vector(2) << 1.0, 3.0).finished();
  const dial::Matrix g = metrics::action_grid(low, high, 3);
  REQUIRE(g.rows() == 9);
  REQUIRE(g.cols() == 2);
  const double x[3] = {-2.0 / 3.0, 0.0, 2.0 / 3.0}, y[3] = {0.5, 1.5, 2.5};
  for (Index r = 0; r < 9; ++r) {
    CHECK(g(r, 0) == Approx(x[r / 3]).margin(1e-15));
    CHECK(g(r, 1) == Approx(y[r % 3]).epsilon(1e-15));
  }
  CHECK(std::abs(g(4, 0)) < 1e-15);  // odd points on a symmetric box: the action 0 (up to rounding)
  // One point: the centre of the box.
  const dial::Matrix c = metrics::action_grid(low, high, 1);
  REQUIRE(c.rows() == 1);
  CHECK(c(0, 0) == 0.0);
  CHECK(c(0, 1) == 1.5);
}

TEST_CASE("means over action_grid are the midpoint rule under uniform actions", "[metrics]") {
  // On [0, 1] the midpoint rule with p cells gives mean(u^2) = 1/3 - 1/(12 p^2) exactly and mean(u) = 1/2;
  // a product over dimensions factorises.
  for (Index p : {1, 2, 5, 8}) {
    const dial::Matrix g = metrics::action_grid(dial::Vector::Zero(3), dial::Vector::Ones(3), p);
    REQUIRE(g.rows() == p * p * p);
    const double pp = static_cast<double>(p * p);
    const double square = 1.0 / 3.0 - 1.0 / (12.0 * pp);
    CHECK(g.col(1).array().square().mean() == Approx(square).epsilon(1e-14));
    CHECK((g.col(0).array() * g.col(2).array()).mean() == Approx(0.25).epsilon(1e-14));
    CHECK((g.col(0).array().square() * g.col(1).array()).mean() == Approx(square * 0.5).epsilon(1e-14));
    CHECK(g.col(2).mean() == Approx(0.5).epsilon(1e-14));
  }
}

TEST_CASE("action_grid refuses a bad box or point count, naming the value", "[metrics]") {
  const dial::Vector lo = dial::Vector::Constant(2, -1.0), hi = dial::Vector::Constant(2, 1.0);
  CHECK_THROWS_AS(metrics::action_grid(lo, dial::Vector::Ones(3), 3), dial::DimensionError);
  CHECK_THROWS_AS(metrics::action_grid(dial::Vector(), dial::Vector(), 3), dial::DimensionError);
  dial::Vector bad = hi;
  bad(1) = NAN;
  CHECK_THROWS_WITH(metrics::action_grid(lo, bad, 3), Contains("dimension 1") && Contains("nan"));
  bad(1) = -1.0;
  CHECK_THROWS_WITH(metrics::action_grid(lo, bad, 3), Contains("dimension 1") && Contains("[-1, -1]"));
  const dial::Vector wide_lo = dial::Vector::Constant(2, -1e308), wide_hi = dial::Vector::Constant(2, 1e308);
  CHECK_THROWS_WITH(metrics::action_grid(wide_lo, wide_hi, 3), Contains("overflows"));
  CHECK_THROWS_WITH(metrics::action_grid(lo, hi, 0), Contains("at least 1, got 0"));
  CHECK_THROWS_WITH(metrics::action_grid(lo, hi, -4), Contains("got -4"));
  // 4097^2 rows exceed 2^24 (refused before anything is allocated); so do 2^64.
  CHECK_THROWS_WITH(metrics::action_grid(lo, hi, 4097), Contains("4097^2"));
  CHECK_THROWS_AS(metrics::action_grid(dial::Vector::Zero(64), dial::Vector::Ones(64), 2), dial::InvalidArgument);
  CHECK(metrics::action_grid(dial::Vector::Zero(12), dial::Vector::Ones(12), 2).rows() == 4096);
}

TEST_CASE("action_summary_maps gives the mean, min and max over the actions of every cell", "[metrics]") {
  // f(s, a) = s2 + 10 s0 + (a0 - 0.5)^2 + a1 with s1 = 7 fixed by the caller; on the 3 x 3 midpoint grid of
  // [-1, 1] x [0, 3] the closed forms are mean = s2 + 10 s0 + ((a0 - 0.5)^2 averaged over a0 = -2/3, 0, 2/3) + 1.5,
  // min at a0 = 2/3, a1 = 0.5 and max at a0 = -2/3, a1 = 2.5.
  const PrimaryDimensions axes{PrimaryDimension{2, -1.0, 1.0, 4, "x"}, PrimaryDimension{0, 0.0, 3.0, 3, "y"}};
  const dial::Vector base = (dial::Vector(3) << 100.0, 7.0, 100.0).finished();
  const dial::Matrix actions = metrics::action_grid((dial::Vector(2) << -1.0, 0.0).finished(),
                                                    (dial::Vector(2) << 1.0, 3.0).finished(), 3);
  int calls = 0;
  const auto maps = metrics::action_summary_maps(
      axes, base, actions, [&](const dial::Vector& s, dial::MatrixCRef a, dial::VectorRef out) {
        ++calls;
        REQUIRE(s(1) == 7.0);
        REQUIRE(a.rows() == 9);
        for (Index r = 0; r < a.rows(); ++r) out(r) = s(2) + 10.0 * s(0) + (a(r, 0) - 0.5) * (a(r, 0) - 0.5) + a(r, 1);
      });
  CHECK(calls == 12);
  const double sq[3] = {(-2.0 / 3.0 - 0.5) * (-2.0 / 3.0 - 0.5), 0.25, (2.0 / 3.0 - 0.5) * (2.0 / 3.0 - 0.5)};
  const double mean_a = (sq[0] + sq[1] + sq[2]) / 3.0 + 1.5;
  for (const dial::metrics::GridMap* m : {&maps.mean, &maps.min, &maps.max}) {
    REQUIRE(m->x_bins() == 4);
    REQUIRE(m->y_bins() == 3);
  }
  for (Index i = 0; i < 4; ++i) {
    for (Index j = 0; j < 3; ++j) {
      const double x = -0.75 + 0.5 * static_cast<double>(i);
      const double y = 0.5 + static_cast<double>(j);
      const double s = x + 10.0 * y;
      CHECK(maps.mean.values(i, j) == Approx(s + mean_a).epsilon(1e-14));
      CHECK(maps.min.values(i, j) == Approx(s + sq[2] + 0.5).epsilon(1e-14));
      CHECK(maps.max.values(i, j) == Approx(s + sq[0] + 2.5).epsilon(1e-14));
      CHECK(maps.mean.x_center(i) == x);
      CHECK(maps.max.y_center(j) == y);
    }
  }
}

TEST_CASE("action_summary_maps refuses bad actions, a short base state and non-finite values", "[metrics]") {
  const PrimaryDimensions axes{PrimaryDimension{0, 0.0, 1.0, 2, "x"}, PrimaryDimension{1, 0.0, 1.0, 2, "y"}};
  const auto zero = [](const dial::Vector&, dial::MatrixCRef, dial::VectorRef out) { out.setZero(); };
  const dial::Matrix one = dial::Matrix::Zero(1, 1);
  CHECK_THROWS_WITH(metrics::action_summary_maps(axes, dial::Vector::Zero(2), dial::Matrix(0, 1), zero),
                    Contains("got 0 x 1"));
  CHECK_THROWS_WITH(metrics::action_summary_maps(axes, dial::Vector::Zero(2), dial::Matrix(2, 0), zero),
                    Contains("got 2 x 0"));
  dial::Matrix bad = dial::Matrix::Zero(3, 2);
  bad(2, 1) = INFINITY;
  CHECK_THROWS_AS(metrics::action_summary_maps(axes, dial::Vector::Zero(2), bad, zero), dial::InvalidArgument);
  CHECK_THROWS_WITH(metrics::action_summary_maps(axes, dial::Vector::Zero(2), bad, zero),
                    Contains("actions must be finite, got inf at (2, 1)"));
  CHECK_THROWS_AS(metrics::action_summary_maps(axes, dial::Vector::Zero(1), one, zero), dial::DimensionError);
  const auto nan_at = [](const dial::Vector& s, dial::MatrixCRef, dial::VectorRef out) {
    out.setZero();
    if (s(0) > 0.5 && s(1) < 0.5) out(1) = NAN;
  };
  const dial::Matrix two = dial::Matrix::Zero(2, 1);
  CHECK_THROWS_AS(metrics::action_summary_maps(axes, dial::Vector::Zero(2), two, nan_at), dial::NumericalError);
  CHECK_THROWS_WITH(metrics::action_summary_maps(axes, dial::Vector::Zero(2), two, nan_at),
                    Contains("action 1 at cell (1, 0)"));
  const auto m = metrics::action_summary_maps(axes, dial::Vector::Zero(2), two, zero);
  CHECK(m.mean.values.isZero());
  CHECK(m.max.values.size() == 4);
}
