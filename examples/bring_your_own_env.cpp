// Example: a user-defined environment in a few dozen lines, checked against dial::Environment and rolled out.
// Reference: DESIGN.md section 3 (the Environment concept); README "Bring your own environment".
#include <dial/dial.hpp>

#include <cstdio>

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

int main() {
  Rail env;
  dial::Generator gen(7);
  std::printf("go right:  ");
  run_episode(env, gen, [](const Rail::Observation& o) { return Rail::Action::Constant(o(0) < 0.5 ? 1.0 : 0.0); });
  std::printf("go left:   ");
  run_episode(env, gen, [](const Rail::Observation&) { return Rail::Action::Constant(-1.0); });
  return 0;
}
