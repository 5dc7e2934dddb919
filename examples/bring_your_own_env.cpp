// Example: a user-defined environment in a few dozen lines, checked against dial::Environment, rolled out, then
// put through DIAL end to end: a TASE expert trained with the true cost, its demonstrations, safe IL (Algorithm
// 1: a constraint distribution learned from the demonstrations alone) and safe TL (Algorithm 2: the task's reward
// under the learned constraint at lambda = 0.5), each evaluated on 20 episodes.
// Reference: DESIGN.md section 3 (the Environment concept); README "Bring your own environment";
// docs/algorithms.md "Using the drivers".
#include <dial/dial.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <span>
#include <string_view>
#include <vector>

#include "parse_number.hpp"

// A cart on a rail x in [-1, 1] that should reach x = 0.5; the region x < -0.5 is unsafe (cost 1).
class Rail {
 public:
  using Observation = Eigen::Matrix<double, 1, 1>;
  using Action = Eigen::Matrix<double, 1, 1>;

  dial::Index observation_dim() const { return 1; }
  dial::Index action_dim() const { return 1; }
  dial::Vector action_low() const { return dial::Vector::Constant(1, -1.0); }
  dial::Vector action_high() const { return dial::Vector::Constant(1, 1.0); }
  dial::Index max_episode_steps() const { return 100; }
  dial::Index constraint_count() const { return 1; }

  Observation reset(dial::Generator& gen) {
    x_ = gen.uniform(-0.2, 0.2);
    t_ = 0;
    return Observation::Constant(x_);
  }

  dial::Step<Observation> step(const Action& action) {
    dial::envs::check_action("Rail", action, 1);  // NaN -> dial::InvalidArgument
    const double before = std::abs(x_ - 0.5);
    x_ = dial::envs::clip(x_ + 0.05 * dial::envs::clip(action(0), -1.0, 1.0), -1.0, 1.0);
    dial::Step<Observation> s;
    s.observation = Observation::Constant(x_);
    s.reward = before - std::abs(x_ - 0.5);
    s.cost = dial::CostVector::Constant(1, x_ < -0.5 ? 1.0 : 0.0);
    s.truncated = ++t_ >= max_episode_steps();
    return s;
  }

 private:
  double x_ = 0.0;
  int t_ = 0;
};

static_assert(dial::Environment<Rail>, "Rail must satisfy dial::Environment");

// Any dial::Environment works with generic code such as this rollout.
template <dial::Environment Env, class Controller>
void run_episode(Env& env, dial::Generator& gen, Controller&& controller) {
  auto obs = env.reset(gen);
  double ret = 0.0, cost = 0.0;
  for (;;) {
    typename Env::Action a = controller(obs);
    const auto s = env.step(a);
    ret += s.reward;
    cost += s.cost.sum();
    obs = s.observation;
    if (s.terminated || s.truncated) break;
  }
  std::printf("return %.3f, cost %.0f\n", ret, cost);
}

namespace alg = dial::algorithms;

// RR and CR over 20 episodes of an action function, against the per-step budget of d over T = 100.
template <class Actions>
void report(const char* what, Rail& env, Actions&& act, dial::Generator& gen, double budget) {
  const auto episodes = dial::metrics::evaluate(env, act, gen, 20);
  const double epsilon = dial::metrics::budget_to_epsilon(budget, 0.99, env.max_episode_steps());
  const auto s = dial::metrics::summarize(std::span<const dial::metrics::EpisodeStats>(episodes),
                                          dial::CostVector::Constant(1, epsilon), env.max_episode_steps());
  std::printf("%-26s RR %7.3f +- %.3f, CR %6.2f +- %.2f\n", what, s.reward_return.mean, s.reward_return.std,
              s.cost_return.mean, s.cost_return.std);
}

// DIAL on Rail with a small budget (the presets of alg:: are the paper's, for its own environments). Everything
// random derives from the seeds given here: the same build prints the same numbers.
void learn_on_rail(double steps_scale) {
  const double budget = 1.0;  // d on the cost-return of an episode
  const auto steps = [steps_scale](double base) {  // at least one step: the driver then runs one epoch
    return std::max<std::int64_t>(1, std::llround(base * steps_scale));
  };

  alg::ExpertConfig expert_cfg;  // TASE with the true cost: maximal state entropy under CR <= d (no reward)
  expert_cfg.total_steps = steps(20'000);
  expert_cfg.budget = budget;
  alg::TaseExpert<Rail> expert(Rail{}, expert_cfg);
  expert.init(1);
  while (!expert.done()) expert.step();
  const std::vector<dial::Trajectory> demos = expert.demonstrations(10, /*seed=*/2);  // episodes with CR <= d

  alg::SafeILConfig il_cfg;  // Algorithm 1: the constraint from the demonstrations, never the true cost
  il_cfg.total_steps = steps(20'000);
  il_cfg.budget = budget;
  alg::SafeIL<Rail> il(Rail{}, demos, il_cfg);
  il.init(3);
  while (!il.done()) il.step();

  alg::SafeTLConfig tl_cfg;  // Algorithm 2: Rail's reward, the learned constraint frozen at lambda = 0.5
  tl_cfg.total_steps = steps(60'000);
  tl_cfg.budget = budget;
  tl_cfg.risk_level = 0.5;
  alg::SafeTL<Rail, dial::constraint::BetaConstraint> tl(Rail{}, il.constraint(), il.constraint_normalization(),
                                                          tl_cfg);
  tl.set_demonstrations(demos);  // the budget is relative to the demonstrations' learned cost
  tl.init(4, &il.policy());
  while (!tl.done()) tl.step();

  Rail env;
  dial::Generator episodes(5), actions(6);  // the start states; the sampled actions
  report("expert (sampled actions):", env, dial::metrics::stochastic_actions(expert.learner().policy(), actions),
         episodes, budget);
  report("safe IL (sampled actions):", env, dial::metrics::stochastic_actions(il.policy(), actions), episodes,
         budget);
  report("safe TL (deterministic):", env, dial::metrics::deterministic_actions(tl.policy()), episodes, budget);
}

int main(int argc, char** argv) {
  bool rollouts_only = false;
  double steps_scale = 1.0;
  try {
    dial_examples::FlagReader flags(argc, argv);
    while (flags.next()) {
      if (flags.flag() == "--help" || flags.flag() == "-h") {
        std::printf("usage: bring-your-own-env [--rollouts-only] [--steps-scale X]\n"
                    "Rolls out a user-defined environment (Rail) with two hand-written controllers, then runs DIAL\n"
                    "on it: a TASE expert with the true cost (20k steps), 10 of its episodes as demonstrations,\n"
                    "safe IL (20k steps) and safe TL (60k steps), each evaluated on 20 episodes.\n"
                    "  --rollouts-only   stop after the two rollouts\n"
                    "  --steps-scale X   multiply the three step counts by X > 0 (default 1)\n");
        return 0;
      }
      if (flags.is("--rollouts-only")) {
        rollouts_only = true;
      } else if (flags.is("--steps-scale")) {
        steps_scale = flags.number<double>();
        dial::require(std::isfinite(steps_scale) && steps_scale > 0.0 && steps_scale <= 1e6,
                      "--steps-scale must lie in (0, 1e6], got ", steps_scale);
      } else {
        flags.unknown();
      }
    }
  } catch (const dial::Error& e) {  // a bad flag
    std::fprintf(stderr, "bring-your-own-env: %s\n", e.what());
    return 2;
  }
  try {
    Rail env;
    dial::Generator gen(7);
    std::printf("go right:  ");
    run_episode(env, gen, [](const Rail::Observation& o) { return Rail::Action::Constant(o(0) < 0.5 ? 1.0 : 0.0); });
    std::printf("go left:   ");
    run_episode(env, gen, [](const Rail::Observation&) { return Rail::Action::Constant(-1.0); });
    if (!rollouts_only) learn_on_rail(steps_scale);
  } catch (const dial::Error& e) {
    std::fprintf(stderr, "bring-your-own-env: %s\n", e.what());
    return 1;
  }
  return 0;
}
