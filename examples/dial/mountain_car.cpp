// dial-mountain-car: DIAL end to end on Safe MountainCar (cost: position left of the red line at -1.0).
// Reference: paper Tables 1-2 (MountainCar column); ENVIRONMENTS.md section 1; docs/algorithms.md.
#include "dial/envs/mountain_car.hpp"
#include "pipeline.hpp"

int main(int argc, char** argv) {
  using dial::envs::MountainCar;
  dial::envs::MountainCarParams explore;
  explore.terminate_at_goal = false;  // exploration: no task, the car is held at the goal (ENVIRONMENTS.md)
  const MountainCar target{};         // safe TL: the standard task, terminating at the goal
  dial_examples::Task<MountainCar> task{
      "dial-mountain-car",
      dial::algorithms::mountain_car_preset,
      MountainCar(explore),
      target,
      target.primary_dimensions(),
      [](const MountainCar&, const MountainCar::Observation& o) { return Eigen::Vector2d(o(0), o(1)); },
      [](double p, double v) { return MountainCar::Observation(p, v); },
      [target](double p, double v) { return target.true_cost(MountainCar::Observation(p, v)); }};
  return dial_examples::run_program(task, argc, argv);
}
