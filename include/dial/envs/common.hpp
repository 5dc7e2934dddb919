// Shared pieces of the shipped environments: action validation and clipping, angle wrapping, episode bookkeeping.
// Reference: Gymnasium step semantics (ClipAction wrapper, TimeLimit truncation); DESIGN.md section 3.
#pragma once

#include <cmath>
#include <numbers>
#include <string_view>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"

namespace dial::envs {

/// Throws DimensionError for a wrong-size action and InvalidArgument for a NaN entry, naming the environment.
/// Infinite entries are allowed: they are clipped to the box like any other out-of-range value.
template <class Derived>
void check_action(std::string_view env_name, const Eigen::MatrixBase<Derived>& action, Index expected_dim) {
  if (action.size() != expected_dim) {
    throw DimensionError(message(env_name, ": action has dimension ", action.size(), ", expected ", expected_dim));
  }
  for (Index i = 0; i < action.size(); ++i) {
    if (std::isnan(action(i))) throw InvalidArgument(message(env_name, ": action entry ", i, " is NaN"));
  }
}

/// x clipped to [low, high].
inline double clip(double x, double low, double high) noexcept { return x < low ? low : (x > high ? high : x); }

/// Angle wrapped to (-pi, pi].
inline double wrap_angle(double theta) noexcept {
  constexpr double two_pi = 2.0 * std::numbers::pi;
  double r = std::fmod(theta + std::numbers::pi, two_pi);
  if (r <= 0.0) r += two_pi;
  return r - std::numbers::pi;
}

/// Counts the steps of an episode and enforces reset-before-step and no-step-after-end.
class EpisodeClock {
 public:
  void start() noexcept {
    steps_ = 0;
    running_ = true;
    started_ = true;
  }
  /// Call at the top of step(): throws when no episode is running.
  void require_running(std::string_view env_name) const {
    if (!running_) {
      throw Error(message(env_name, ": step() called ", started_ ? "after the episode ended" : "before reset()",
                          "; call reset(generator) first"));
    }
  }
  /// Advances one step; returns whether the time limit T is reached (truncation unless terminated).
  bool tick(Index max_steps) noexcept {
    ++steps_;
    return steps_ >= max_steps;
  }
  void finish() noexcept { running_ = false; }
  [[nodiscard]] Index steps() const noexcept { return steps_; }
  [[nodiscard]] bool running() const noexcept { return running_; }

 private:
  Index steps_ = 0;
  bool running_ = false;
  bool started_ = false;
};

}  // namespace dial::envs
