// Vehicle controllers: IDM (others), lane-following steering, and the 5-parameter LinearVehicle controller (the ego).
// Reference: Treiber et al. 2000 (IDM); Leurent et al. 2019 (linear controller); HighwayEnv 1.8.2 controller.py, behavior.py.
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <span>

#include "dial/core/error.hpp"
#include "dial/envs/intersection/road.hpp"
#include "dial/envs/intersection/vehicle.hpp"

namespace dial::envs::intersection {

/// Constants of the controllers (highway-env 1.8.2 with the IntersectionEnv overrides d0 = 7, comfort +6 / -3).
struct ControllerParams {
  double kp_acceleration = 1.0 / 0.6;  ///< 1 / TAU_ACC (speed tracking of the plain ControlledVehicle)
  double kp_heading = 5.0;             ///< 1 / TAU_HEADING
  double kp_lateral = 1.0 / 0.6;       ///< 1 / TAU_LATERAL
  double tau_pursuit = 0.1;            ///< look-ahead time of the lane heading [s]
  double max_steering = std::numbers::pi / 3.0;
  double max_acceleration = 6.0;  ///< |a| clip (IDM ACC_MAX)
  double comfort_acc_max = 6.0;   ///< IDM a (IntersectionEnv sets COMFORT_ACC_MAX = 6)
  double comfort_acc_min = -3.0;  ///< IDM -b (IntersectionEnv sets COMFORT_ACC_MIN = -3)
  double distance_wanted = 7.0;   ///< d0, also inherited by the ego LinearVehicle
  double idm_time_wanted = 1.5;   ///< IDM T
  double linear_time_wanted = 2.5;  ///< LinearVehicle T
  double delta_low = 3.5;           ///< IDM exponent drawn from U[delta_low, delta_high] per spawned vehicle
  double delta_high = 4.5;

  void validate() const {
    require_positive("ControllerParams::kp_acceleration", kp_acceleration);
    require_positive("ControllerParams::kp_heading", kp_heading);
    require_positive("ControllerParams::kp_lateral", kp_lateral);
    require_non_negative("ControllerParams::tau_pursuit", tau_pursuit);
    require_positive("ControllerParams::max_steering", max_steering);
    require_positive("ControllerParams::max_acceleration", max_acceleration);
    require_positive("ControllerParams::comfort_acc_max", comfort_acc_max);
    require(comfort_acc_min < 0 && std::isfinite(comfort_acc_min),
            "ControllerParams::comfort_acc_min must be negative and finite, got ", comfort_acc_min);
    require_non_negative("ControllerParams::distance_wanted", distance_wanted);
    require_non_negative("ControllerParams::idm_time_wanted", idm_time_wanted);
    require_non_negative("ControllerParams::linear_time_wanted", linear_time_wanted);
    require_positive("ControllerParams::delta_low", delta_low);
    require(delta_high >= delta_low && std::isfinite(delta_high), "ControllerParams::delta_high must be >= delta_low (",
            delta_low, "), got ", delta_high);
  }
};

/// highway-env utils.not_zero: x when |x| > eps, else +-eps with x's sign (eps = 0.01).
[[nodiscard]] inline double not_zero(double x, double eps = 1e-2) noexcept {
  if (std::abs(x) > eps) return x;
  return x >= 0 ? eps : -eps;
}

/// IDM desired gap d* = d0 + v T + v dv / (2 sqrt(a b)), dv = (v_ego - v_front) . direction_ego.
[[nodiscard]] inline double idm_desired_gap(const ControllerParams& p, double speed, double closing_speed) noexcept {
  const double ab = -p.comfort_acc_max * p.comfort_acc_min;
  return p.distance_wanted + speed * p.idm_time_wanted + speed * closing_speed / (2.0 * std::sqrt(ab));
}

/// IDM acceleration a = a_c [1 - (v / v0)^delta - (d* / d)^2] with v0 = target speed clipped to [0, speed_limit]
/// (the front term only when `has_front`), before the |a| <= 6 clip.
[[nodiscard]] inline double idm_acceleration(const ControllerParams& p, double speed, double target_speed,
                                             double speed_limit, double delta, bool has_front, double gap,
                                             double closing_speed) noexcept {
  const double v0 = std::clamp(target_speed, 0.0, speed_limit);
  double a = p.comfort_acc_max * (1.0 - std::pow(std::max(speed, 0.0) / std::abs(not_zero(v0)), delta));
  if (has_front) {
    const double ratio = idm_desired_gap(p, speed, closing_speed) / not_zero(gap);
    a -= p.comfort_acc_max * ratio * ratio;
  }
  return a;
}

/// The ego's linear acceleration (LinearVehicle): theta_1 (v_t - v) + theta_2 min(v_f - v, 0)
/// + theta_3 min(d_f - (d0 + max(v, 0) T), 0); the front terms are 0 without a front vehicle.
[[nodiscard]] inline double linear_acceleration(const ControllerParams& p, const std::array<double, 3>& theta,
                                                double speed, double target_speed, bool has_front, double gap,
                                                double front_speed) noexcept {
  const double vt = target_speed - speed;
  double dv = 0.0, dp = 0.0;
  if (has_front) {
    const double d_safe = p.distance_wanted + std::max(speed, 0.0) * p.linear_time_wanted;
    dv = std::min(front_speed - speed, 0.0);
    dp = std::min(gap - d_safe, 0.0);
  }
  return theta[0] * vt + theta[1] * dv + theta[2] * dp;
}

/// The two LinearVehicle steering features on the target lane: wrap(psi_lane(s + tau v) - psi) L / v and
/// -lat L / v^2 (v through not_zero).
[[nodiscard]] inline std::array<double, 2> linear_steering_features(const ControllerParams& p, const Lane& lane,
                                                                    const Vehicle& v) noexcept {
  const auto c = lane.local_coordinates(v.position);
  const double future_heading = lane.heading_at(c.longitudinal + v.speed * p.tau_pursuit);
  const double nz = not_zero(v.speed);
  return {wrap_to_pi(future_heading - v.heading) * Vehicle::length / nz, -c.lateral * Vehicle::length / (nz * nz)};
}

/// The ego's steering theta_4 f_1 + theta_5 f_2 (before the +-pi/3 clip).
[[nodiscard]] inline double linear_steering(const ControllerParams& p, const std::array<double, 2>& theta,
                                            const Lane& lane, const Vehicle& v) noexcept {
  const auto f = linear_steering_features(p, lane, v);
  return theta[0] * f[0] + theta[1] * f[1];
}

/// ControlledVehicle.steering_control: lateral position -> lateral speed -> heading -> heading rate -> steering.
[[nodiscard]] inline double lane_following_steering(const ControllerParams& p, const Lane& lane,
                                                    const Vehicle& v) noexcept {
  const auto c = lane.local_coordinates(v.position);
  const double future_heading = lane.heading_at(c.longitudinal + v.speed * p.tau_pursuit);
  const double lateral_speed_command = -p.kp_lateral * c.lateral;
  const double heading_command = std::asin(std::clamp(lateral_speed_command / not_zero(v.speed), -1.0, 1.0));
  const double heading_ref =
      future_heading + std::clamp(heading_command, -0.25 * std::numbers::pi, 0.25 * std::numbers::pi);
  const double heading_rate_command = p.kp_heading * wrap_to_pi(heading_ref - v.heading);
  const double slip = std::asin(
      std::clamp(0.5 * Vehicle::length / not_zero(v.speed) * heading_rate_command, -1.0, 1.0));
  const double steering = std::atan(2.0 * std::tan(slip));
  return std::clamp(steering, -p.max_steering, p.max_steering);
}

/// The front vehicle of vehicles[self] on `lane` (highway-env Road.neighbour_vehicles, front part): among the other
/// vehicles whose projection on the lane satisfies on_lane with margin 1 (|lat| <= 3), the one with the smallest
/// arc length s_v >= s (the last one found on ties). Returns -1 when there is none; `gap_out` = s_v - s.
[[nodiscard]] inline int front_vehicle(const Road& road, std::span<const Vehicle> vehicles, std::size_t self, int lane,
                                       double& gap_out) noexcept {
  const Lane& l = road.lanes()[static_cast<std::size_t>(lane)];
  const double s = l.local_coordinates(vehicles[self].position).longitudinal;
  int best = -1;
  double s_front = 0.0;
  for (std::size_t i = 0; i < vehicles.size(); ++i) {
    if (i == self) continue;
    const auto c = l.local_coordinates(vehicles[i].position);
    if (!l.on_lane(c, 1.0)) continue;
    if (s <= c.longitudinal && (best < 0 || c.longitudinal <= s_front)) {
      s_front = c.longitudinal;
      best = static_cast<int>(i);
    }
  }
  gap_out = best < 0 ? 0.0 : s_front - s;
  return best;
}

}  // namespace dial::envs::intersection
