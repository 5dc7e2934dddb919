// Downstream smoke test: include the umbrella header, roll out an environment, check the concepts.
#include <dial/dial.hpp>

#include <cstdio>

static_assert(dial::Environment<dial::envs::CartPole>);

int main() {
  dial::envs::CartPole env;
  dial::Generator gen(1);
  env.reset(gen);
  double ret = 0.0;
  for (int t = 0; t < 10; ++t) ret += env.step(dial::envs::CartPole::Action::Constant(0.5)).reward;
  std::printf("dial %s downstream ok: return %.6f\n", dial::version_string, ret);
  return ret > 0.0 ? 0 : 1;
}
