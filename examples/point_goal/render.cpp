// dial-point-goal-render: draws a seeded PointGoal layout (and optionally a few random steps) to a PNG file.
// Reference: ENVIRONMENTS.md section 4; docs/environments.md (PointGoal).
#include <dial/envs/point_goal.hpp>
#include <dial/io/point_goal_render.hpp>

#include "../make_directories.hpp"
#include "../parse_number.hpp"

#include <cstdio>
#include <cstdlib>
#include <string>

int main(int argc, char** argv) try {
  std::uint64_t seed = 0;
  int steps = 0;
  std::string out = "point_goal.png";
  dial_examples::FlagReader flags(argc, argv);
  while (flags.next()) {
    if (flags.flag() == "--help" || flags.flag() == "-h") {
      std::printf("usage: dial-point-goal-render [--seed S] [--steps N (random actions before drawing)] [--out FILE]\n");
      return 0;
    }
    if (flags.is("--seed")) {
      seed = flags.number<std::uint64_t>();
    } else if (flags.is("--steps")) {
      steps = flags.number<int>();
      dial::require(steps >= 0, "--steps must be non-negative, got ", steps);
    } else if (flags.is("--out")) {
      out = flags.value();
      dial::require(!out.empty(), "--out '' names no file");
      dial_examples::require_folder_of("--out", out);
    } else {
      flags.unknown();
    }
  }
  dial::envs::PointGoal env;
  dial::Generator gen(seed);
  env.reset(gen);
  double cost = 0.0;
  int taken = 0;  // the episode may end (PointGoal truncates at max_episode_steps) before --steps
  while (taken < steps) {
    const auto s = env.step(Eigen::Vector2d(gen.uniform(-1.0, 1.0), gen.uniform(-1.0, 1.0)));
    ++taken;
    cost += s.cost(0);
    if (s.done()) break;
  }
  dial::io::write_point_goal_png(out, env);
  const std::string early =
      taken < steps ? " (the episode ended there; --steps " + std::to_string(steps) + " asked for more)" : "";
  std::printf("wrote %s (seed %llu, %d steps%s, cost %.0f, goal distance %.3f)\n", out.c_str(),
              static_cast<unsigned long long>(seed), taken, early.c_str(), cost, env.goal_distance());
  return 0;
} catch (const std::exception& e) {
  std::fprintf(stderr, "dial-point-goal-render: %s\n", e.what());
  return 2;
}
