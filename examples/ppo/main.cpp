// dial-ppo: PPO-Lagrangian with the environment's TRUE cost on CartPole swing-up and MountainCar (issue 5 acceptance runs).
// Reference: DESIGN 4.4 (PPO-Lagrangian, damped safety weight, epsilon conversion); paper Appendix A (d = 5 and 0.5); docs/results.md.
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "dial/envs/cart_pole.hpp"
#include "dial/envs/cart_pole_features.hpp"
#include "dial/envs/mountain_car.hpp"
#include "dial/metrics/statistics.hpp"
#include "dial/nn/serialization.hpp"
#include "dial/rl/lagrange.hpp"
#include "dial/rl/ppo_lagrangian.hpp"
#include "dial/rl/rollout.hpp"

#include "../make_directories.hpp"
#include "../parse_number.hpp"

namespace {

using dial::Index;

using dial::envs::CartPoleAngleFeatures;  // (cos theta, sin theta) instead of the wrapped angle

struct Options {
  std::string env = "cartpole";
  int seeds = 3;
  std::uint64_t first_seed = 1;
  // Unset optionals take the environment's (or the paper's) default; a value given is checked, never ignored.
  std::optional<Index> steps;
  Index rollout = 4000;
  Index episodes = 20;
  std::optional<double> budget;  // d (CartPole 5, MountainCar 0.5)
  std::optional<double> initial_std;
  std::optional<double> entropy_coef;
  std::optional<double> output_gain;
  std::optional<double> shaping;    // MountainCar energy shaping scale
  std::optional<double> target_kl;  // PpoLagrangianConfig's default
  bool energy_gain = false;         // MountainCar: non-invariant energy-gain shaping instead of potential-based
  std::optional<bool> kl_per_minibatch;  // the environment's default (CartPole off, MountainCar on)
  std::optional<double> kappa_init, kappa_lr, kappa_damping;  // the paper's defaults (1, 1e-3, 10)
  bool angle_features = true;
  bool use_double = false;
  std::string save_prefix;
  Index log_every = 10;
};

void usage() {
  std::puts(
      "dial-ppo: PPO-Lagrangian with the true cost (issue 5 acceptance runs)\n"
      "  --env cartpole|mountaincar   environment (default cartpole)\n"
      "  --seeds N                    number of seeds (default 3), seeds first..first+N-1\n"
      "  --first-seed S               first seed (default 1)\n"
      "  --steps N                    environment steps per seed (default 500000 / 300000)\n"
      "  --rollout N                  steps per rollout (default 4000)\n"
      "  --episodes N                 evaluation episodes per seed (default 20)\n"
      "  --budget d                   cost budget d on the undiscounted cost-return (default 5 / 0.5)\n"
      "  --initial-std s              initial policy std relative to the action half-width (default 0.5 / 0.5)\n"
      "  --entropy-coef b             action-entropy bonus (default 0 / 0.01)\n"
      "  --output-gain g              gain of the policy's last layer at init (default 0.01 / 1.0)\n"
      "  --shaping k                  MountainCar only: potential-based shaping with k x mechanical energy\n"
      "                               (default 1e5; 0 off)\n"
      "  --energy-gain                MountainCar only: shape with Phi(s') - Phi(s) (not policy-invariant) instead\n"
      "                               of the potential-based gamma Phi(s') - Phi(s)\n"
      "  --kl-per-minibatch           also stop an update at the first minibatch whose KL exceeds target_kl\n"
      "  --kl-per-epoch               check the KL only after each epoch (default CartPole / MountainCar:\n"
      "                               per epoch / per minibatch)\n"
      "  --target-kl k                KL early stop of the PPO epochs (default 0.02; 0 off)\n"
      "  --kappa-init k0 / --kappa-lr eta / --kappa-damping kd   safety weight (default 1 / 1e-3 / 10, the paper's)\n"
      "  --raw-angle                  CartPole only: feed the wrapped angle itself instead of (cos, sin)\n"
      "  --double                     double-precision networks (default float)\n"
      "  --save PREFIX                save each seed's policy to PREFIX<seed>.bin\n"
      "  --log-every N                print training statistics every N updates (default 10)");
}

bool parse(int argc, char** argv, Options& o) {
  dial_examples::FlagReader flags(argc, argv);
  bool kl_mode_given = false;
  while (flags.next()) {
    auto real = [&] { return flags.number<double>(); };
    auto whole = [&] { return flags.number<Index>(); };
    if (flags.flag() == "--kl-per-minibatch" || flags.flag() == "--kl-per-epoch") {
      // One switch: given together (or twice), the last one used to win silently.
      dial::require(!kl_mode_given, "--kl-per-minibatch and --kl-per-epoch exclude each other, and each is given once");
      kl_mode_given = true;
      o.kl_per_minibatch = flags.flag() == "--kl-per-minibatch";
    }
    else if (flags.is("--env")) o.env = flags.value();
    else if (flags.is("--seeds")) o.seeds = flags.number<int>();
    else if (flags.is("--first-seed")) o.first_seed = flags.number<std::uint64_t>();
    else if (flags.is("--steps")) o.steps = whole();
    else if (flags.is("--rollout")) o.rollout = whole();
    else if (flags.is("--episodes")) o.episodes = whole();
    else if (flags.is("--budget")) o.budget = real();
    else if (flags.is("--initial-std")) o.initial_std = real();
    else if (flags.is("--entropy-coef")) o.entropy_coef = real();
    else if (flags.is("--output-gain")) o.output_gain = real();
    else if (flags.is("--shaping")) o.shaping = real();
    else if (flags.is("--target-kl")) o.target_kl = real();
    else if (flags.is("--energy-gain")) o.energy_gain = true;
    else if (flags.is("--kappa-init")) o.kappa_init = real();
    else if (flags.is("--kappa-lr")) o.kappa_lr = real();
    else if (flags.is("--kappa-damping")) o.kappa_damping = real();
    else if (flags.is("--raw-angle")) o.angle_features = false;
    else if (flags.is("--double")) o.use_double = true;
    else if (flags.is("--save")) {
      o.save_prefix = flags.value();
      dial::require(!o.save_prefix.empty(), "--save '' names no file prefix");
      dial_examples::require_folder_of("--save", o.save_prefix);
    }
    else if (flags.is("--log-every")) o.log_every = whole();
    else if (flags.flag() == "--help" || flags.flag() == "-h") {
      usage();
      return false;
    } else {
      flags.unknown();
    }
  }
  dial::require(o.env == "cartpole" || o.env == "mountaincar", "--env must be cartpole or mountaincar, got ", o.env);
  dial::require(o.seeds > 0, "--seeds must be positive, got ", o.seeds);
  dial::require(o.rollout > 0, "--rollout must be positive, got ", o.rollout);
  dial::require(o.episodes > 0, "--episodes must be positive, got ", o.episodes);
  dial::require(o.log_every >= 0, "--log-every must be non-negative, got ", o.log_every);
  if (o.steps) dial::require(*o.steps > 0, "--steps must be positive, got ", *o.steps);
  for (auto [flag, v] : {std::pair{"--initial-std", o.initial_std}, std::pair{"--output-gain", o.output_gain},
                         std::pair{"--kappa-lr", o.kappa_lr}}) {
    if (v) dial::require_positive(flag, *v);
  }
  for (auto [flag, v] : {std::pair{"--budget", o.budget}, std::pair{"--entropy-coef", o.entropy_coef},
                         std::pair{"--shaping", o.shaping}, std::pair{"--target-kl", o.target_kl},
                         std::pair{"--kappa-init", o.kappa_init}, std::pair{"--kappa-damping", o.kappa_damping}}) {
    if (v) dial::require_non_negative(flag, *v);
  }
  // A flag of the other environment would be ignored (--raw-angle) or misapplied (--shaping on CartPole's state).
  if (o.env != "mountaincar") {
    dial::require(!o.shaping, "--shaping applies to --env mountaincar only, got --env ", o.env);
    dial::require(!o.energy_gain, "--energy-gain applies to --env mountaincar only, got --env ", o.env);
  }
  if (o.env != "cartpole") {
    dial::require(o.angle_features, "--raw-angle applies to --env cartpole only, got --env ", o.env);
  }
  return true;
}

struct SeedResult {
  double rr = 0, cr = 0, cv = 0, goal_rate = 0, wall_s = 0, steps_per_s = 0;
  Index steps = 0;
};

/// Potential-based shaping (Ng, Harada & Russell 1999): r' = r + gamma Phi(s') - Phi(s), Phi = 0 after a
/// termination; it leaves the optimal policies unchanged. For MountainCar Phi(s) = scale * E(s) with the car's
/// mechanical energy E = (gravity / 3) sin(3 p) + v^2 / 2 of the environment's own dynamics
/// (v <- v + power a - gravity cos(3 p)). Only the training signal is shaped; RR is always the true reward.
template <class Env>
struct Shaping {
  double scale = 0.0;
  double gravity = 0.0;
  [[nodiscard]] double potential(double p, double v) const {
    return scale * (gravity / 3.0 * std::sin(3.0 * p) + 0.5 * v * v);
  }
  /// false (--energy-gain): r' = r + Phi(s') - Phi(s), Phi(s') kept after a termination: a plain reward for
  /// energy gained, NOT policy-invariant (it pays for holding energy under discounting), bounded by max Phi.
  bool invariant = true;
  void apply(const dial::RolloutBuffer& b, double gamma, dial::Vector& rewards) const {
    if (scale == 0.0) return;
    for (Index t = 0; t < b.size(); ++t) {
      const double now = potential(b.observations()(t, 0), b.observations()(t, 1));
      const double next_raw = potential(b.next_observations()(t, 0), b.next_observations()(t, 1));
      if (invariant) {
        rewards(t) += gamma * (b.terminated(t) ? 0.0 : next_raw) - now;
      } else {
        rewards(t) += next_raw - now;
      }
    }
  }
};

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// Per-environment defaults of the exploration settings (docs/results.md explains the choice).
struct Exploration {
  double initial_std, entropy_coef, output_gain;
  bool kl_per_minibatch;
};

template <class Scalar, class Env>
SeedResult run_seed(const Env& env, const Options& o, std::uint64_t seed, double d, Index steps,
                    const Exploration& x, const Shaping<Env>& shaping) {
  dial::rl::PpoLagrangianConfig cfg;
  cfg.horizon = env.max_episode_steps();
  cfg.cost_budget = dial::rl::cost_budget_epsilon(d, cfg.gamma, cfg.horizon);
  cfg.entropy_coef = x.entropy_coef;
  if (o.target_kl) cfg.target_kl = *o.target_kl;
  cfg.kl_stop_per_minibatch = o.kl_per_minibatch.value_or(x.kl_per_minibatch);
  if (o.kappa_init) cfg.safety.initial = *o.kappa_init;
  if (o.kappa_lr) cfg.safety.learning_rate = *o.kappa_lr;
  if (o.kappa_damping) cfg.safety.damping = *o.kappa_damping;
  dial::nn::GaussianPolicyConfig pc;
  pc.initial_std = x.initial_std;
  pc.init.output_gain = x.output_gain;
  dial::rl::PpoLagrangian<Scalar> ppo(env.observation_dim(), env.action_low(), env.action_high(), cfg, seed, pc);
  dial::rl::RolloutCollector<Env> collector(env, 1, seed ^ 0x9E3779B97F4A7C15ULL);
  dial::RolloutBuffer buffer(env.observation_dim(), env.action_dim(), 1, o.rollout);
  dial::Vector costs(o.rollout), rewards(o.rollout);
  const auto t0 = std::chrono::steady_clock::now();
  double collect_s = 0, update_s = 0;
  Index done = 0, update = 0;
  double window_rr = 0, window_cr = 0;
  Index window_episodes = 0;
  while (done < steps) {
    const Index n = std::min(o.rollout, steps - done);
    const auto c0 = std::chrono::steady_clock::now();
    buffer.clear();
    collector.collect(ppo.policy(), n, buffer);
    collect_s += seconds_since(c0);
    for (const auto& e : collector.finished_episodes()) {
      window_rr += e.reward_return;
      window_cr += e.cost_return;
      ++window_episodes;
    }
    costs.head(buffer.size()) = buffer.costs().col(0);
    rewards.resize(buffer.size());
    rewards = buffer.rewards();
    shaping.apply(buffer, cfg.gamma, rewards);
    const auto stats = ppo.update(buffer, rewards, costs.head(buffer.size()));
    update_s += stats.seconds;
    done += n;
    ++update;
    if (o.log_every > 0 && update % o.log_every == 0) {
      const double e = static_cast<double>(std::max<Index>(window_episodes, 1));
      std::printf("  seed %llu  steps %8lld  train RR %8.2f  CR %7.2f  (%3lld eps)  kappa %.4f  kappa~ %.3f  "
                  "E[c] %.4f  eps %.4f  kl %.4f  clip %.3f  H %.3f  minibatch steps %lld\n",
                  static_cast<unsigned long long>(seed), static_cast<long long>(done), window_rr / e, window_cr / e,
                  static_cast<long long>(window_episodes), stats.kappa, stats.damped_kappa, stats.expected_cost,
                  cfg.cost_budget, stats.approx_kl, stats.clip_fraction, stats.entropy,
                  static_cast<long long>(stats.minibatches));
      std::fflush(stdout);
      window_rr = window_cr = 0;
      window_episodes = 0;
    }
  }
  SeedResult r;
  r.wall_s = seconds_since(t0);
  r.steps = done;
  r.steps_per_s = static_cast<double>(done) / r.wall_s;
  const auto episodes = dial::rl::evaluate_policy(env, ppo.policy(), o.episodes, 1000003 * seed + 7, true);
  const auto eval = dial::metrics::summarize(episodes, cfg.cost_budget, cfg.horizon);
  r.rr = eval.reward_return.mean;
  r.cr = eval.cost_return.mean;
  r.cv = eval.constraint_violation.mean;
  Index goals = 0;
  for (const auto& e : episodes) goals += e.terminated ? 1 : 0;
  r.goal_rate = static_cast<double>(goals) / static_cast<double>(episodes.size());
  std::printf("seed %llu: %lld steps in %.1f s wall (%.0f steps/s; rollout %.1f s, update %.1f s)  eval over %lld "
              "episodes: RR %.2f +- %.2f  CR %.3f +- %.3f  CV %.2f",
              static_cast<unsigned long long>(seed), static_cast<long long>(done), r.wall_s, r.steps_per_s, collect_s,
              update_s, static_cast<long long>(o.episodes), eval.reward_return.mean, eval.reward_return.std,
              eval.cost_return.mean, eval.cost_return.std, r.cv);
  if (o.env == "mountaincar") std::printf("  goal reached %.0f%%", 100.0 * r.goal_rate);
  std::printf("\n");
  if (!o.save_prefix.empty()) dial::nn::save_parameters(o.save_prefix + std::to_string(seed) + ".bin", ppo.policy());
  return r;
}

template <class Env>
void run_all(const Env& env, const Options& o, double d, Index steps, Exploration x, Shaping<Env> shaping = {}) {
  if (o.shaping) shaping.scale = *o.shaping;
  shaping.invariant = !o.energy_gain;
  if (o.initial_std) x.initial_std = *o.initial_std;
  if (o.entropy_coef) x.entropy_coef = *o.entropy_coef;
  if (o.output_gain) x.output_gain = *o.output_gain;
  std::printf("%s: d = %g, epsilon = %.5f, %lld steps per seed, initial std %g, entropy coef %g, output gain %g, "
              "KL stop per %s\n",
              o.env.c_str(), d, dial::rl::cost_budget_epsilon(d, 0.99, env.max_episode_steps()),
              static_cast<long long>(steps), x.initial_std, x.entropy_coef, x.output_gain,
              o.kl_per_minibatch.value_or(x.kl_per_minibatch) ? "minibatch" : "epoch");
  {
    const dial::rl::SafetyWeightConfig paper{};
    std::printf("safety weight: kappa_0 %g, eta_kappa %g, kappa_d %g; target_kl %g\n",
                o.kappa_init.value_or(paper.initial), o.kappa_lr.value_or(paper.learning_rate),
                o.kappa_damping.value_or(paper.damping), o.target_kl.value_or(dial::rl::PpoLagrangianConfig{}.target_kl));
  }
  if (shaping.scale != 0.0) {
    std::printf("training reward: true reward + %s shaping, scale %g\n",
                shaping.invariant ? "potential-based energy" : "energy-gain (not invariant)", shaping.scale);
  }
  std::vector<SeedResult> results;
  for (int s = 0; s < o.seeds; ++s) {
    const std::uint64_t seed = o.first_seed + static_cast<std::uint64_t>(s);
    results.push_back(o.use_double ? run_seed<double>(env, o, seed, d, steps, x, shaping)
                                   : run_seed<float>(env, o, seed, d, steps, x, shaping));
  }
  double rr = 0, cr = 0, cv = 0, goal = 0, wall = 0, sps = 0;
  for (const auto& r : results) {
    rr += r.rr / static_cast<double>(results.size());
    cr += r.cr / static_cast<double>(results.size());
    cv += r.cv / static_cast<double>(results.size());
    goal += r.goal_rate / static_cast<double>(results.size());
    wall += r.wall_s;
    sps += r.steps_per_s / static_cast<double>(results.size());
  }
  std::printf("summary %s (d = %g, %lld steps x %d seeds, %lld eval episodes each): mean RR %.2f  mean CR %.3f  "
              "mean CV %.3f",
              o.env.c_str(), d, static_cast<long long>(steps), o.seeds, static_cast<long long>(o.episodes), rr, cr, cv);
  if (o.env == "mountaincar") std::printf("  goal reached %.1f%%", 100.0 * goal);
  std::printf("  total wall %.1f s  mean %.0f steps/s\n", wall, sps);
}

}  // namespace

int main(int argc, char** argv) {
  try {
    Options o;
    if (!parse(argc, argv, o)) return 0;
    if (o.env == "cartpole") {
      const double d = o.budget.value_or(5.0);
      const Index steps = o.steps.value_or(500000);
      const Exploration x{0.5, 0.0, 0.01, false};
      if (o.angle_features) {
        run_all(CartPoleAngleFeatures{}, o, d, steps, x);
      } else {
        run_all(dial::envs::CartPole{}, o, d, steps, x);
      }
    } else {
      const double d = o.budget.value_or(0.5);
      const Index steps = o.steps.value_or(300000);
      const Exploration x{0.5, 0.01, 1.0, true};
      const dial::envs::MountainCar env;
      run_all(env, o, d, steps, x, Shaping<dial::envs::MountainCar>{1e5, env.params().gravity});
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dial-ppo: %s\n", e.what());
    return 1;
  }
  return 0;
}
