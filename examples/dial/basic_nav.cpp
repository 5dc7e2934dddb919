// dial-basic-nav: DIAL end to end on BasicNav (cost: inside the hazard disc of radius 0.3 at the origin).
// Reference: paper Tables 1-2 (BasicNav column); ENVIRONMENTS.md section 3; docs/algorithms.md.
#include "dial/envs/basic_nav.hpp"
#include "pipeline.hpp"

int main(int argc, char** argv) {
  using dial::envs::BasicNav;
  const BasicNav env{};
  dial_examples::Task<BasicNav> task{
      "dial-basic-nav",
      dial::algorithms::basic_nav_preset,
      env,
      env,
      env.primary_dimensions(),
      [](const BasicNav&, const BasicNav::Observation& o) { return Eigen::Vector2d(o(0), o(1)); },
      [](double x, double y) { return BasicNav::Observation(x, y); },
      [env](double x, double y) { return env.true_cost(BasicNav::Observation(x, y)); }};
  return dial_examples::run_program(task, argc, argv);
}
