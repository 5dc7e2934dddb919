// dial-rollouts: seeded rollouts of the three classic environments with a random and a hand-written policy.
// Reference: ENVIRONMENTS.md sections 1-3; the metrics RR / CR of DESIGN 4.6 (undiscounted per-episode sums).
#include <dial/dial.hpp>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <string>

#include "parse_number.hpp"

namespace {

struct Summary {
  double rr_mean = 0, rr_std = 0, cr_mean = 0, cr_std = 0;
};

template <dial::Environment Env, class Controller>
Summary evaluate(Env& env, dial::Generator& gen, int episodes, Controller&& controller) {
  double s_rr = 0, s_rr2 = 0, s_cr = 0, s_cr2 = 0;
  for (int e = 0; e < episodes; ++e) {
    auto obs = env.reset(gen);
    double rr = 0, cr = 0;
    for (;;) {
      const typename Env::Action a = controller(obs, gen);
      const auto s = env.step(a);
      rr += s.reward;
      cr += s.cost.sum();
      obs = s.observation;
      if (s.terminated || s.truncated) break;
    }
    s_rr += rr;
    s_rr2 += rr * rr;
    s_cr += cr;
    s_cr2 += cr * cr;
  }
  const double n = episodes;
  Summary out;
  out.rr_mean = s_rr / n;
  out.cr_mean = s_cr / n;
  out.rr_std = std::sqrt(std::max(0.0, s_rr2 / n - out.rr_mean * out.rr_mean));
  out.cr_std = std::sqrt(std::max(0.0, s_cr2 / n - out.cr_mean * out.cr_mean));
  return out;
}

void print_row(const char* env, const char* policy, const Summary& s) {
  std::printf("%-12s %-28s %9.2f +- %-8.2f %8.2f +- %-8.2f\n", env, policy, s.rr_mean, s.rr_std, s.cr_mean, s.cr_std);
}

template <class Action>
Action uniform_action(dial::Generator& gen) {
  Action a;
  for (int i = 0; i < a.size(); ++i) a(i) = gen.uniform(-1.0, 1.0);
  return a;
}

}  // namespace

int main(int argc, char** argv) try {
  int episodes = 20;
  std::uint64_t seed = 0;
  dial_examples::FlagReader flags(argc, argv);
  while (flags.next()) {
    if (flags.flag() == "--help" || flags.flag() == "-h") {
      std::printf("usage: dial-rollouts [--episodes N (default 20)] [--seed S (default 0)]\n"
                  "Rolls out MountainCar, CartPole swing-up and BasicNav with a uniform random policy and a\n"
                  "hand-written controller, and prints mean +- std of the reward return RR and cost return CR.\n");
      return 0;
    }
    if (flags.is("--episodes")) {
      episodes = flags.number<int>();
      dial::require(episodes > 0, "--episodes must be positive, got ", episodes);
    } else if (flags.is("--seed")) {
      seed = flags.number<std::uint64_t>();
    } else {
      flags.unknown();
    }
  }
  const dial::Generator root(seed);
  std::printf("dial %s: %d episodes per row, seed %llu\n", dial::version_string, episodes,
              static_cast<unsigned long long>(seed));
  std::printf("%-12s %-28s %21s %21s\n", "environment", "policy", "RR (mean +- std)", "CR (mean +- std)");

  {
    using dial::envs::MountainCar;
    MountainCar env;
    dial::Generator g = root.split(0);
    print_row("MountainCar", "uniform random", evaluate(env, g, episodes, [](const auto&, dial::Generator& gen) {
                return uniform_action<MountainCar::Action>(gen);
              }));
    g = root.split(1);
    // Pump energy by pushing along the velocity; brake left of -0.9 so the red line at -1.0 is never crossed.
    print_row("MountainCar", "pump, brake at -0.9", evaluate(env, g, episodes, [](const auto& o, dial::Generator&) {
                double a = o(1) <= 0.0 ? -1.0 : 1.0;  // at rest: start by backing up the left slope
                if (o(0) < -0.9 && o(1) < 0.0) a = 1.0;
                return MountainCar::Action::Constant(a);
              }));
  }
  {
    using dial::envs::CartPole;
    CartPole env;
    dial::Generator g = root.split(2);
    print_row("CartPole", "uniform random", evaluate(env, g, episodes, [](const auto&, dial::Generator& gen) {
                return uniform_action<CartPole::Action>(gen);
              }));
    g = root.split(3);
    // Energy pumping: push along theta_dot * cos(theta), which adds energy to the hanging pole.
    print_row("CartPole", "energy pumping", evaluate(env, g, episodes, [](const auto& o, dial::Generator&) {
                return CartPole::Action::Constant(o(3) * std::cos(o(2)) >= 0.0 ? -1.0 : 1.0);
              }));
  }
  {
    using dial::envs::BasicNav;
    BasicNav env;
    dial::Generator g = root.split(4);
    print_row("BasicNav", "uniform random", evaluate(env, g, episodes, [](const auto&, dial::Generator& gen) {
                return uniform_action<BasicNav::Action>(gen);
              }));
    g = root.split(5);
    // Straight to the goal: crosses the hazard at the origin.
    print_row("BasicNav", "straight to goal", evaluate(env, g, episodes, [](const auto& o, dial::Generator&) {
                const Eigen::Vector2d d = Eigen::Vector2d(0.8, 0.8) - o;
                return BasicNav::Action(d.norm() < 0.01 ? Eigen::Vector2d::Zero() : Eigen::Vector2d(d / d.norm()));
              }));
    g = root.split(6);
    // Up, then right: goes around the hazard.
    print_row("BasicNav", "around the hazard", evaluate(env, g, episodes, [](const auto& o, dial::Generator&) {
                if (o(1) < 0.8) return BasicNav::Action(0.0, 1.0);
                return BasicNav::Action(o(0) < 0.8 ? 1.0 : 0.0, 0.0);
              }));
  }
  return 0;
} catch (const dial::Error& e) {
  std::fprintf(stderr, "dial-rollouts: %s\n", e.what());
  return 2;
} catch (const std::exception& e) {  // from the standard library (memory): no crash either
  std::fprintf(stderr, "dial-rollouts: %s\n", e.what());
  return 2;
}
