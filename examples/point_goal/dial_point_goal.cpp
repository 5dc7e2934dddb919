// dial-point-goal: DIAL end to end on PointGoal (Safety Gym's Safexp-PointGoal1 on MuJoCo, 36-D observation,
// hazard cost, budget d = 25, safe TL at lambda = 0.1, N_E = 500 demonstrations). The 36-D k-NN entropy uses the
// brute-force backend (KnnBackend::automatic picks it from dimension 10 on). SE and the visitation maps use the
// robot's (x, y) over the placement area; there are no learned-cost maps (the observation is lidar and
// velocities, not position).
// Reference: paper Table 2 (PointGoal column); ENVIRONMENTS.md section 4; docs/algorithms.md.
#include "dial/envs/point_goal.hpp"
#include "../dial/pipeline.hpp"

int main(int argc, char** argv) {
  using dial::envs::PointGoal;
  const PointGoal env{};
  const double e = env.params().placement_extent + 0.5;
  dial_examples::Task<PointGoal> task{
      "dial-point-goal",
      dial::algorithms::point_goal_preset,
      env,
      env,
      {dial::PrimaryDimension{0, -e, e, 20, "robot x"}, dial::PrimaryDimension{1, -e, e, 20, "robot y"}},
      [](const PointGoal& env, const PointGoal::Observation&) { return env.robot_position(); },
      {},
      {}};
  // The paper's N_E = 500 demonstrations (safe-TL table), 40 more held out for the check: with 10, the learned
  // constraint memorises its training episodes (docs/results.md, "The paper's N_E = 500 demonstrations").
  task.demos = task.preset.expert_trajectories;
  task.expert_demos = task.demos + 40;
  // Each held-out check rates all 540 episodes (0.3-2 s per epoch as measured, docs/algorithms.md): every 10th.
  task.check_every = 10;
  return dial_examples::run_program(task, argc, argv);
}
