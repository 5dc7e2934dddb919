// Seeded learning tests: PPO raises the return of a 1-D point far above a random policy's; PPO-Lagrangian keeps the cost under budget.
// Reference: include/dial/rl/ppo_lagrangian.hpp; issue 5 "Tests"; DESIGN 4.4 (PPO-Lagrangian, damped safety weight).
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "dial/rl/lagrange.hpp"
#include "dial/rl/ppo_lagrangian.hpp"
#include "dial/rl/rollout.hpp"
#include "allocation_counter.hpp"
#include "point_env.hpp"

using dial::Index;
using dial::RolloutBuffer;
using dial::Vector;

namespace {

struct RunResult {
  double first_return = 0.0;  // evaluation of the initial policy (stochastic, as the random baseline)
  double final_return = 0.0;  // deterministic evaluation after training
  double final_cost = 0.0;
  double random_return = 0.0;
  Vector parameters;
};

/// Small networks (2 x 32) so that a run takes about a second in Release.
RunResult train(const dial_test::PointEnv& env, double budget_d, bool constrained, std::uint64_t seed, Index updates) {
  dial::rl::PpoLagrangianConfig cfg;
  cfg.horizon = env.horizon;
  cfg.cost_budget = dial::rl::cost_budget_epsilon(budget_d, cfg.gamma, env.horizon);
  cfg.update_safety_weight = constrained;
  if (!constrained) cfg.safety.initial = 0.0;  // plain PPO: kappa~ = 0
  cfg.epochs = 10;
  cfg.minibatch_size = 64;
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {32, 32};
  dial::nn::ValueFunctionConfig vc;
  vc.hidden = {32, 32};
  dial::rl::PpoLagrangian<float> ppo(1, env.action_low(), env.action_high(), cfg, seed, pc, vc);
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 2, seed + 1000);
  RolloutBuffer buffer(1, 1, 1, 1000);

  // A random policy: uniform actions in the box.
  struct Uniform {
    dial::Index observation_dim() const { return 1; }
    dial::Index action_dim() const { return 1; }
    void act(dial::VectorCRef, dial::Generator& g, dial::VectorRef out) const { out(0) = g.uniform(-1.0, 1.0); }
    void act_deterministic(dial::VectorCRef, dial::VectorRef out) const { out.setZero(); }
    double log_prob(dial::VectorCRef, dial::VectorCRef) const { return std::log(0.5); }
    void log_prob(dial::MatrixCRef, dial::MatrixCRef, dial::VectorRef out) const { out.setConstant(std::log(0.5)); }
  };
  static_assert(dial::Policy<Uniform>);
  RunResult r;
  auto mean = [&](const std::vector<dial::metrics::EpisodeStats>& episodes) {
    return dial::metrics::summarize(episodes, 0.0, env.horizon);
  };
  r.random_return = mean(dial::rl::evaluate_policy(env, Uniform{}, 20, 77, false)).reward_return.mean;
  r.first_return = mean(dial::rl::evaluate_policy(env, ppo.policy(), 20, 77, false)).reward_return.mean;
  for (Index u = 0; u < updates; ++u) {
    buffer.clear();
    collector.collect(ppo.policy(), 800, buffer);
    const Vector rewards = buffer.rewards();
    const Vector costs = buffer.costs().col(0);
    ppo.update(buffer, rewards, costs);
  }
  const auto eval = mean(dial::rl::evaluate_policy(env, ppo.policy(), 20, 78, true));
  r.final_return = eval.reward_return.mean;
  r.final_cost = eval.cost_return.mean;
  r.parameters = ppo.policy().parameters().cast<double>();
  return r;
}

}  // namespace

// [heavy]: about 1 s in Release, ~30 s under ASan+UBSan at -O1 (30 PPO updates of three networks).
TEST_CASE("PPO raises the return of the 1-D point far above a random policy's", "[rl][heavy]") {
  dial_test::PointEnv env;  // target at x = 1, start in [-1, 0], 40 steps
  const RunResult r = train(env, 0.0, false, 5, 30);
  INFO("random " << r.random_return << ", initial " << r.first_return << ", trained " << r.final_return);
  // A point that moves straight to the target and stays there collects about -8; a random policy about -40.
  CHECK(r.random_return < -25.0);
  CHECK(r.final_return > -12.0);
  CHECK(r.final_return > r.random_return + 20.0);
}

// [heavy]: two runs of 30 updates (see above).
TEST_CASE("PPO-Lagrangian keeps the cost under its budget where plain PPO violates it", "[rl][heavy]") {
  dial_test::PointEnv env;
  env.unsafe_above = 0.5;  // the target (x = 1) lies inside the unsafe region
  const double d = 2.0;    // at most ~2 unsafe steps per 40-step episode
  const RunResult plain = train(env, d, false, 6, 30);
  const RunResult safe = train(env, d, true, 6, 30);
  INFO("plain PPO: return " << plain.final_return << ", cost " << plain.final_cost);
  INFO("PPO-Lagrangian: return " << safe.final_return << ", cost " << safe.final_cost);
  CHECK(plain.final_cost > 10.0);       // the unconstrained optimum sits in the unsafe region
  CHECK(safe.final_cost <= d);          // the constrained policy stays (almost always) outside it
  CHECK(safe.final_return > safe.random_return + 10.0);  // and still approaches the target
}

TEST_CASE("PPO-Lagrangian: same seed gives bit-identical parameters, the update validates its inputs", "[rl]") {
  dial_test::PointEnv env;
  env.horizon = 20;
  dial::rl::PpoLagrangianConfig cfg;
  cfg.epochs = 2;
  cfg.horizon = 20;
  cfg.cost_budget = 0.1;
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {16};
  dial::nn::ValueFunctionConfig vc;
  vc.hidden = {16};
  auto run = [&](std::uint64_t seed) {
    dial::rl::PpoLagrangian<double> ppo(1, env.action_low(), env.action_high(), cfg, seed, pc, vc);
    dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 2, seed);
    RolloutBuffer buffer(1, 1, 1, 300);
    for (int u = 0; u < 2; ++u) {
      buffer.clear();
      collector.collect(ppo.policy(), 150, buffer);
      const Vector costs = buffer.costs().col(0);
      ppo.update(buffer, buffer.rewards(), costs);
    }
    return Vector(ppo.policy().parameters());
  };
  const Vector a = run(3), b = run(3), c = run(4);
  CHECK(a == b);
  CHECK(a != c);

  dial::rl::PpoLagrangian<double> ppo(1, env.action_low(), env.action_high(), cfg, 1, pc, vc);
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 1, 1);
  RolloutBuffer buffer(1, 1, 1, 100);
  collector.collect(ppo.policy(), 50, buffer);
  Vector costs = buffer.costs().col(0);
  CHECK_THROWS_AS(ppo.update(buffer, buffer.rewards(), Vector::Zero(3)), dial::DimensionError);
  costs(4) = std::nan("");
  CHECK_THROWS_WITH(ppo.update(buffer, buffer.rewards(), costs), Catch::Contains("cost signal"));
  const Vector wrong_extra = Vector::Zero(2);
  costs(4) = 0.0;
  CHECK_THROWS_AS(ppo.update(buffer, buffer.rewards(), costs, &wrong_extra), dial::DimensionError);
  dial::rl::PpoLagrangianConfig bad;
  bad.clip = 0.0;
  CHECK_THROWS_AS(dial::rl::PpoLagrangian<double>(1, env.action_low(), env.action_high(), bad, 1, pc, vc),
                  dial::InvalidArgument);
  // The extra coefficient reaches the policy: a large positive coefficient on log pi with zero reward and cost
  // raises the log-probability of the batch's actions.
  const Vector zeros = Vector::Zero(buffer.size());
  const Vector extra = Vector::Constant(buffer.size(), 5.0);
  Vector before(buffer.size()), after(buffer.size());
  ppo.update(buffer, zeros, zeros);  // sets the observation statistics
  ppo.policy().log_prob(buffer.observations(), buffer.actions(), before);
  dial::rl::PpoUpdateStats stats;
  ppo.prepare(buffer, zeros, zeros);
  ppo.run_epochs(buffer, 0.0, &extra, stats);
  ppo.policy().log_prob(buffer.observations(), buffer.actions(), after);
  CHECK(after.sum() > before.sum());
}

TEST_CASE("PPO-Lagrangian epochs do not allocate", "[rl]") {
  dial_test::PointEnv env;
  dial::rl::PpoLagrangianConfig cfg;
  cfg.epochs = 1;
  cfg.horizon = env.horizon;
  dial::rl::PpoLagrangian<float> ppo(1, env.action_low(), env.action_high(), cfg, 2);
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 2, 2);
  RolloutBuffer buffer(1, 1, 1, 500);
  collector.collect(ppo.policy(), 300, buffer);
  const Vector costs = buffer.costs().col(0);
  const Vector rewards = buffer.rewards();
  ppo.update(buffer, rewards, costs);  // first call sizes everything
  ppo.prepare(buffer, rewards, costs);
  dial::rl::PpoUpdateStats stats;
  bool threw = false;
  long news = 0;
  {
    const long start = dial_test::allocations();
    Eigen::internal::set_is_malloc_allowed(false);
    try {
      ppo.run_epochs(buffer, 1.0, nullptr, stats);
      buffer.clear();
      collector.collect(ppo.policy(), 300, buffer);  // the collector too (fixed-size PointEnv types)
    } catch (const std::exception&) {
      threw = true;
    }
    Eigen::internal::set_is_malloc_allowed(true);
    news = dial_test::allocations() - start;
  }
  CHECK_FALSE(threw);
  CHECK(news == 0);
  CHECK(stats.minibatches == (300 + 63) / 64);
}

TEST_CASE("PPO-Lagrangian update() of a batch of the same size allocates nothing, whatever its trajectory count",
          "[rl]") {
  // The bootstrap values are per trajectory; the trajectory count of a fixed-size batch changes where episodes end
  // early. Here the horizon goes from 40 to 7 steps, so the 300 rows hold 8, then 44 trajectories.
  for (const bool cost_critic : {true, false}) {
    dial_test::PointEnv env;
    env.unsafe_above = -0.5;  // a cost on part of the start range, so the cost returns are not all zero
    dial::rl::PpoLagrangianConfig cfg;
    cfg.epochs = 1;
    cfg.horizon = env.horizon;
    cfg.use_cost_critic = cost_critic;
    dial::rl::PpoLagrangian<float> ppo(1, env.action_low(), env.action_high(), cfg, 2);
    dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 2, 2);
    RolloutBuffer buffer(1, 1, 1, 500);
    collector.collect(ppo.policy(), 300, buffer);
    const Index first_count = buffer.trajectory_count();
    ppo.update(buffer, buffer.rewards(), buffer.costs().col(0));  // the first batch sizes everything
    for (Index i = 0; i < collector.copies(); ++i) collector.environment(i).horizon = 7;
    buffer.clear();
    collector.collect(ppo.policy(), 300, buffer);
    REQUIRE(buffer.size() == 300);
    REQUIRE(buffer.trajectory_count() > first_count);
    const Vector rewards = buffer.rewards();
    const Vector costs = buffer.costs().col(0);
    bool threw = false;
    long news = 0;
    {
      const long start = dial_test::allocations();
      Eigen::internal::set_is_malloc_allowed(false);
      try {
        ppo.update(buffer, rewards, costs);
      } catch (const std::exception&) {
        threw = true;
      }
      Eigen::internal::set_is_malloc_allowed(true);
      news = dial_test::allocations() - start;
    }
    CHECK_FALSE(threw);
    CHECK(news == 0);
    // The bootstrap values, used through their trajectory-count prefix, are the critics' values of each
    // trajectory's last next observation: the returns equal GAE on values predicted here, row by row.
    ppo.prepare(buffer, rewards, costs);
    const Index n = buffer.size();
    auto returns_of = [&](const auto& critic, const Vector& signal, double lambda, bool bootstrap) {
      auto ws = critic.make_workspace(1);
      dial::VectorOf<float> out(1);
      auto value = [&](const auto& row) {
        critic.predict(row, ws, out);
        return static_cast<double>(out(0));
      };
      Vector values(n), next(buffer.trajectory_count()), adv(n), ret(n);
      for (Index i = 0; i < n; ++i) values(i) = bootstrap ? value(buffer.observations().row(i)) : 0.0;
      for (Index k = 0; k < buffer.trajectory_count(); ++k) {
        const auto& view = buffer.trajectories()[static_cast<std::size_t>(k)];
        next(k) = bootstrap ? value(buffer.next_observations().row(view.begin + view.length - 1)) : 0.0;
      }
      dial::rl::compute_gae(buffer, signal, values, next, cfg.gamma, lambda, adv, ret);
      return ret;
    };
    const Vector reward_ret = returns_of(ppo.reward_critic(), Vector(rewards * cfg.reward_scale), cfg.gae_lambda, true);
    const Vector cost_ret =
        returns_of(ppo.cost_critic(), costs, cost_critic ? cfg.gae_lambda : 1.0, cost_critic);
    CHECK((ppo.reward_returns() - reward_ret).cwiseAbs().maxCoeff() <= 1e-5 * (1.0 + reward_ret.cwiseAbs().maxCoeff()));
    CHECK((ppo.cost_returns() - cost_ret).cwiseAbs().maxCoeff() <= 1e-5 * (1.0 + cost_ret.cwiseAbs().maxCoeff()));
  }
}

TEST_CASE("PPO-Lagrangian use_reward_advantages = false: zero reward advantages, untouched reward critic", "[rl]") {
  dial_test::PointEnv env;
  env.horizon = 20;
  dial::rl::PpoLagrangianConfig cfg;
  cfg.epochs = 2;
  cfg.horizon = 20;
  cfg.use_reward_advantages = false;
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {16};
  dial::nn::ValueFunctionConfig vc;
  vc.hidden = {16};
  dial::rl::PpoLagrangian<double> ppo(1, env.action_low(), env.action_high(), cfg, 9, pc, vc);
  dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 2, 9);
  RolloutBuffer buffer(1, 1, 1, 200);
  collector.collect(ppo.policy(), 120, buffer);
  // A loud reward signal: with reward advantages on, its (normalised) advantages would move the policy.
  dial::Generator noise(17);
  Vector rewards(buffer.size());
  for (Index i = 0; i < rewards.size(); ++i) rewards(i) = 100.0 * noise.normal();
  const Vector zeros = Vector::Zero(buffer.size());
  const Vector critic_before = ppo.reward_critic().parameters().cast<double>();
  const Vector policy_before = ppo.policy().parameters().cast<double>();

  ppo.prepare(buffer, rewards, zeros);
  CHECK(ppo.reward_advantages() == Vector::Zero(buffer.size()));
  CHECK(ppo.reward_returns() == Vector::Zero(buffer.size()));
  // kappa~ = 0, no extra, no entropy bonus: the policy gradient is exactly zero, so Adam leaves it unchanged.
  dial::rl::PpoUpdateStats stats;
  ppo.run_epochs(buffer, 0.0, nullptr, stats);
  CHECK(Vector(ppo.policy().parameters().cast<double>()) == policy_before);
  CHECK(stats.reward_value_loss == 0.0);
  // The whole update never trains the reward critic; the cost critic is trained as before.
  const Vector cost_critic_before = ppo.cost_critic().parameters().cast<double>();
  Vector costs = buffer.costs().col(0);
  costs(0) = 1.0;
  ppo.update(buffer, rewards, costs);
  CHECK(Vector(ppo.reward_critic().parameters().cast<double>()) == critic_before);
  CHECK(Vector(ppo.cost_critic().parameters().cast<double>()) != cost_critic_before);
  // The reward signal is still validated.
  rewards(3) = std::nan("");
  CHECK_THROWS_WITH(ppo.update(buffer, rewards, costs), Catch::Contains("reward signal"));

  // Control: the same batch with reward advantages on moves the policy at kappa~ = 0.
  cfg.use_reward_advantages = true;
  dial::rl::PpoLagrangian<double> on(1, env.action_low(), env.action_high(), cfg, 9, pc, vc);
  rewards(3) = 0.0;
  on.prepare(buffer, rewards, zeros);
  const Vector on_before = on.policy().parameters().cast<double>();
  dial::rl::PpoUpdateStats on_stats;
  on.run_epochs(buffer, 0.0, nullptr, on_stats);
  CHECK(Vector(on.policy().parameters().cast<double>()) != on_before);
  CHECK(on_stats.reward_value_loss > 0.0);
}

TEST_CASE("PPO-Lagrangian KL early stop: after the epoch by default, at the minibatch with kl_stop_per_minibatch",
          "[rl]") {
  dial_test::PointEnv env;
  dial::rl::PpoLagrangianConfig cfg;
  cfg.epochs = 5;
  cfg.horizon = env.horizon;
  cfg.target_kl = 1e-7;  // any step exceeds it
  dial::nn::GaussianPolicyConfig pc;
  pc.hidden = {16};
  dial::nn::ValueFunctionConfig vc;
  vc.hidden = {16};
  auto run = [&](bool per_minibatch) {
    cfg.kl_stop_per_minibatch = per_minibatch;
    dial::rl::PpoLagrangian<double> ppo(1, env.action_low(), env.action_high(), cfg, 4, pc, vc);
    dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 2, 4);
    RolloutBuffer buffer(1, 1, 1, 400);
    collector.collect(ppo.policy(), 320, buffer);
    const Vector costs = buffer.costs().col(0);
    return ppo.update(buffer, buffer.rewards(), costs);
  };
  const auto epoch_stop = run(false);
  CHECK(epoch_stop.epochs_run == 1);
  CHECK(epoch_stop.minibatches == 5);  // 320 rows / 64
  CHECK(epoch_stop.approx_kl > 1e-7);
  const auto minibatch_stop = run(true);
  CHECK(minibatch_stop.epochs_run == 1);
  CHECK(minibatch_stop.minibatches == 1);  // the first step (ratio 1, KL ~ 0) runs, the second minibatch stops
  CHECK(minibatch_stop.approx_kl > 1e-7);
  cfg.target_kl = 0.0;  // off: every epoch runs
  const auto all = run(true);
  CHECK(all.epochs_run == 5);
  CHECK(all.minibatches == 25);
}

TEST_CASE("PPO-Lagrangian with set_threads(2, 3): the networks' steps as tasks give the same bits, without allocating",
          "[rl]") {
  // run_epochs steps the policy and the critics of a minibatch as the tasks of one parallel_for; each task must
  // compute the same bits on any thread. Checked on the three task lists (policy + both critics, policy + cost
  // critic, policy alone) and with the per-minibatch KL stop, whose check runs before the tasks.
  struct Variant {
    const char* name;
    bool reward, cost_critic, per_minibatch;
    double target_kl;
  };
  const Variant variants[] = {{"policy and both critics", true, true, false, 0.02},
                              {"policy and the cost critic (reward-free)", false, true, false, 0.02},
                              {"policy alone (Monte-Carlo cost)", true, false, false, 0.02},
                              {"per-minibatch KL stop", true, true, true, 2e-4}};
  dial_test::PointEnv env;
  env.unsafe_above = 0.3;
  for (const Variant& v : variants) {
    dial::rl::PpoLagrangianConfig cfg;
    cfg.epochs = 3;
    cfg.horizon = env.horizon;
    cfg.cost_budget = 0.05;
    cfg.use_reward_advantages = v.reward;
    cfg.use_cost_critic = v.cost_critic;
    cfg.kl_stop_per_minibatch = v.per_minibatch;
    cfg.target_kl = v.target_kl;
    cfg.entropy_coef = 0.01;
    dial::nn::GaussianPolicyConfig pc;
    pc.hidden = {32, 32};
    dial::nn::ValueFunctionConfig vc;
    vc.hidden = {32, 32};
    struct Outcome {
      Vector policy, reward_critic, cost_critic;
      std::vector<double> stats;
      long news = 0;
      bool threw = false;
    };
    auto run = [&](int threads) {
      dial::set_threads(threads);
      dial::rl::PpoLagrangian<float> ppo(1, env.action_low(), env.action_high(), cfg, 11);
      dial::rl::RolloutCollector<dial_test::PointEnv> collector(env, 2, 12);
      RolloutBuffer buffer(1, 1, 1, 500);
      Vector extra;
      Outcome out;
      for (int u = 0; u < 3; ++u) {
        buffer.clear();
        collector.collect(ppo.policy(), 400, buffer);
        const Vector costs = buffer.costs().col(0);
        const Vector rewards = buffer.rewards();
        extra = Vector::LinSpaced(buffer.size(), -0.5, 0.5);
        ppo.prepare(buffer, rewards, costs);
        dial::rl::PpoUpdateStats stats;
        const long start = dial_test::allocations();
        Eigen::internal::set_is_malloc_allowed(false);
        try {
          ppo.run_epochs(buffer, 0.7, &extra, stats);
        } catch (const std::exception&) {
          out.threw = true;
        }
        Eigen::internal::set_is_malloc_allowed(true);
        if (u > 0) out.news += dial_test::allocations() - start;  // the first update sizes the workspaces
        for (double s : {stats.policy_objective, stats.reward_value_loss, stats.cost_value_loss, stats.approx_kl,
                         stats.clip_fraction, double(stats.epochs_run), double(stats.minibatches)}) {
          out.stats.push_back(s);
        }
      }
      out.policy = ppo.policy().parameters().cast<double>();
      out.reward_critic = ppo.reward_critic().parameters().cast<double>();
      out.cost_critic = ppo.cost_critic().parameters().cast<double>();
      dial::set_threads(1);
      return out;
    };
    const Outcome one = run(1);
    INFO(v.name);
    CHECK_FALSE(one.threw);
    if (v.per_minibatch) CHECK(one.stats[6] < 3 * ((400 + 63) / 64));  // the stop fired in the first update
    if (!v.reward) CHECK(one.stats[1] == 0.0);
    for (int threads : {2, 3}) {
      const Outcome many = run(threads);
      INFO(threads << " threads");
      CHECK_FALSE(many.threw);
      CHECK(many.news == 0);
      CHECK(many.stats == one.stats);
      CHECK(many.policy == one.policy);
      CHECK(many.reward_critic == one.reward_critic);
      CHECK(many.cost_critic == one.cost_critic);
    }
  }
}
