// The tiny BasicNav of the driver tests (tests/algorithms, tests/baselines): a 40-step episode of 0.05-long steps,
// hand-made demonstrations around the hazard, and the count of a driver's allocations after its first epoch.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <vector>

#include "dial/core/random.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/envs/basic_nav.hpp"

#include "allocation_counter.hpp"

namespace dial_test {

/// BasicNav with episodes of `max_episode_steps` steps of length 0.05.
inline dial::envs::BasicNav tiny_nav(int max_episode_steps = 40) {
  dial::envs::BasicNavParams p;
  p.max_episode_steps = max_episode_steps;
  p.step_size = 0.05;
  return dial::envs::BasicNav(p);
}

/// `count` demonstrations: from the start, around the hazard through (0.8, -0.8) towards the goal. Episode e starts
/// from Generator(seed).split(e).
inline std::vector<dial::Trajectory> hand_demonstrations(const dial::envs::BasicNav& prototype, int count,
                                                         std::uint64_t seed = 77) {
  std::vector<dial::Trajectory> out;
  const dial::Generator root(seed);
  for (int e = 0; e < count; ++e) {
    auto env = prototype;
    dial::Generator gen = root.split(static_cast<std::uint64_t>(e));
    dial::RolloutBuffer b(2, 2, 1, env.max_episode_steps());
    auto obs = env.reset(gen);
    for (;;) {
      const Eigen::Vector2d waypoint = obs(0) < 0.7 && obs(1) < -0.5 ? Eigen::Vector2d(0.8, -0.8)
                                                                     : Eigen::Vector2d(0.8, 0.8);
      Eigen::Vector2d a = waypoint - obs;
      if (a.norm() > 1e-9) a /= a.norm();
      const auto s = env.step(a);
      b.push(obs, a, s);
      if (s.terminated || s.truncated) break;
      obs = s.observation;
    }
    out.push_back(b.to_trajectory(0));
  }
  return out;
}

/// One hand demonstration per entry, on tiny_nav(entry): cut at that many steps unless it reaches the goal first
/// (callers check the lengths they rely on), so that draws of them differ in total length.
inline std::vector<dial::Trajectory> demonstrations_of_lengths(std::initializer_list<int> lengths) {
  std::vector<dial::Trajectory> out;
  for (const int steps : lengths) out.push_back(hand_demonstrations(tiny_nav(steps), 1).front());
  return out;
}

/// Runs a driver's first epoch, then returns the allocations of the epochs after it, until done().
template <class Driver>
long allocations_after_the_first_epoch(Driver& driver) {
  (void)driver.step();
  return allocations_during([&] {
    while (!driver.done()) (void)driver.step();
  });
}

}  // namespace dial_test
