// Tests of GAE (hand-computed), the safety weight and epsilon, the PPO-Lagrangian surrogate and the rollout collector.
// Reference: include/dial/rl/{gae,lagrange,ppo_lagrangian,rollout}.hpp; DESIGN 4.4; paper Appendix A and B.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "dial/nn/gaussian_policy.hpp"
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
  Vector coef(n), scratch(n);
  Index clipped = 0, dummy = 0;
  const double total = surrogate(logp, coef, clipped);
  CHECK(clipped > 0);
  CHECK(clipped < n);
  for (Index i = 0; i < n; ++i) {
    const double r = std::exp(logp(i) - logp_old(i));
    // Skip rows within 1e-4 of a clip boundary (the derivative jumps there).
    if (std::abs(r - (1 + clip)) < 1e-4 || std::abs(r - (1 - clip)) < 1e-4) continue;
    Vector plus = logp, minus = logp;
    plus(i) += 1e-6;
    minus(i) -= 1e-6;
    const double fd = (surrogate(plus, scratch, dummy) - surrogate(minus, scratch, dummy)) / 2e-6;
    CHECK(coef(i) == Approx(fd).margin(1e-7));
  }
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
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {4};
  dial::nn::ValueFunctionConfig vc;
  vc.hidden = {4};
  dial::rl::PpoLagrangian<double> ppo(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), cfg, 1, pc, vc);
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
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {4};
  dial::nn::ValueFunctionConfig vc;
  vc.hidden = {4};
  const RolloutBuffer buffer = three_trajectories();
  {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.horizon = 4;
    dial::rl::PpoLagrangian<double> ppo(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), cfg, 3, pc, vc);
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
  dial::rl::PpoLagrangian<double> ppo(1, Vector::Constant(1, -1.0), Vector::Constant(1, 1.0), cfg, 3, pc, vc);
  const double before = ppo.policy().entropy();
  (void)ppo.update(buffer, Vector::Zero(7), Vector::Zero(7));
  CHECK(ppo.cost_advantages().isZero(0.0));
  CHECK(ppo.policy().entropy() > before + 1e-6);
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
