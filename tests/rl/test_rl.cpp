// Tests of GAE (hand-computed), the safety weight and epsilon, the PPO-Lagrangian surrogate and the rollout collector.
// Reference: include/dial/rl/{gae,lagrange,ppo_lagrangian,rollout}.hpp; DESIGN 4.4; paper Appendix A and B.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "dial/nn/gaussian_policy.hpp"
#include "dial/rl/cross_entropy_method.hpp"
#include "dial/rl/gae.hpp"
#include "dial/rl/lagrange.hpp"
#include "dial/rl/ppo_lagrangian.hpp"
#include "dial/rl/rollout.hpp"
#include "allocation_counter.hpp"
#include "point_env.hpp"

using dial::Generator;
using dial::Index;
using dial::RolloutBuffer;
using dial::Vector;

namespace {

using Obs = Eigen::Matrix<double, 1, 1>;

void push(RolloutBuffer& b, double obs, double next, bool terminated, bool truncated) {
  dial::Step<Obs> s;
  s.observation = Obs::Constant(next);
  s.cost = dial::CostVector::Zero(1);
  s.terminated = terminated;
  s.truncated = truncated;
  b.push(Obs::Constant(obs), Obs::Constant(0.0), s);
}

// Three trajectories: A (3 steps, terminated), B (2 steps, truncated), C (2 steps, cut by the rollout end).
RolloutBuffer three_trajectories() {
  RolloutBuffer b(1, 1, 1, 16);
  push(b, 0, 1, false, false);
  push(b, 1, 2, false, false);
  push(b, 2, 3, true, false);
  push(b, 10, 11, false, false);
  push(b, 11, 12, false, true);
  push(b, 20, 21, false, false);
  push(b, 21, 22, false, false);
  b.cut_trajectory();
  return b;
}

Vector vec(std::initializer_list<double> v) {
  Vector out(static_cast<Index>(v.size()));
  Index i = 0;
  for (double x : v) out(i++) = x;
  return out;
}

/// A PPO-Lagrangian learner on the 1-D point (actions in [-1, 1]) with one hidden layer of 4 units in the policy
/// and both critics.
template <class Scalar = double>
dial::rl::PpoLagrangian<Scalar> small_ppo(const dial::rl::PpoLagrangianConfig& cfg, std::uint64_t seed) {
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {4};
  dial::nn::ValueFunctionConfig vc;
  vc.hidden = {4};
  return dial::rl::PpoLagrangian<Scalar>(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), cfg, seed, pc, vc);
}

}  // namespace

TEST_CASE("gae: hand-computed example with terminated, truncated and cut trajectories", "[rl]") {
  const RolloutBuffer b = three_trajectories();
  REQUIRE(b.trajectory_count() == 3);
  const Vector rewards = vec({1, 0, 2, 1, 1, 0, -1});
  const Vector values = vec({0.5, 0.4, 0.3, 2, 1, 1, 0.5});
  const Vector bootstrap = vec({100, 3, -2});  // A's 100 must be ignored: A terminated
  Vector adv(7), ret(7);
  dial::rl::compute_gae(b, rewards, values, bootstrap, 0.9, 0.8, adv, ret);
  // gamma * lambda = 0.72. By hand:
  // A: d2 = 2 - 0.3 = 1.7; d1 = 0 + 0.9*0.3 - 0.4 = -0.13; d0 = 1 + 0.9*0.4 - 0.5 = 0.86
  //    A2 = 1.7, A1 = -0.13 + 0.72*1.7 = 1.094, A0 = 0.86 + 0.72*1.094 = 1.64768
  // B: d1 = 1 + 0.9*3 - 1 = 2.7; d0 = 1 + 0.9*1 - 2 = -0.1; A1 = 2.7, A0 = -0.1 + 0.72*2.7 = 1.844
  // C: d1 = -1 + 0.9*(-2) - 0.5 = -3.3; d0 = 0 + 0.9*0.5 - 1 = -0.55; A1 = -3.3, A0 = -0.55 - 0.72*3.3 = -2.926
  const double expected[7] = {1.64768, 1.094, 1.7, 1.844, 2.7, -2.926, -3.3};
  for (Index t = 0; t < 7; ++t) {
    CHECK(adv(t) == Approx(expected[t]).epsilon(1e-12));
    CHECK(ret(t) == Approx(expected[t] + values(t)).epsilon(1e-12));
  }
  // lambda = 1, values zero: the discounted reward-to-go (+ bootstrap on truncation/cut).
  Vector zeros = Vector::Zero(7);
  dial::rl::compute_gae(b, rewards, zeros, bootstrap, 0.9, 1.0, adv, ret);
  CHECK(adv(0) == Approx(1 + 0.81 * 2));
  CHECK(adv(3) == Approx(1 + 0.9 * 1 + 0.81 * 3));
  CHECK(adv(5) == Approx(0 - 0.9 + 0.81 * -2));
  CHECK_THROWS_AS(dial::rl::compute_gae(b, rewards, values, vec({1, 2}), 0.9, 0.8, adv, ret), dial::DimensionError);
  CHECK_THROWS_AS(dial::rl::compute_gae(b, rewards, values, bootstrap, 1.5, 0.8, adv, ret), dial::InvalidArgument);
}

TEST_CASE("lagrange: epsilon conversion, normalised cost, kappa and damped kappa by hand", "[rl]") {
  // CartPole, d = 5, T = 400: 0.01 * 5 / (1 - 0.99^400) = 0.0509..
  CHECK(dial::rl::cost_budget_epsilon(5.0, 0.99, 400) == Approx(0.05 / (1.0 - std::pow(0.99, 400))).epsilon(1e-14));
  CHECK(dial::rl::cost_budget_epsilon(5.0, 0.99, 400) == Approx(0.050914).epsilon(1e-4));
  CHECK(dial::rl::cost_budget_epsilon(0.5, 0.99, 400) == Approx(0.0050914).epsilon(1e-4));  // the paper's 0.005
  CHECK_THROWS_AS(dial::rl::cost_budget_epsilon(-1.0, 0.99, 400), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::rl::cost_budget_epsilon(1.0, 0.99, 0), dial::InvalidArgument);

  // Normalised discounted cost: A (terminated, 3 steps, T = 4) and B (truncated at 2 < T) are normalised with
  // T = 4, C (cut) with its own length 2. gamma = 0.5: weight sums 1 + .5 + .25 + .125 = 1.875 and 1.5.
  const RolloutBuffer b = three_trajectories();
  const Vector costs = vec({1, 0, 1, 0, 1, 1, 1});
  const double a = (1 + 0.25) / 1.875, bb = 0.5 / 1.875, c = 1.5 / 1.5;
  CHECK(dial::rl::normalized_discounted_cost(b, costs, 0.5, 4) == Approx((a + bb + c) / 3).epsilon(1e-14));
  // A constant per-step cost p gives p on a full-length trajectory.
  RolloutBuffer full(1, 1, 1, 8);
  for (int t = 0; t < 4; ++t) push(full, t, t + 1, false, t == 3);
  CHECK(dial::rl::normalized_discounted_cost(full, Vector::Constant(4, 0.3), 0.9, 4) == Approx(0.3).epsilon(1e-14));
  // A complete trajectory longer than T is normalised with its own length (max(T, L)): still p, not p ws(6)/ws(4).
  RolloutBuffer longer(1, 1, 1, 8);
  for (int t = 0; t < 6; ++t) push(longer, t, t + 1, false, t == 5);
  CHECK(dial::rl::normalized_discounted_cost(longer, Vector::Constant(6, 0.3), 0.9, 4) == Approx(0.3).epsilon(1e-14));
  // gamma = 1: the weight sum of n steps is n (its geometric form is 0/0), and epsilon = d / T.
  CHECK(dial::rl::normalized_discounted_cost(longer, Vector::Constant(6, 0.3), 1.0, 4) == Approx(0.3).epsilon(1e-14));
  CHECK(dial::rl::normalized_discounted_cost(b, costs, 1.0, 4) ==
        Approx((2.0 / 4 + 1.0 / 4 + 2.0 / 2) / 3).epsilon(1e-14));
  CHECK(dial::rl::cost_budget_epsilon(5.0, 1.0, 400) == Approx(5.0 / 400).epsilon(1e-15));

  dial::rl::SafetyWeight w({1.0, 1e-3, 10.0}, 0.05);
  CHECK(w.kappa() == 1.0);
  CHECK(w.damped() == 1.0);
  // Over budget by 0.15: kappa = 1 + 1e-3 * 0.15, kappa~ = kappa + 10 * 0.15.
  CHECK(w.update(0.2) == Approx(1.00015 + 1.5).epsilon(1e-14));
  CHECK(w.kappa() == Approx(1.00015).epsilon(1e-14));
  CHECK(w.violation() == Approx(0.15).epsilon(1e-14));
  // Under budget by 0.05: kappa~ = 1.00015 - 5e-5 - 0.5.
  CHECK(w.update(0.0) == Approx(1.0001 - 0.5).epsilon(1e-12));
  // Far under budget with a large damping: kappa~ floors at 0, kappa too with a large rate.
  dial::rl::SafetyWeight fast({0.01, 1.0, 100.0}, 0.5);
  CHECK(fast.update(0.0) == 0.0);
  CHECK(fast.kappa() == 0.0);
  CHECK_THROWS_AS(dial::rl::SafetyWeight({-1.0}, 0.1), dial::InvalidArgument);
  CHECK_THROWS_AS(w.update(std::nan("")), dial::InvalidArgument);
}

TEST_CASE("lagrange: an update that would overflow raises NumericalError and changes nothing", "[rl]") {
  // kappa~ = kappa + 10 (x - 0.05): the largest finite input (found by bisection on the doubles) and the next.
  const double largest = 0x1.998f1d838b952p+1020, too_large = std::nextafter(largest, HUGE_VAL);
  dial::rl::SafetyWeight edge({1.0, 1e-3, 10.0}, 0.05);
  CHECK(std::isfinite(edge.update(largest)));
  CHECK(edge.damped() == std::nextafter(std::numeric_limits<double>::max(), 0.0));  // one ulp below DBL_MAX
  dial::rl::SafetyWeight w({1.0, 1e-3, 10.0}, 0.05), twin({1.0, 1e-3, 10.0}, 0.05);
  w.update(0.2);
  twin.update(0.2);
  const double kappa = w.kappa(), damped = w.damped(), violation = w.violation();
  CHECK_THROWS_AS(w.update(too_large), dial::NumericalError);
  CHECK_THROWS_WITH(w.update(too_large), Catch::Contains("1.7975133835239634e+307"));
  CHECK_THROWS_AS(w.update(1e308), dial::NumericalError);  // gave kappa~ = inf before
  CHECK(w.kappa() == kappa);
  CHECK(w.damped() == damped);
  CHECK(w.violation() == violation);
  CHECK(w.update(0.1) == twin.update(0.1));  // nothing lost: the learner goes on as if the bad input never came
  CHECK(w.kappa() == twin.kappa());
  // kappa itself overflowing (a large kappa and rate), and J_kappa = x - epsilon overflowing.
  dial::rl::SafetyWeight big({1e300, 1.0, 0.0}, 0.0);
  CHECK(std::isfinite(big.update(1.7976931248623157e+308)));
  dial::rl::SafetyWeight big2({1e300, 1.0, 0.0}, 0.0);
  CHECK_THROWS_AS(big2.update(1.7976931248623159e+308), dial::NumericalError);
  CHECK(big2.kappa() == 1e300);
  dial::rl::SafetyWeight wide({1.0, 1e-3, 10.0}, 1e308);
  CHECK_THROWS_AS(wide.update(-std::numeric_limits<double>::max()), dial::NumericalError);
  CHECK(wide.violation() == 0.0);
  // Far under budget: 10 (x - 0.05) = -inf floors kappa~ at 0, a finite result (as before).
  dial::rl::SafetyWeight low({1.0, 1e-3, 10.0}, 0.05);
  CHECK(low.update(-1e308) == 0.0);
  CHECK(low.kappa() == 0.0);
}

namespace {
/// Checks `coef`, the surrogate's derivative w.r.t. log pi at `logp`, against central differences of
/// `surrogate(logp', coef', clipped')` row by row, skipping the rows within 1e-4 of a clip boundary (the
/// derivative jumps there). Returns the number of rows checked.
template <class Surrogate>
Index check_surrogate_derivative(const Surrogate& surrogate, const Vector& logp, const Vector& logp_old,
                                 const Vector& coef, double clip) {
  Vector scratch(logp.size());
  Index dummy = 0, checked = 0;
  for (Index i = 0; i < logp.size(); ++i) {
    const double r = std::exp(logp(i) - logp_old(i));
    if (std::abs(r - (1 + clip)) < 1e-4 || std::abs(r - (1 - clip)) < 1e-4) continue;
    Vector plus = logp, minus = logp;
    plus(i) += 1e-6;
    minus(i) -= 1e-6;
    const double fd = (surrogate(plus, scratch, dummy) - surrogate(minus, scratch, dummy)) / 2e-6;
    CHECK(coef(i) == Approx(fd).margin(1e-7));
    ++checked;
  }
  return checked;
}
}  // namespace

TEST_CASE("ppo surrogate: derivative w.r.t. log pi matches central differences, clipping and kappa~", "[rl]") {
  Generator gen(4);
  const Index n = 40;
  Vector logp_old(n), logp(n), ar(n), ac(n);
  for (Index i = 0; i < n; ++i) {
    logp_old(i) = gen.normal();
    logp(i) = logp_old(i) + 0.5 * gen.normal();
    ar(i) = gen.normal();
    ac(i) = gen.normal();
  }
  const double clip = 0.2, kappa = 1.7;
  auto surrogate = [&](const Vector& lp, Vector& coef, Index& clipped) {
    const Vector ratio = (lp - logp_old).array().exp().matrix();
    return dial::rl::ppo_lagrangian_surrogate<double>(ratio, ar, ac, kappa, clip, coef, clipped);
  };
  Vector coef(n);
  Index clipped = 0;
  const double total = surrogate(logp, coef, clipped);
  CHECK(clipped > 0);
  CHECK(clipped < n);
  CHECK(check_surrogate_derivative(surrogate, logp, logp_old, coef, clip) > n / 2);
  // The closed form of the total, written independently.
  double expected = 0.0;
  for (Index i = 0; i < n; ++i) {
    const double r = std::exp(logp(i) - logp_old(i));
    expected += (std::min(r * ar(i), std::clamp(r, 1 - clip, 1 + clip) * ar(i)) - kappa * r * ac(i)) / (1 + kappa);
  }
  CHECK(total == Approx(expected).epsilon(1e-12));
  // A clipped row keeps only the (unclipped) cost part: ratio 1.5, A_r > 0.
  Vector r1 = vec({1.5}), a1 = vec({2.0}), c1 = vec({0.4}), out(1);
  Index cl = 0;
  dial::rl::ppo_lagrangian_surrogate<double>(r1, a1, c1, 1.0, 0.2, out, cl);
  CHECK(cl == 1);
  CHECK(out(0) == Approx(-1.0 * 1.5 * 0.4 / 2.0));
}

TEST_CASE("ppo surrogate with the cost term clipped: one clipped advantage, derivative by central differences",
          "[rl]") {
  Generator gen(14);
  const Index n = 40;
  Vector logp_old(n), logp(n), ar(n), ac(n);
  for (Index i = 0; i < n; ++i) {
    logp_old(i) = gen.normal();
    logp(i) = logp_old(i) + 0.5 * gen.normal();
    ar(i) = gen.normal();
    ac(i) = 3.0 * gen.normal();  // cost advantages are centred, not scaled: larger than the reward's
  }
  const double clip = 0.2, kappa = 1.7;
  auto surrogate = [&](const Vector& lp, Vector& coef, Index& clipped) {
    const Vector ratio = (lp - logp_old).array().exp().matrix();
    return dial::rl::ppo_lagrangian_surrogate<double>(ratio, ar, ac, kappa, clip, coef, clipped, true);
  };
  Vector coef(n);
  Index clipped = 0;
  const double total = surrogate(logp, coef, clipped);
  CHECK(clipped > 0);
  CHECK(clipped < n);
  CHECK(check_surrogate_derivative(surrogate, logp, logp_old, coef, clip) > n / 2);
  double expected = 0.0;
  Index expected_clipped = 0;
  for (Index i = 0; i < n; ++i) {
    const double r = std::exp(logp(i) - logp_old(i));
    const double a = (ar(i) - kappa * ac(i)) / (1 + kappa);
    expected += std::min(r * a, std::clamp(r, 1 - clip, 1 + clip) * a);
    if (std::clamp(r, 1 - clip, 1 + clip) * a < r * a) ++expected_clipped;
  }
  CHECK(total == Approx(expected).epsilon(1e-12));
  CHECK(clipped == expected_clipped);
  // The row the unclipped form lets through: ratio 1.5, A_r > 0 but a large cost advantage, so the combined
  // advantage is negative and the min keeps ratio A (the policy is pulled back), while at ratio 0.5 the clip
  // holds it: a zero derivative, where the unclipped cost term would keep pushing the ratio down.
  Vector r2 = vec({1.5, 0.5}), a2 = vec({2.0, 2.0}), c2 = vec({4.0, 4.0}), out2(2), unclipped_out(2);
  Index cl2 = 0, cl_unclipped = 0;
  dial::rl::ppo_lagrangian_surrogate<double>(r2, a2, c2, 1.0, 0.2, out2, cl2, true);
  dial::rl::ppo_lagrangian_surrogate<double>(r2, a2, c2, 1.0, 0.2, unclipped_out, cl_unclipped);
  CHECK(cl2 == 1);
  CHECK(out2(0) == Approx(1.5 * (2.0 - 4.0) / 2.0));
  CHECK(out2(1) == 0.0);
  CHECK(unclipped_out(1) == Approx((0.5 * 2.0 - 0.5 * 4.0) / 2.0));
  // kappa~ = 0: both forms are the reward's clipped surrogate.
  Vector both(2), reward_only(2);
  Index c_both = 0, c_reward = 0;
  const double s_both = dial::rl::ppo_lagrangian_surrogate<double>(r2, a2, c2, 0.0, 0.2, both, c_both, true);
  const double s_reward = dial::rl::ppo_lagrangian_surrogate<double>(r2, a2, c2, 0.0, 0.2, reward_only, c_reward);
  CHECK(s_both == s_reward);
  CHECK(both == reward_only);
  CHECK(c_both == c_reward);
}

TEST_CASE("observation normalizer: running moments equal the batch moments", "[rl]") {
  Generator gen(6);
  dial::Matrix all(300, 2);
  for (Index i = 0; i < 300; ++i) {
    all(i, 0) = gen.normal(3.0, 2.0);
    all(i, 1) = gen.uniform(-1.0, 5.0);
  }
  dial::rl::ObservationNormalizer norm(2);
  norm.update(all.topRows(17));
  norm.update(all.middleRows(17, 200));
  norm.update(all.bottomRows(83));
  const Vector mean = all.colwise().mean().transpose();
  CHECK((norm.mean() - mean).cwiseAbs().maxCoeff() < 1e-12);
  for (Index j = 0; j < 2; ++j) {
    const double var = (all.col(j).array() - mean(j)).square().mean();
    CHECK(norm.stddev()(j) == Approx(std::sqrt(var + 1e-8)).epsilon(1e-12));
  }
}

TEST_CASE("collector: copies fill contiguous blocks, episodes continue across calls, bit-identical by seed", "[rl]") {
  Generator init(1);
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {8};
  dial::nn::GaussianPolicy<double> policy(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), init, pc);
  dial_test::PointEnv env;
  env.horizon = 7;
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 3, 42);
  RolloutBuffer buffer(1, 1, 1, 64);
  collector.collect(policy, 20, buffer);  // 7 + 7 + 6 rows
  REQUIRE(buffer.size() == 20);
  // Copy 0: one full episode (truncated at 7); copy 1 likewise; copy 2: 6 steps, cut.
  REQUIRE(buffer.trajectory_count() == 3);
  CHECK(buffer.trajectory(0).length == 7);
  CHECK(buffer.trajectory(0).complete);
  CHECK(buffer.truncated(6));
  CHECK(buffer.trajectory(2).length == 6);
  CHECK_FALSE(buffer.trajectory(2).complete);
  REQUIRE(collector.finished_episodes().size() == 2);
  double sum = 0.0;
  for (Index t = 0; t < 7; ++t) sum += buffer.rewards()(t);
  CHECK(collector.finished_episodes()[0].reward_return == Approx(sum).epsilon(1e-14));
  CHECK(collector.finished_episodes()[0].length == 7);
  // The next observation of a row is the observation of the next row inside a trajectory.
  for (Index t = 0; t < 6; ++t) CHECK(buffer.next_observations()(t, 0) == buffer.observations()(t + 1, 0));

  // Second call: copy 2 continues its episode (1 more step finishes it at 7).
  buffer.clear();
  collector.collect(policy, 3, buffer);
  CHECK(buffer.trajectory_count() == 3);
  CHECK(buffer.trajectory(2).length == 1);
  CHECK(buffer.truncated(2));
  CHECK(collector.total_steps() == 23);

  // Same seed, same policy: bit-identical buffers. Another seed: different.
  dial::rl::RolloutCollector<dial_test::PointEnv> c1(env, 3, 42), c2(env, 3, 42), c3(env, 3, 43);
  RolloutBuffer b1(1, 1, 1, 64), b2(1, 1, 1, 64), b3(1, 1, 1, 64);
  c1.collect(policy, 30, b1);
  c2.collect(policy, 30, b2);
  c3.collect(policy, 30, b3);
  CHECK(b1.observations() == b2.observations());
  CHECK(b1.actions() == b2.actions());
  CHECK(b1.actions() != b3.actions());

  RolloutBuffer wrong(2, 1, 1, 8);
  CHECK_THROWS_AS(collector.collect(policy, 5, wrong), dial::DimensionError);
  CHECK_THROWS_AS(dial::rl::RolloutCollector<dial_test::PointEnv>(env, 0, 1), dial::InvalidArgument);
}

TEST_CASE("evaluate_policy: metrics::evaluate with a policy and a seed, returns match a manual rollout", "[rl]") {
  Generator init(2);
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {8};
  dial::nn::GaussianPolicy<double> policy(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), init, pc);
  dial_test::PointEnv env;
  env.unsafe_above = -0.5;
  const auto s1 = dial::rl::evaluate_policy(env, policy, 5, 9, false);
  const auto s2 = dial::rl::evaluate_policy(env, policy, 5, 9, false);
  const auto s3 = dial::rl::evaluate_policy(env, policy, 5, 10, false);
  REQUIRE(s1.size() == 5);
  REQUIRE(s3.size() == 5);
  for (std::size_t e = 0; e < 5; ++e) {
    CHECK(s1[e].reward_return == s2[e].reward_return);
    CHECK(s1[e].cost_return == s2[e].cost_return);
  }
  CHECK(s1[0].reward_return != s3[0].reward_return);
  // Same as metrics::evaluate with the sampling action function on Generator(9).
  Generator gm(9);
  const auto m = dial::metrics::evaluate(env, dial::metrics::stochastic_actions(policy, gm), gm, 5);
  for (std::size_t e = 0; e < 5; ++e) CHECK(m[e].reward_return == s1[e].reward_return);
  // Both episodes by hand with the deterministic policy: resets drawn in sequence from Generator(9).
  const auto det = dial::rl::evaluate_policy(env, policy, 2, 9, true);
  REQUIRE(det.size() == 2);
  Generator g(9);
  dial_test::PointEnv e = env;
  for (std::size_t episode = 0; episode < 2; ++episode) {
    auto obs = e.reset(g);
    Vector a(1);
    double ret = 0.0, cost = 0.0;
    Index length = 0;
    for (Index t = 0; t < env.horizon; ++t) {
      policy.act_deterministic(obs, a);
      const auto st = e.step(dial_test::PointEnv::Action(a));
      ret += st.reward;
      cost += st.cost(0);
      ++length;
      obs = st.observation;
      if (st.done()) break;
    }
    CHECK(det[episode].reward_return == Approx(ret).epsilon(1e-14));
    CHECK(det[episode].cost_return(0) == Approx(cost).epsilon(1e-14));
    CHECK(det[episode].length == length);
  }
  const auto summary = dial::metrics::summarize(det, 0.0, env.horizon);
  CHECK(summary.episodes == 2);
  CHECK(summary.reward_return.mean == Approx(0.5 * (det[0].reward_return + det[1].reward_return)));
}

TEST_CASE("rl: non-finite signals, bad configurations and surrogate arguments raise dial errors", "[rl]") {
  const double nan = std::nan(""), inf = std::numeric_limits<double>::infinity();
  const RolloutBuffer b = three_trajectories();
  Vector r = Vector::Zero(7), v = Vector::Zero(7), bs = Vector::Zero(3), adv(7), ret(7);
  r(4) = nan;
  CHECK_THROWS_WITH(dial::rl::compute_gae(b, r, v, bs, 0.99, 0.95, adv, ret),
                    Catch::Contains("rewards entry 4") && Catch::Contains("nan"));
  r(4) = 0.0;
  bs(1) = inf;  // trajectory B was truncated: its bootstrap value is used
  CHECK_THROWS_WITH(dial::rl::compute_gae(b, r, v, bs, 0.99, 0.95, adv, ret),
                    Catch::Contains("bootstrap value of trajectory 1"));
  bs(1) = 0.0;
  bs(0) = nan;  // trajectory A terminated: its bootstrap value is never read
  dial::rl::compute_gae(b, r, v, bs, 0.99, 0.95, adv, ret);
  CHECK(adv.allFinite());
  Vector c = Vector::Zero(7);
  c(6) = nan;
  CHECK_THROWS_WITH(dial::rl::normalized_discounted_cost(b, c, 0.99, 10), Catch::Contains("entry 6"));

  dial::rl::SafetyWeightConfig sw;
  sw.learning_rate = 0.0;
  CHECK_THROWS_AS(sw.validate(), dial::InvalidArgument);

  dial::rl::PpoLagrangianConfig pc;
  pc.max_grad_norm = nan;
  CHECK_THROWS_WITH(pc.validate(), Catch::Contains("max_grad_norm"));
  pc = {};
  pc.clip = 1.0;
  CHECK_THROWS_WITH(pc.validate(), Catch::Contains("clip"));
  pc.clip = 0.2;
  pc.validate();

  Vector ratio = Vector::Ones(4), ar = Vector::Ones(1), ac = Vector::Ones(1), coef(1);
  Index clipped = 0;
  CHECK_THROWS_AS(dial::rl::ppo_lagrangian_surrogate<double>(ratio, ar, ac, 0.0, 0.2, coef, clipped),
                  dial::DimensionError);
  ratio = Vector::Ones(1);
  CHECK_THROWS_AS(dial::rl::ppo_lagrangian_surrogate<double>(ratio, ar, ac, 0.0, -0.5, coef, clipped),
                  dial::InvalidArgument);
  CHECK_THROWS_AS(dial::rl::ppo_lagrangian_surrogate<double>(ratio, ar, ac, -1.0, 0.2, coef, clipped),
                  dial::InvalidArgument);

  CHECK_THROWS_AS(dial::rl::ObservationNormalizer(-1), dial::InvalidArgument);
  dial::rl::ObservationNormalizer norm(1);
  dial::Matrix rows(2, 1);
  rows << 1.0, nan;
  CHECK_THROWS_WITH(norm.update(rows), Catch::Contains("nan"));
  rows << 1e200, -1e200;  // the variance overflows
  CHECK_THROWS_AS(norm.update(rows), dial::NumericalError);
  CHECK(norm.count() == 0.0);
  CHECK(norm.mean()(0) == 0.0);
}

TEST_CASE("ppo-lagrangian: a rejected batch leaves the learner usable, empty batches are refused", "[rl]") {
  dial::rl::PpoLagrangianConfig cfg;
  cfg.epochs = 2;
  cfg.minibatch_size = 4;
  cfg.horizon = 20;
  auto ppo = small_ppo(cfg, 1);
  dial::rl::PpoUpdateStats stats;
  RolloutBuffer empty(1, 1, 1, 8);
  CHECK_THROWS_AS(ppo.run_epochs(empty, 0.0, nullptr, stats), dial::InvalidArgument);

  // Observations the normaliser cannot take (1e200 overflows its statistics) are refused by the update; a NaN one
  // no longer reaches it, as the buffer refuses it at push.
  {
    RolloutBuffer b(1, 1, 1, 8);
    push(b, 1e200, 0.0, false, false);
    push(b, -1e200, 0.0, false, true);
    const Vector z = Vector::Zero(2);
    CHECK_THROWS_AS(ppo.update(b, z, z), dial::Error);
    CHECK(ppo.observation_normalizer().count() == 0.0);
    RolloutBuffer c(1, 1, 1, 8);
    CHECK_THROWS_AS(push(c, std::nan(""), 0.0, false, false), dial::InvalidArgument);
    CHECK(c.size() == 0);
  }
  const RolloutBuffer good = three_trajectories();
  const Vector z = Vector::Zero(7);
  const auto st = ppo.update(good, z, z);
  CHECK(std::isfinite(st.approx_kl));
  CHECK(ppo.observation_normalizer().count() == 7.0);
}

TEST_CASE("ppo-lagrangian: reward advantages are normalised with the sample std, the entropy bonus ascends", "[rl]") {
  const RolloutBuffer buffer = three_trajectories();
  {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.horizon = 4;
    auto ppo = small_ppo(cfg, 3);
    (void)ppo.prepare(buffer, vec({1, -2, 0.5, 3, 0, 1, -1}), Vector::Zero(7));
    const Vector& a = ppo.reward_advantages();
    CHECK(std::abs(a.mean()) < 1e-12);
    CHECK(a.squaredNorm() / 6.0 == Approx(1.0).epsilon(1e-6));  // (A - mean) / sd, sd over n - 1 = 6
  }
  // No reward and no cost (the Monte-Carlo cost-to-go of zero costs is zero): the only objective is beta H of
  // the action distribution, so one update must raise the policy's entropy (a flipped sign lowers it).
  dial::rl::PpoLagrangianConfig cfg;
  cfg.horizon = 4;
  cfg.use_reward_advantages = false;
  cfg.use_cost_critic = false;
  cfg.entropy_coef = 0.1;
  cfg.epochs = 3;
  cfg.minibatch_size = 7;
  cfg.target_kl = 0.0;
  auto ppo = small_ppo(cfg, 3);
  const double before = ppo.policy().entropy();
  (void)ppo.update(buffer, Vector::Zero(7), Vector::Zero(7));
  CHECK(ppo.cost_advantages().isZero(0.0));
  CHECK(ppo.policy().entropy() > before + 1e-6);
}

TEST_CASE("ppo-lagrangian: normalize_cost_advantages standardises the centred cost advantages, kappa's input unchanged",
          "[rl]") {
  const RolloutBuffer buffer = three_trajectories();
  const Vector rewards = vec({1, -2, 0.5, 3, 0, 1, -1}), costs = vec({0, 1, 0.5, 0, 1, 1, 0.25});
  auto prepared = [&](bool normalize) {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.horizon = 4;
    cfg.normalize_cost_advantages = normalize;
    auto ppo = small_ppo(cfg, 3);  // the same seed: the same critics, so the same raw advantages
    const double expected_cost = ppo.prepare(buffer, rewards, costs);
    return std::pair{expected_cost, Vector(ppo.cost_advantages())};
  };
  const auto [cost_centred, centred] = prepared(false);
  const auto [cost_normalized, normalized] = prepared(true);
  CHECK(cost_normalized == cost_centred);  // the safety weight sees the batch's cost, not the advantages
  CHECK(std::abs(centred.mean()) < 1e-12);
  const double sd = std::sqrt(centred.squaredNorm() / 6.0);  // sample std over n - 1 = 6
  REQUIRE(std::abs(sd - 1.0) > 1e-3);                          // otherwise the check below could not fail
  for (Index t = 0; t < 7; ++t) CHECK(normalized(t) == Approx(centred(t) / (sd + 1e-8)).epsilon(1e-12));
  CHECK(std::abs(normalized.mean()) < 1e-12);
  CHECK(normalized.squaredNorm() / 6.0 == Approx(1.0).epsilon(1e-6));
}

TEST_CASE("ppo-lagrangian: a minibatch larger than the batch is the whole batch, without allocating its size",
          "[rl]") {
  auto make = [](Index minibatch) {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.epochs = 2;
    cfg.minibatch_size = minibatch;
    cfg.horizon = 40;
    cfg.target_kl = 0.0;
    dial::nn::GaussianPolicyConfig pc;
    pc.hidden = {8};
    dial::nn::ValueFunctionConfig vc;
    vc.hidden = {8};
    return dial::rl::PpoLagrangian<float>(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), cfg, 7, pc, vc);
  };
  auto reference = make(1000);
  dial_test::PointEnv env;
  env.unsafe_above = -0.5;  // some cost
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 1, 3);
  RolloutBuffer buffer(1, 1, 1, 200);
  collector.collect(reference.policy(), 200, buffer);
  REQUIRE(buffer.size() == 200);
  const Vector costs = buffer.costs().col(0);
  // 2^40 rows raised std::bad_alloc at construction; 5000 exceeds the rows sized at construction (4096).
  for (const Index minibatch : {Index(1) << 40, Index(5000), std::numeric_limits<Index>::max(), Index(200)}) {
    auto reference_copy = make(1000);
    auto big = make(minibatch);
    for (int update = 0; update < 2; ++update) {
      const auto a = reference_copy.update(buffer, buffer.rewards(), costs);
      const auto b = big.update(buffer, buffer.rewards(), costs);
      CHECK(a.minibatches == 2);
      CHECK(b.minibatches == a.minibatches);
      CHECK(b.policy_objective == a.policy_objective);
      CHECK(b.reward_value_loss == a.reward_value_loss);
      CHECK(b.cost_value_loss == a.cost_value_loss);
      CHECK(b.approx_kl == a.approx_kl);
    }
    CHECK(big.policy().parameters() == reference_copy.policy().parameters());
    CHECK(big.reward_critic().parameters() == reference_copy.reward_critic().parameters());
    CHECK(big.cost_critic().parameters() == reference_copy.cost_critic().parameters());
  }
}

TEST_CASE("ppo-lagrangian: a prediction_batch larger than the batch predicts it in one chunk, without allocating "
          "its size", "[rl]") {
  // The prediction workspaces were sized for prediction_batch rows at construction: 2^40 raised std::bad_alloc.
  auto make = [](Index prediction_batch) {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.epochs = 1;
    cfg.horizon = 40;
    cfg.prediction_batch = prediction_batch;
    dial::nn::GaussianPolicyConfig pc;
    pc.hidden = {8};
    dial::nn::ValueFunctionConfig vc;
    vc.hidden = {8};
    return dial::rl::PpoLagrangian<float>(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), cfg, 7, pc, vc);
  };
  auto reference = make(256);  // the default: one chunk of the 200 rows
  dial_test::PointEnv env;
  env.unsafe_above = -0.5;
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 1, 3);
  RolloutBuffer buffer(1, 1, 1, 200);
  collector.collect(reference.policy(), 200, buffer);
  const Vector costs = buffer.costs().col(0);
  for (const Index prediction_batch : {Index(1) << 40, std::numeric_limits<Index>::max(), Index(5000)}) {
    auto reference_copy = make(256);
    auto big = make(prediction_batch);
    reference_copy.prepare(buffer, buffer.rewards(), costs);
    big.prepare(buffer, buffer.rewards(), costs);
    CHECK(big.reward_returns() == reference_copy.reward_returns());
    CHECK(big.cost_returns() == reference_copy.cost_returns());
    CHECK(big.old_log_probs() == reference_copy.old_log_probs());
  }
}

namespace {
// PointEnv with dynamic-size observation and action types (allowed by the Environment concept); counts the
// allocations made inside reset() and step().
long g_env_allocations = 0;
struct DynamicPointEnv {
  using Observation = Eigen::VectorXd;
  using Action = Eigen::VectorXd;
  dial_test::PointEnv inner;
  Index observation_dim() const { return 1; }
  Index action_dim() const { return 1; }
  Vector action_low() const { return inner.action_low(); }
  Vector action_high() const { return inner.action_high(); }
  Index max_episode_steps() const { return inner.max_episode_steps(); }
  Index constraint_count() const { return inner.constraint_count(); }
  Observation reset(Generator& gen) {
    const long start = dial_test::allocations();
    Observation o = inner.reset(gen);
    g_env_allocations += dial_test::allocations() - start;
    return o;
  }
  dial::Step<Observation> step(const Action& a) {
    const long start = dial_test::allocations();
    const auto s = inner.step(dial_test::PointEnv::Action(a));
    dial::Step<Observation> out;
    out.observation = s.observation;
    out.reward = s.reward;
    out.cost = s.cost;
    out.terminated = s.terminated;
    out.truncated = s.truncated;
    g_env_allocations += dial_test::allocations() - start;
    return out;
  }
};
}  // namespace

TEST_CASE("collector: overflowing step counts are refused, a dynamic Action is not reallocated per step", "[rl]") {
  Generator init(1);
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {4};
  dial::nn::GaussianPolicy<double> policy(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), init, pc);
  dial_test::PointEnv env;
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 1, 1);
  RolloutBuffer buffer(1, 1, 1, 8);
  CHECK_THROWS_AS(collector.collect(policy, Index(1) << 60, buffer), dial::InvalidArgument);
  push(buffer, 0.0, 0.0, false, false);
  CHECK_THROWS_AS(collector.collect(policy, std::numeric_limits<Index>::max(), buffer), dial::InvalidArgument);
  CHECK(buffer.size() == 1);

  // Dynamic-size types give the same rollout, and collect() allocates nothing outside the environment: the
  // environment gets a reused Action (a fresh VectorXd per step before).
  dial::rl::RolloutCollector<DynamicPointEnv> dynamic(DynamicPointEnv{}, 1, 7);
  dial::rl::RolloutCollector<dial_test::PointEnv> fixed(env, 1, 7);
  RolloutBuffer a(1, 1, 1, 128), f(1, 1, 1, 128);
  dynamic.collect(policy, 50, a);  // sizes the episode records
  fixed.collect(policy, 50, f);
  CHECK(a.observations() == f.observations());
  CHECK(a.actions() == f.actions());
  g_env_allocations = 0;
  const long start = dial_test::allocations();
  dynamic.collect(policy, 50, a);
  const long outside = dial_test::allocations() - start - g_env_allocations;
  if (dial_test::kCountsMalloc) CHECK(outside == 0);
}

namespace {
// PointEnv that returns a non-finite value in one field of one step (or of the reset observation).
struct FaultyPointEnv {
  using Observation = dial_test::PointEnv::Observation;
  using Action = dial_test::PointEnv::Action;
  // throws: step() raises NumericalError; wide_features: three features, which RolloutBuffer::push refuses.
  enum class Field { none, reset_observation, reward, cost, observation, features, throws, wide_features };
  dial_test::PointEnv inner;
  Field field = Field::none;
  Index bad_step = 2;  // 0-based step of the episode that goes wrong
  double bad_value = std::numeric_limits<double>::quiet_NaN();
  Index observation_dim() const { return 1; }
  Index action_dim() const { return 1; }
  Vector action_low() const { return inner.action_low(); }
  Vector action_high() const { return inner.action_high(); }
  Index max_episode_steps() const { return inner.max_episode_steps(); }
  Index constraint_count() const { return inner.constraint_count(); }
  Observation reset(Generator& gen) {
    Observation o = inner.reset(gen);
    if (field == Field::reset_observation) o(0) = bad_value;
    return o;
  }
  dial::Step<Observation> step(const Action& a) {
    const Index t = inner.t;
    auto s = inner.step(a);
    s.features = dial::FeatureVector::Zero(2);
    if (t != bad_step) return s;
    if (field == Field::reward) s.reward = bad_value;
    if (field == Field::cost) s.cost(0) = bad_value;
    if (field == Field::observation) s.observation(0) = bad_value;
    if (field == Field::features) s.features(1) = bad_value;
    if (field == Field::throws) throw dial::NumericalError("FaultyPointEnv: step failed");
    if (field == Field::wide_features) s.features = dial::FeatureVector::Zero(3);
    return s;
  }
};
}  // namespace

TEST_CASE("collector: a non-finite reward, cost, observation, feature or action is refused at the step", "[rl]") {
  Generator init(1);
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {4};
  dial::nn::GaussianPolicy<double> policy(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), init, pc);
  using Field = FaultyPointEnv::Field;
  const double inf = std::numeric_limits<double>::infinity();
  struct Case {
    Field field;
    double value;
    const char* text;
  };
  for (const Case c : {Case{Field::reward, std::nan(""), "reward entry 0 = nan"},
                       Case{Field::cost, inf, "cost entry 0 = inf"},
                       Case{Field::observation, -inf, "next observation entry 0 = -inf"},
                       Case{Field::features, std::nan(""), "features entry 1 = nan"},
                       Case{Field::reset_observation, inf, "reset observation entry 0 = inf"}}) {
    FaultyPointEnv env;
    env.field = c.field;
    env.bad_value = c.value;
    dial::rl::RolloutCollector<FaultyPointEnv> collector(env, 1, 5);
    RolloutBuffer buffer(1, 1, 1, 64, 2);
    const std::string step = c.field == Field::reset_observation ? "episode step 0 " : "episode step 2 ";
    CHECK_THROWS_AS(collector.collect(policy, 10, buffer), dial::NumericalError);
    buffer.clear();
    CHECK_THROWS_WITH(collector.collect(policy, 10, buffer), Catch::Contains(step + "produced " + c.text));
    // Nothing non-finite was stored; the rows before the bad step form a closed trajectory.
    CHECK(buffer.size() == (c.field == Field::reset_observation ? 0 : 2));
    CHECK(buffer.observations().allFinite());
    CHECK(buffer.rewards().allFinite());
    CHECK(buffer.costs().allFinite());
    CHECK(buffer.features().allFinite());
    if (buffer.size() > 0) CHECK(buffer.trajectories().back().begin + buffer.trajectories().back().length == 2);
    // Each failed call ended the copy's episode: the next call resets it (and fails again at the same step
    // above); with the fault gone it collects normally.
    collector.environment(0).field = Field::none;
    buffer.clear();
    collector.collect(policy, 10, buffer);
    CHECK(buffer.size() == 10);
  }
  // An action the policy makes non-finite (NaN parameters) is refused before it reaches the environment.
  auto broken = policy;
  broken.parameters().setConstant(std::nan(""));
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(dial_test::PointEnv{}, 1, 5);
  RolloutBuffer buffer(1, 1, 1, 64);
  CHECK_THROWS_AS(collector.collect(broken, 10, buffer), dial::NumericalError);
  CHECK_THROWS_WITH(collector.collect(broken, 10, buffer), Catch::Contains("episode step 0 produced action entry 0"));
  CHECK(buffer.size() == 0);
}

namespace {
/// FaultyPointEnv that declares its two features (as Intersection declares its nine).
struct FeaturedPointEnv : FaultyPointEnv {
  Index feature_dim() const { return 2; }
};
}  // namespace

TEST_CASE("collector: an exception inside a step ends the copy's episode and cuts its stored rows", "[rl]") {
  Generator init(1);
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {4};
  dial::nn::GaussianPolicy<double> policy(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), init, pc);
  using Field = FaultyPointEnv::Field;
  for (const Field field : {Field::throws, Field::wide_features}) {
    INFO((field == Field::throws ? "env.step throws" : "RolloutBuffer::push throws"));
    FaultyPointEnv env;
    env.field = field;
    dial::rl::RolloutCollector<FaultyPointEnv> collector(env, 1, 5);
    RolloutBuffer buffer(1, 1, 1, 64, 2);
    if (field == Field::throws) {
      CHECK_THROWS_WITH(collector.collect(policy, 10, buffer), Catch::Contains("FaultyPointEnv: step failed"));
    } else {
      CHECK_THROWS_WITH(collector.collect(policy, 10, buffer),
                        Catch::Contains("RolloutBuffer::push features have dimension 3, expected 2"));
    }
    // The two steps before the failing one stay, as a cut (closed) trajectory; nothing of that step is stored.
    CHECK(buffer.size() == 2);
    REQUIRE(buffer.trajectory_count() == 1);
    CHECK(buffer.trajectory(0).length == 2);
    CHECK_FALSE(buffer.trajectory(0).complete);
    CHECK(collector.total_steps() == 2);
    // The next call (fault gone, same buffer) restarts the copy's episode from a reset: every stored row is one
    // step of the environment from its observation under its action, and rows chain within a trajectory.
    collector.environment(0).field = Field::none;
    collector.collect(policy, 10, buffer);
    CHECK(buffer.size() == 12);
    REQUIRE(buffer.trajectory_count() >= 2);
    CHECK(buffer.trajectory(1).begin == 2);
    CHECK(buffer.observations()(2, 0) >= -1.0);  // a reset observation, x ~ U(-1, 0)
    CHECK(buffer.observations()(2, 0) <= 0.0);
    for (Index t = 0; t < buffer.size(); ++t) {
      const double x = buffer.observations()(t, 0), a = std::clamp(buffer.actions()(t, 0), -1.0, 1.0);
      INFO("row " << t);
      CHECK(std::abs(buffer.next_observations()(t, 0) - std::min(2.0, x + 0.2 * a)) <= 1e-12);
    }
    for (const auto& v : buffer.trajectories()) {
      for (Index t = v.begin; t + 1 < v.begin + v.length; ++t) {
        INFO("row " << t);
        CHECK(buffer.next_observations()(t, 0) == buffer.observations()(t + 1, 0));
      }
    }
  }
}

TEST_CASE("collector: an environment's declared feature dimension is checked before any step", "[rl]") {
  Generator init(1);
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {4};
  dial::nn::GaussianPolicy<double> policy(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), init, pc);
  // An environment that declares its features: a buffer of another feature dimension is refused before any
  // step (the environment is neither reset nor stepped).
  dial::rl::RolloutCollector<FeaturedPointEnv> featured(FeaturedPointEnv{}, 1, 5);
  RolloutBuffer no_features(1, 1, 1, 64);
  CHECK_THROWS_AS(featured.collect(policy, 10, no_features), dial::DimensionError);
  CHECK_THROWS_WITH(featured.collect(policy, 10, no_features),
                    Catch::Contains("RolloutBuffer feature dimension") && Catch::Contains("0") &&
                        Catch::Contains("2"));
  CHECK(featured.total_steps() == 0);
  CHECK(featured.environment(0).inner.t == 0);
  CHECK(no_features.size() == 0);
  RolloutBuffer with_features(1, 1, 1, 64, 2);
  featured.collect(policy, 10, with_features);
  CHECK(with_features.size() == 10);
}

TEST_CASE("RolloutBuffer: a capacity needing more than kMaxStorageBytes is refused before allocating", "[rl]") {
  // 2^44 rows of 4 + 4 + 1 + 1 + 1 doubles: about 2^50 bytes (std::bad_alloc from the first matrix before).
  const Index huge = Index(1) << 44;
  CHECK_THROWS_AS(RolloutBuffer(4, 1, 1, huge), dial::InvalidArgument);
  CHECK_THROWS_WITH(RolloutBuffer(4, 1, 1, huge), Catch::Contains("RolloutBuffer capacity 17592186044416") &&
                                                      Catch::Contains("1099511627776 bytes"));
  CHECK_THROWS_AS(RolloutBuffer(4, 1, 1, std::numeric_limits<Index>::max()), dial::InvalidArgument);
  CHECK_THROWS_AS(RolloutBuffer(Index(1) << 62, 1, 1, 2), dial::InvalidArgument);  // the row size overflows
  // The cap is exact: per row 8 bytes per double, two flags and a trajectory view.
  const Index row = static_cast<Index>(8 * (2 * 4 + 1 + 1 + 1) + 2 + sizeof(RolloutBuffer::View));
  const Index rows = RolloutBuffer::kMaxStorageBytes / row;
  CHECK(RolloutBuffer::storage_fits(4, 1, 1, rows));
  CHECK_FALSE(RolloutBuffer::storage_fits(4, 1, 1, rows + 1));
  CHECK(dial::rl::RolloutCollector<dial_test::PointEnv>::kMaxCollectBytes == RolloutBuffer::kMaxStorageBytes);
  // configure and reserve of a used buffer refuse it and leave the buffer as it was.
  RolloutBuffer b = three_trajectories();
  const Index size = b.size(), capacity = b.capacity(), count = b.trajectory_count();
  CHECK_THROWS_WITH(b.configure(4, 1, 1, huge), Catch::Contains("capacity 17592186044416"));
  CHECK_THROWS_WITH(b.reserve(huge), Catch::Contains("capacity 17592186044416"));
  CHECK(b.size() == size);
  CHECK(b.capacity() == capacity);
  CHECK(b.trajectory_count() == count);
  CHECK(b.observation_dim() == 1);
  push(b, 5, 6, true, false);
  CHECK(b.size() == size + 1);
  CHECK(b.observations()(size, 0) == 5.0);
}

TEST_CASE("RolloutBuffer: push grows up to kMaxStorageBytes, not past it", "[rl]") {
  // Doubling while it fits; then the largest capacity that fits, so no row below the cap is refused (doubling
  // alone stopped at up to half the cap); capacity + 1 once the cap is reached (grow then throws).
  const Index row = static_cast<Index>(8 * (2 * 4 + 1 + 1 + 1) + 2 + sizeof(RolloutBuffer::View));
  const Index rows = RolloutBuffer::kMaxStorageBytes / row;  // the most that fit
  CHECK(RolloutBuffer::grown_capacity(4, 1, 1, 0) == 1024);
  CHECK(RolloutBuffer::grown_capacity(4, 1, 1, 1024) == 2048);
  CHECK(RolloutBuffer::grown_capacity(4, 1, 1, rows / 2) == 2 * (rows / 2));
  CHECK(RolloutBuffer::grown_capacity(4, 1, 1, rows / 2 + 1) == rows);
  CHECK(RolloutBuffer::grown_capacity(4, 1, 1, rows - 1) == rows);
  CHECK(RolloutBuffer::grown_capacity(4, 1, 1, rows) == rows + 1);
  CHECK_FALSE(RolloutBuffer::storage_fits(4, 1, 1, rows + 1));
  // Rows of 2^39 bytes and more: one fits, 1024 do not.
  const Index wide = Index(1) << 35;
  CHECK(RolloutBuffer::storage_fits(wide, 1, 1, 1));
  CHECK_FALSE(RolloutBuffer::storage_fits(wide, 1, 1, 2));
  CHECK(RolloutBuffer::grown_capacity(wide, 1, 1, 0) == 1);
  CHECK(RolloutBuffer::grown_capacity(wide, 1, 1, 1) == 2);
  // Out-of-range arguments: no overflow.
  const Index max = std::numeric_limits<Index>::max();
  CHECK(RolloutBuffer::grown_capacity(4, 1, 1, max) == max);
  CHECK(RolloutBuffer::grown_capacity(4, 1, 1, max / 2 + 1) == max / 2 + 2);
  CHECK(RolloutBuffer::grown_capacity(4, 1, 1, -5) == 1024);
  // The usual case is unchanged: a default buffer pushed past 1024 rows holds 2048.
  RolloutBuffer b(1, 1, 1, 0);
  for (int t = 0; t < 1025; ++t) push(b, t, 0.0, false, false);
  CHECK(b.capacity() == 2048);
  CHECK(b.size() == 1025);
}

TEST_CASE("ppo-lagrangian: the log-pi term is a minibatch mean, weighed against the entropy bonus", "[rl]") {
  // Adam's step has the sign of each gradient coordinate, so the scale of the log-pi term shows only against the
  // entropy bonus, which is not divided by the rows. On the std parameter rho the objective
  //   (1/rows) sum_t c_t log pi_t + beta H   has   d/d sigma = ((1/rows) sum_t c_t (z_t^2 - 1) + beta) / sigma,
  // with z_t = (a_t - mu_t) / sigma. With a constant c_t = c and m = mean_t (z_t^2 - 1), the bracket is c m + beta:
  // c = -beta / (2 m) gives +beta / 2 (sigma, hence the entropy, grows), while a sum instead of the mean gives
  // beta (1 - rows / 2) < 0; c = -2 beta / m gives -beta (it shrinks), while dividing by rows twice gives
  // beta (1 - 2 / rows) > 0. The critics' 1/rows cannot be seen this way (their loss has no second term).
  dial::rl::PpoLagrangianConfig cfg;
  cfg.horizon = 4;
  cfg.use_reward_advantages = false;  // no surrogate: the extra coefficients and the bonus are the objective
  cfg.use_cost_critic = false;
  cfg.entropy_coef = 0.1;
  cfg.epochs = 1;
  cfg.minibatch_size = 7;  // the whole batch, one step
  cfg.target_kl = 0.0;
  const RolloutBuffer buffer = three_trajectories();
  const Index rows = buffer.size();
  REQUIRE(rows == 7);
  auto entropy_change = [&](double c_times_m_over_beta) {
    auto ppo = small_ppo(cfg, 11);
    (void)ppo.prepare(buffer, Vector::Zero(rows), Vector::Zero(rows));  // sets the input normalisation
    const auto& policy = ppo.policy();
    const double sigma = static_cast<double>(policy.stddev(0));
    double m = 0.0;
    Vector mu(1);
    for (Index t = 0; t < rows; ++t) {
      policy.act_deterministic(buffer.observations().row(t).transpose(), mu);
      const double z = (buffer.actions()(t, 0) - mu(0)) / sigma;
      m += (z * z - 1.0) / static_cast<double>(rows);
    }
    REQUIRE(std::abs(m) > 0.1);
    const Vector extra = Vector::Constant(rows, c_times_m_over_beta * cfg.entropy_coef / m);
    const double before = policy.entropy();
    dial::rl::PpoUpdateStats stats;
    ppo.run_epochs(buffer, 0.0, &extra, stats);
    REQUIRE(stats.minibatches == 1);
    return ppo.policy().entropy() - before;
  };
  CHECK(entropy_change(-0.5) > 1e-6);
  CHECK(entropy_change(-2.0) < -1e-6);
}

TEST_CASE("lagrange: configure starts kappa~ at kappa_0, a negative kappa or damping is refused", "[rl]") {
  // damped() is kappa_0 before the first update (header comment), also for kappa_0 != 1 and after a reconfigure.
  dial::rl::SafetyWeight w({0.25, 1e-3, 10.0}, 0.05);
  CHECK(w.kappa() == 0.25);
  CHECK(w.damped() == 0.25);
  // Over budget by 0.45: kappa = 0.25 + 1e-3 * 0.45 = 0.25045, kappa~ = kappa + 10 * 0.45 = 4.75045.
  CHECK(w.update(0.5) == Approx(4.75045).epsilon(1e-12));
  w.configure({3.0, 1e-3, 10.0}, 0.05);
  CHECK(w.kappa() == 3.0);
  CHECK(w.damped() == 3.0);
  CHECK(w.violation() == 0.0);
  CHECK_THROWS_AS(w.set_kappa(-0.5), dial::InvalidArgument);
  CHECK(w.kappa() == 3.0);
  w.set_kappa(0.0);
  CHECK(w.kappa() == 0.0);
  const dial::rl::SafetyWeightConfig negative_damping{1.0, 1e-3, -1.0};
  CHECK_THROWS_AS(negative_damping.validate(), dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::rl::SafetyWeight(negative_damping, 0.1), Catch::Contains("damping"));
  dial::rl::PpoLagrangianConfig pc;
  pc.safety.damping = -10.0;
  CHECK_THROWS_AS(pc.validate(), dial::InvalidArgument);
}

TEST_CASE("ppo-lagrangian: update() runs the epochs with kappa~, which is 0 far inside the budget", "[rl]") {
  dial::rl::PpoLagrangianConfig cfg;
  cfg.horizon = 4;
  cfg.use_reward_advantages = false;  // the cost term is the only objective
  cfg.cost_budget = 1.0;              // epsilon = 1
  cfg.target_kl = 0.0;
  cfg.epochs = 2;
  cfg.minibatch_size = 7;
  auto ppo = small_ppo(cfg, 5);
  const RolloutBuffer buffer = three_trajectories();
  const Vector costs = vec({0.1, 0, 0, 0.2, 0, 0, 0.1});
  const Vector before = ppo.policy().parameters();
  const auto stats = ppo.update(buffer, Vector::Zero(7), costs);
  // The normalised cost c is below 0.1: kappa = 1 + 1e-3 (c - 1) > 0.99, kappa~ = max(0, kappa + 10 (c - 1)) = 0.
  CHECK(stats.expected_cost < 0.1);
  CHECK(stats.kappa > 0.99);
  CHECK(stats.damped_kappa == 0.0);
  CHECK(ppo.cost_advantages().cwiseAbs().maxCoeff() > 0.0);
  // kappa~ = 0, no reward term, no extra, no entropy bonus: the policy gradient is exactly zero (with kappa it is not).
  CHECK(ppo.policy().parameters() == before);
}

TEST_CASE("ppo-lagrangian: prepare normalises the inputs of all three networks with the batch statistics", "[rl]") {
  dial::rl::PpoLagrangianConfig cfg;
  cfg.horizon = 4;
  auto ppo = small_ppo(cfg, 3);
  const RolloutBuffer buffer = three_trajectories();  // observations 0, 1, 2, 10, 11, 20, 21
  (void)ppo.prepare(buffer, Vector::Zero(7), Vector::Zero(7));
  const double mean = 65.0 / 7.0;
  double var = 0.0;
  for (double x : {0.0, 1.0, 2.0, 10.0, 11.0, 20.0, 21.0}) var += (x - mean) * (x - mean) / 7.0;
  const double inv_sd = 1.0 / std::sqrt(var + 1e-8);
  for (const auto* n : {&ppo.policy().input_normalization(), &ppo.reward_critic().input_normalization(),
                        &ppo.cost_critic().input_normalization()}) {
    CHECK(n->shift(0) == Approx(mean).epsilon(1e-12));
    CHECK(n->inv_scale(0) == Approx(inv_sd).epsilon(1e-12));
  }
}

namespace {
// Two terminated trajectories: A (3 steps) and B (2 steps); with lambda = 1 the returns are discounted sums.
RolloutBuffer two_terminated() {
  RolloutBuffer b(1, 1, 1, 8);
  push(b, 0.5, 1.0, false, false);
  push(b, 1.0, 1.5, false, false);
  push(b, 1.5, 2.0, true, false);
  push(b, -1.0, -0.5, false, false);
  push(b, -0.5, 0.0, true, false);
  return b;
}
}  // namespace

TEST_CASE("ppo-lagrangian: critic targets, value losses and the objective of one epoch by hand", "[rl]") {
  dial::rl::PpoLagrangianConfig cfg;
  cfg.gamma = 0.9;
  cfg.gae_lambda = 1.0;
  cfg.reward_scale = 2.0;
  cfg.horizon = 3;
  cfg.epochs = 1;
  cfg.minibatch_size = 5;  // one minibatch
  cfg.target_kl = 0.0;
  cfg.normalize_reward_advantages = false;
  cfg.center_cost_advantages = false;
  auto ppo = small_ppo(cfg, 8);
  const RolloutBuffer buffer = two_terminated();
  const Vector rewards = vec({1, -2, 0.5, 3, 1}), costs = vec({0, 1, 0, 0.5, 0});
  (void)ppo.prepare(buffer, rewards, costs);
  // Terminated trajectories and lambda = 1: the returns are the discounted sums of the (scaled) signal.
  // Reward x 2: A: R2 = 1, R1 = -4 + 0.9 = -3.1, R0 = 2 - 0.9 * 3.1 = -0.79; B: R4 = 2, R3 = 6 + 1.8 = 7.8.
  // Cost: A: C2 = 0, C1 = 1, C0 = 0.9; B: C4 = 0, C3 = 0.5.
  const Vector reward_returns = vec({-0.79, -3.1, 1.0, 7.8, 2.0}), cost_returns = vec({0.9, 1.0, 0.0, 0.5, 0.0});
  for (Index t = 0; t < 5; ++t) {
    CHECK(ppo.reward_returns()(t) == Approx(reward_returns(t)).margin(1e-12));
    CHECK(ppo.cost_returns()(t) == Approx(cost_returns(t)).margin(1e-12));
  }
  // The critics' values before the step; A = R - V (no normalisation, no centring).
  auto values_of = [&](const dial::nn::ValueFunction<double>& critic) {
    auto ws = critic.make_workspace(5);
    Vector v(5);
    critic.predict(buffer.observations(), ws, v);
    return v;
  };
  const Vector vr = values_of(ppo.reward_critic()), vcost = values_of(ppo.cost_critic());
  const double kappa = 0.5;
  dial::rl::PpoUpdateStats stats;
  ppo.run_epochs(buffer, kappa, nullptr, stats);
  CHECK(stats.minibatches == 1);
  // 0.5 mean (V - R)^2 of each critic over the one minibatch (before its step).
  CHECK(stats.reward_value_loss == Approx(0.5 * (vr - reward_returns).squaredNorm() / 5.0).epsilon(1e-10));
  CHECK(stats.cost_value_loss == Approx(0.5 * (vcost - cost_returns).squaredNorm() / 5.0).epsilon(1e-10));
  // Ratio 1 in the first step: the mean surrogate is mean(A_r - kappa~ A_c) / (1 + kappa~), nothing clipped.
  const double objective = ((reward_returns - vr) - kappa * (cost_returns - vcost)).mean() / (1.0 + kappa);
  CHECK(stats.policy_objective == Approx(objective).epsilon(1e-9).margin(1e-12));
  CHECK(stats.clip_fraction == 0.0);
}

TEST_CASE("ppo-lagrangian: approx_kl is the mean k3 of the last epoch alone", "[rl]") {
  auto make = [](Index epochs) {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.horizon = 3;
    cfg.epochs = epochs;
    cfg.minibatch_size = 5;  // one minibatch per epoch
    cfg.target_kl = 0.0;
    cfg.policy_optimizer.learning_rate = 0.02;
    return small_ppo(cfg, 6);
  };
  const RolloutBuffer buffer = two_terminated();
  const Vector rewards = vec({1, -2, 0.5, 3, 1}), costs = vec({0, 1, 0, 0.5, 0});
  // The same learner stopped after two epochs is the policy the third epoch starts from.
  auto two = make(2), three = make(3);
  (void)two.prepare(buffer, rewards, costs);
  (void)three.prepare(buffer, rewards, costs);
  dial::rl::PpoUpdateStats s2, s3;
  two.run_epochs(buffer, 0.3, nullptr, s2);
  three.run_epochs(buffer, 0.3, nullptr, s3);
  REQUIRE(s3.epochs_run == 3);
  Vector logp(5);
  two.policy().log_prob(buffer.observations(), buffer.actions(), logp);
  double k3 = 0.0;
  for (Index i = 0; i < 5; ++i) {
    const double r = std::exp(logp(i) - two.old_log_probs()(i));
    k3 += ((r - 1.0) - std::log(r)) / 5.0;
  }
  REQUIRE(k3 > 1e-9);
  CHECK(s3.approx_kl == Approx(k3).epsilon(1e-6));
}

TEST_CASE("ppo-lagrangian: a one-row batch is not normalised, rows outside a trajectory are refused", "[rl]") {
  dial::rl::PpoLagrangianConfig cfg;
  cfg.horizon = 4;
  auto ppo = small_ppo(cfg, 2);
  // One row: its sample std is 0 / 0, so the advantage stays as GAE gives it (r - V for a terminated step).
  RolloutBuffer one(1, 1, 1, 4);
  push(one, 0.5, 1.0, true, false);
  const Vector r = Vector::Constant(1, 2.0), z = Vector::Zero(1);
  (void)ppo.prepare(one, r, z);
  auto ws = ppo.reward_critic().make_workspace(1);
  Vector v(1);
  ppo.reward_critic().predict(one.observations(), ws, v);
  CHECK(ppo.reward_advantages()(0) == Approx(2.0 - v(0)).margin(1e-12));
  CHECK(ppo.reward_returns()(0) == Approx(2.0).margin(1e-12));
  dial::rl::PpoUpdateStats stats;
  CHECK_NOTHROW(ppo.run_epochs(one, 1.0, nullptr, stats));
  CHECK(std::isfinite(stats.policy_objective));
  CHECK_NOTHROW(ppo.update(one, r, z));
  // A closed trajectory and one open row (no cut_trajectory()): refused before anything changes.
  auto fresh = small_ppo(cfg, 2);
  RolloutBuffer open(1, 1, 1, 4);
  push(open, 0.0, 1.0, false, true);
  push(open, 1.0, 2.0, false, false);
  const Vector z2 = Vector::Zero(2);
  CHECK_THROWS_WITH(fresh.prepare(open, z2, z2), Catch::Contains("closed trajectory"));
  CHECK(fresh.observation_normalizer().count() == 0.0);
}

TEST_CASE("observation normalizer: restore takes a saved state back and refuses an impossible one", "[rl]") {
  dial::rl::ObservationNormalizer norm(2);
  dial::Matrix rows(3, 2);
  rows << 1.0, -1.0, 2.0, 0.0, 6.0, 4.0;
  norm.update(rows);
  const auto copy = dial::rl::ObservationNormalizer::restore(norm.mean(), norm.m2(), norm.count());
  CHECK(copy.count() == 3.0);
  CHECK(copy.mean() == norm.mean());
  CHECK(copy.stddev() == norm.stddev());
  // Column 0: mean 3, m2 = 4 + 1 + 9 = 14.
  CHECK(copy.m2()(0) == Approx(14.0).epsilon(1e-14));
  const Vector mean = vec({3.0, 1.0}), m2 = vec({14.0, 14.0});
  CHECK_THROWS_AS(dial::rl::ObservationNormalizer::restore(mean, vec({14.0, -1.0}), 3.0), dial::InvalidArgument);
  CHECK_THROWS_WITH(dial::rl::ObservationNormalizer::restore(mean, vec({-0.5, 14.0}), 3.0), Catch::Contains("m2(0)"));
  CHECK_THROWS_AS(dial::rl::ObservationNormalizer::restore(mean, m2, 2.5), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::rl::ObservationNormalizer::restore(mean, m2, -1.0), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::rl::ObservationNormalizer::restore(mean, m2, 0.0), dial::InvalidArgument);
  CHECK_THROWS_AS(dial::rl::ObservationNormalizer::restore(mean, vec({14.0}), 3.0), dial::DimensionError);
}

namespace {
// Always pushes the point left (action -1): from x ~ U(-1, 0) it falls below -2 (terminates) within 11 steps.
struct LeftPolicy {
  Index observation_dim() const { return 1; }
  Index action_dim() const { return 1; }
  void act(dial::VectorCRef, Generator&, dial::VectorRef out) const { out(0) = -1.0; }
  void act_deterministic(dial::VectorCRef, dial::VectorRef out) const { out(0) = -1.0; }
  double log_prob(dial::VectorCRef, dial::VectorCRef) const { return 0.0; }
  void log_prob(dial::MatrixCRef, dial::MatrixCRef, dial::VectorRef out) const { out.setZero(); }
};
static_assert(dial::Policy<LeftPolicy>);
// A PointEnv whose declared time limit (4) is shorter than the one it enforces itself (40).
struct ForgetfulPointEnv : dial_test::PointEnv {
  Index max_episode_steps() const { return 4; }
};
static_assert(dial::Environment<ForgetfulPointEnv>);
}  // namespace

TEST_CASE("collector: each finished episode's record holds its own totals, for the last call only", "[rl]") {
  dial_test::PointEnv env;
  env.horizon = 5;
  env.unsafe_above = -0.5;  // cost 1 while x > -0.5
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 1, 11);
  RolloutBuffer buffer(1, 1, 1, 64);
  collector.collect(LeftPolicy{}, 15, buffer);  // three 5-step episodes (x >= -2 after 5 steps: truncated)
  REQUIRE(buffer.trajectory_count() == 3);
  REQUIRE(collector.finished_episodes().size() == 3);
  for (Index k = 0; k < 3; ++k) {
    const auto& view = buffer.trajectory(k);
    const auto& record = collector.finished_episodes()[static_cast<std::size_t>(k)];
    double reward = 0.0, cost = 0.0;
    for (Index t = view.begin; t < view.begin + view.length; ++t) {
      reward += buffer.rewards()(t);
      cost += buffer.costs()(t, 0);
    }
    INFO("episode " << k);
    CHECK(view.length == 5);
    CHECK(record.length == 5);
    CHECK(record.reward_return == Approx(reward).epsilon(1e-14));
    CHECK(record.cost_return == Approx(cost).epsilon(1e-14));
    CHECK_FALSE(record.terminated);
  }
  // The next call: one more 5-step episode finishes, two steps stay open.
  buffer.clear();
  collector.collect(LeftPolicy{}, 7, buffer);
  REQUIRE(collector.finished_episodes().size() == 1);
  CHECK(collector.finished_episodes()[0].length == 5);
  // Episodes that terminate (x < -2 before the 40-step limit) are recorded as terminated.
  dial_test::PointEnv long_env;
  dial::rl::RolloutCollector<dial_test::PointEnv> falling(long_env, 1, 12);
  RolloutBuffer fall(1, 1, 1, 64);
  falling.collect(LeftPolicy{}, 30, fall);
  REQUIRE(falling.finished_episodes().size() >= 2);
  for (std::size_t e = 0; e < falling.finished_episodes().size(); ++e) {
    const auto& record = falling.finished_episodes()[e];
    CHECK(record.terminated);
    CHECK(record.reward_return <= -10.0);
    CHECK(fall.terminated(fall.trajectory(static_cast<Index>(e)).begin + record.length - 1));
  }
  // An environment that does not enforce its declared limit is truncated by the collector at that limit.
  dial::rl::RolloutCollector<ForgetfulPointEnv> forgetful(ForgetfulPointEnv{}, 1, 13);
  RolloutBuffer cut(1, 1, 1, 64);
  forgetful.collect(LeftPolicy{}, 8, cut);
  REQUIRE(cut.trajectory_count() == 2);
  CHECK(cut.trajectory(0).length == 4);
  CHECK(cut.truncated(3));
  CHECK(cut.trajectory(0).complete);
  REQUIRE(forgetful.finished_episodes().size() == 2);
  CHECK(forgetful.finished_episodes()[1].length == 4);
}

TEST_CASE("cross-entropy method: one refit by hand, clipped candidates, a zero constraint is feasible", "[rl]") {
  dial::rl::CrossEntropyMethodConfig cfg;
  cfg.samples = 8;
  cfg.elites = 3;
  cfg.iterations = 2;
  cfg.smoothing = 0.25;
  cfg.extra_std = 0.1;
  const Vector mean0 = vec({0.5, -1.0}), std0 = vec({3.0, 5.0}), lower = vec({-1.0, -2.0}), upper = vec({1.5, 3.0});
  dial::rl::CrossEntropyMethod cem(mean0, std0, lower, upper, cfg);
  auto objective = [](const Vector& x, Generator&) {
    dial::rl::CrossEntropyEvaluation e;
    e.reward = -(x(0) - 0.2) * (x(0) - 0.2) - x(1) * x(1);
    return e;
  };
  Generator gen(21);
  cem.iterate(objective, gen);
  const dial::Matrix x = cem.candidates();
  // Every candidate lies in the box, and with these widths some were clipped onto a bound.
  Index on_bound = 0;
  for (Index j = 0; j < 8; ++j) {
    for (Index k = 0; k < 2; ++k) {
      CHECK(x(j, k) >= lower(k));
      CHECK(x(j, k) <= upper(k));
      on_bound += (x(j, k) == lower(k) || x(j, k) == upper(k)) ? 1 : 0;
    }
  }
  CHECK(on_bound > 0);
  // The three best rewards are the elites; mean' = 0.25 mean + 0.75 elite mean,
  // std' = 0.25 std + 0.75 elite std (population) + 0.1.
  std::vector<Index> order{0, 1, 2, 3, 4, 5, 6, 7};
  std::sort(order.begin(), order.end(), [&](Index a, Index b) {
    return objective(x.row(a).transpose(), gen).reward > objective(x.row(b).transpose(), gen).reward;
  });
  for (Index k = 0; k < 2; ++k) {
    double mu = 0.0, sq = 0.0;
    for (Index e = 0; e < 3; ++e) mu += x(order[static_cast<std::size_t>(e)], k) / 3.0;
    for (Index e = 0; e < 3; ++e) sq += std::pow(x(order[static_cast<std::size_t>(e)], k) - mu, 2) / 3.0;
    CHECK(cem.mean()(k) == Approx(0.25 * mean0(k) + 0.75 * mu).epsilon(1e-12));
    CHECK(cem.std()(k) == Approx(0.25 * std0(k) + 0.75 * std::sqrt(sq) + 0.1).margin(1e-7));
  }
  // g <= 0 is feasible: a constraint exactly at 0 is met, one above it violated.
  dial::rl::CrossEntropyEvaluation at_zero;
  at_zero.reward = 1.0;
  at_zero.constraints = vec({-0.5, 0.0});
  CHECK(dial::rl::CrossEntropyRank::of(at_zero).feasible());
  CHECK(dial::rl::CrossEntropyRank::of(at_zero).violation == 0.0);
  at_zero.constraints(1) = 0.25;
  CHECK(dial::rl::CrossEntropyRank::of(at_zero).violated == 1);
  CHECK(dial::rl::CrossEntropyRank::of(at_zero).violation == 0.25);
}

TEST_CASE("ppo-lagrangian: the per-minibatch KL stop compares the minibatch's mean k3 with target_kl", "[rl]") {
  auto run = [](double target) {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.horizon = 4;
    cfg.epochs = 1;
    cfg.minibatch_size = 3;  // 7 rows: minibatches of 3, 3 and 1 rows
    cfg.kl_stop_per_minibatch = true;
    cfg.target_kl = target;
    cfg.policy_optimizer.learning_rate = 0.02;
    auto ppo = small_ppo(cfg, 4);
    return ppo.update(three_trajectories(), vec({1, -2, 0.5, 3, 0, 1, -1}), vec({0, 1, 0, 0, 1, 1, 0}));
  };
  // Any movement exceeds 1e-12: the second minibatch stops the update; approx_kl is its mean k3, k.
  const auto first = run(1e-12);
  REQUIRE(first.minibatches == 1);
  const double k = first.approx_kl;
  REQUIRE(k > 1e-12);
  // The same run with target 1.5 k: that minibatch's mean (k) stays below the target (its sum, 3 k, would not),
  // so it takes its step.
  const auto second = run(1.5 * k);
  CHECK(second.minibatches >= 2);
}

TEST_CASE("ppo-lagrangian: safety_update_per_step updates kappa before every minibatch step, by hand", "[rl]") {
  // 7 rows in minibatches of 3, 3 and 1, two epochs: six steps. The batch's statistic c is the same for every
  // update, so kappa after them is six sequential updates kappa <- max(0, kappa + eta (c - epsilon)) from kappa_0,
  // and kappa~ = max(0, kappa + kappa_d (c - epsilon)) of the last; once per batch it is one update.
  auto run = [](bool per_step, Index epochs, Index minibatch, double target_kl) {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.horizon = 4;
    cfg.cost_budget = 0.01;
    cfg.epochs = epochs;
    cfg.minibatch_size = minibatch;
    cfg.target_kl = target_kl;
    cfg.kl_stop_per_minibatch = target_kl > 0.0;
    cfg.policy_optimizer.learning_rate = 0.02;
    cfg.safety_update_per_step = per_step;
    auto ppo = small_ppo(cfg, 4);
    const auto stats = ppo.update(three_trajectories(), vec({1, -2, 0.5, 3, 0, 1, -1}), vec({0, 1, 0, 0, 1, 1, 0}));
    return std::pair{stats, Vector(ppo.policy().parameters().cast<double>())};
  };
  const dial::rl::SafetyWeightConfig paper{};
  auto by_hand = [&](double c, Index updates) {
    double kappa = paper.initial;
    for (Index i = 0; i < updates; ++i) kappa = std::max(0.0, kappa + paper.learning_rate * (c - 0.01));
    return std::pair{kappa, std::max(0.0, kappa + paper.damping * (c - 0.01))};
  };
  const auto [per_step, per_step_params] = run(true, 2, 3, 0.0);
  REQUIRE(per_step.minibatches == 6);
  REQUIRE(per_step.expected_cost > 0.01);  // over the budget: kappa grows with every update
  const auto [kappa6, damped6] = by_hand(per_step.expected_cost, 6);
  CHECK(per_step.kappa == kappa6);
  CHECK(per_step.damped_kappa == damped6);
  const auto [per_batch, per_batch_params] = run(false, 2, 3, 0.0);
  const auto [kappa1, damped1] = by_hand(per_batch.expected_cost, 1);
  CHECK(per_batch.expected_cost == per_step.expected_cost);
  CHECK(per_batch.kappa == kappa1);
  CHECK(per_batch.damped_kappa == damped1);
  CHECK(per_step.kappa > per_batch.kappa);
  // The steps after the first use the grown kappa~: another policy than the once-per-batch update gives.
  CHECK(per_step_params != per_batch_params);
  // One step (one epoch, one minibatch of all 7 rows): one update before it either way, the same bits.
  const auto [one_step, one_step_params] = run(true, 1, 7, 0.0);
  const auto [one_batch, one_batch_params] = run(false, 1, 7, 0.0);
  CHECK(one_step.minibatches == 1);
  CHECK(one_step.kappa == one_batch.kappa);
  CHECK(one_step.damped_kappa == one_batch.damped_kappa);
  CHECK(one_step_params == one_batch_params);
  // A minibatch that the per-minibatch KL stop skips updates nothing: with target 1e-12 the second minibatch
  // stops the update, so kappa was updated once, before the first step.
  const auto [stopped, stopped_params] = run(true, 2, 3, 1e-12);
  REQUIRE(stopped.minibatches == 1);
  CHECK(stopped.kappa == by_hand(stopped.expected_cost, 1).first);
}

TEST_CASE("ppo-lagrangian: clip_cost_term holds the ratio that the unclipped cost term drives without bound",
          "[rl]") {
  // No KL stop, a large kappa~ and 40 passes over one batch: the paper's unclipped cost term keeps lowering the
  // probability of the costly rows' actions, while the clipped combined advantage stops each row at the clip.
  auto run = [](bool clip_cost_term) {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.horizon = 4;
    cfg.epochs = 40;
    cfg.minibatch_size = 7;  // one minibatch per pass
    cfg.target_kl = 0.0;
    cfg.clip_cost_term = clip_cost_term;
    cfg.policy_optimizer.learning_rate = 0.02;
    auto ppo = small_ppo(cfg, 4);
    const RolloutBuffer buffer = three_trajectories();
    (void)ppo.prepare(buffer, vec({1, -2, 0.5, 3, 0, 1, -1}), vec({0, 1, 0, 0, 1, 1, 0}));
    dial::rl::PpoUpdateStats stats;
    ppo.run_epochs(buffer, 50.0, nullptr, stats);
    REQUIRE(stats.epochs_run == 40);
    Vector logp(buffer.size());
    ppo.policy().log_prob(buffer.observations(), buffer.actions(), logp);
    const Vector ratio = (logp - ppo.old_log_probs()).array().exp().matrix();
    return std::pair{stats.approx_kl, ratio};
  };
  const auto [kl_unclipped, ratio_unclipped] = run(false);
  const auto [kl_clipped, ratio_clipped] = run(true);
  CHECK(kl_clipped < 0.2 * kl_unclipped);
  // The largest move of any row's log-probability: 1.53 unclipped, 0.45 clipped (the clip is at about 0.2; the
  // rows share the network, so a row can still be carried past it by the others' steps).
  const auto largest_move = [](const Vector& r) { return r.array().log().abs().maxCoeff(); };
  CHECK(largest_move(ratio_unclipped) > 1.0);
  CHECK(largest_move(ratio_clipped) < 0.4 * largest_move(ratio_unclipped));
}

TEST_CASE("ppo-lagrangian: batches that overflow the reward scale, the Scalar range or hold bad extras are refused",
          "[rl]") {
  dial::rl::PpoLagrangianConfig cfg;
  cfg.horizon = 4;
  cfg.reward_scale = 10.0;
  const RolloutBuffer buffer = three_trajectories();
  const Vector z = Vector::Zero(7);
  {
    // 1e308 is finite, 10 x 1e308 is not: refused by check_batch, before the observation statistics change.
    auto ppo = small_ppo(cfg, 1);
    Vector big = z;
    big(2) = 1e308;
    CHECK_THROWS_WITH(ppo.prepare(buffer, big, z), Catch::Contains("entry 2") && Catch::Contains("reward_scale"));
    CHECK(ppo.observation_normalizer().count() == 0.0);
    // A non-finite extra coefficient is named as such by run_epochs.
    (void)ppo.prepare(buffer, z, z);
    Vector extra = z;
    extra(5) = std::nan("");
    dial::rl::PpoUpdateStats stats;
    CHECK_THROWS_WITH(ppo.run_epochs(buffer, 0.0, &extra, stats), Catch::Contains("extra log-prob"));
  }
  // An observation finite in double but outside float's range is refused by a float learner.
  auto pf = small_ppo<float>(cfg, 1);
  RolloutBuffer wide(1, 1, 1, 4);
  push(wide, 1e39, 0.0, false, true);
  const Vector z1 = Vector::Zero(1);
  CHECK_THROWS_WITH(pf.prepare(wide, z1, z1), Catch::Contains("outside the range"));
  CHECK(pf.observation_normalizer().count() == 0.0);
}

TEST_CASE("rl: documented argument boundaries of gamma, lambda, clip, steps and an empty buffer", "[rl]") {
  // gamma lies in (0, 1] for the budget conversion and the normalised cost: 0 is refused.
  CHECK_THROWS_AS(dial::rl::cost_budget_epsilon(1.0, 0.0, 10), dial::InvalidArgument);
  const RolloutBuffer b = three_trajectories();
  const Vector costs = Vector::Zero(7);
  CHECK_THROWS_AS(dial::rl::normalized_discounted_cost(b, costs, 0.0, 4), dial::InvalidArgument);
  // No closed trajectory: refused (not 0 / 0).
  const RolloutBuffer empty(1, 1, 1, 4);
  CHECK_THROWS_AS(dial::rl::normalized_discounted_cost(empty, Vector(0), 0.9, 4), dial::InvalidArgument);
  // GAE's lambda lies in [0, 1].
  Vector adv(7), ret(7);
  const Vector bootstrap = Vector::Zero(3);
  CHECK_THROWS_WITH(dial::rl::compute_gae(b, costs, costs, bootstrap, 0.9, 1.5, adv, ret), Catch::Contains("lambda"));
  CHECK_THROWS_AS(dial::rl::compute_gae(b, costs, costs, bootstrap, 0.9, -0.1, adv, ret), dial::InvalidArgument);
  CHECK_NOTHROW(dial::rl::compute_gae(b, costs, costs, bootstrap, 0.9, 0.0, adv, ret));
  // The surrogate's clip lies in (0, 1): 1 is refused.
  Vector ratio = Vector::Ones(1), a = Vector::Ones(1), coef(1);
  Index clipped = 0;
  CHECK_THROWS_AS(dial::rl::ppo_lagrangian_surrogate<double>(ratio, a, a, 0.0, 1.0, coef, clipped),
                  dial::InvalidArgument);
  // A negative step count is refused before anything is collected.
  Generator init(1);
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {4};
  dial::nn::GaussianPolicy<double> policy(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), init, pc);
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(dial_test::PointEnv{}, 1, 1);
  RolloutBuffer buffer(1, 1, 1, 8);
  CHECK_THROWS_WITH(collector.collect(policy, -1, buffer), Catch::Contains("non-negative"));
  CHECK(buffer.size() == 0);
  CHECK(collector.total_steps() == 0);
  // An empty batch leaves the observation statistics as they are.
  dial::rl::ObservationNormalizer norm(2);
  CHECK_NOTHROW(norm.update(dial::Matrix(0, 2)));
  CHECK(norm.count() == 0.0);
  norm.update(dial::Matrix::Ones(2, 2));
  CHECK_NOTHROW(norm.update(dial::Matrix(0, 2)));
  CHECK(norm.count() == 2.0);
  CHECK(norm.mean() == Vector::Ones(2));
}

TEST_CASE("cross-entropy method: the best candidate of all iterations is kept, not the last iteration's", "[rl]") {
  dial::rl::CrossEntropyMethodConfig cfg;
  cfg.samples = 6;
  cfg.elites = 2;
  cfg.iterations = 2;
  // Every reward of the second iteration is below -100, every one of the first above it.
  int calls = 0;
  auto objective = [&calls](const Vector& x, Generator&) {
    dial::rl::CrossEntropyEvaluation e;
    e.reward = -x.squaredNorm() / (1.0 + x.squaredNorm()) - (calls++ >= 6 ? 100.0 : 0.0);
    return e;
  };
  dial::rl::CrossEntropyMethod cem(vec({0.0}), vec({1.0}), vec({-5.0}), vec({5.0}), cfg);
  Generator gen(3);
  cem.iterate(objective, gen);
  const dial::Matrix first = cem.candidates();
  Index best = 0;
  for (Index j = 1; j < 6; ++j) {
    if (first(j, 0) * first(j, 0) < first(best, 0) * first(best, 0)) best = j;
  }
  cem.iterate(objective, gen);
  REQUIRE(cem.done());
  const auto r = cem.result();
  CHECK(r.evaluations == 12);
  CHECK(r.feasible);
  CHECK(r.best_parameters(0) == first(best, 0));
  const double x2 = first(best, 0) * first(best, 0);
  CHECK(r.best_evaluation.reward == Approx(-x2 / (1.0 + x2)).epsilon(1e-14));
}
