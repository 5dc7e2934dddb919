// Vehicles of the intersection: kinematic bicycle model, rectangle geometry and separating-axis collision checks.
// Reference: HighwayEnv 1.8.2 vehicle/kinematics.py, vehicle/objects.py, utils.are_polygons_intersecting.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <initializer_list>
#include <limits>

#include "dial/envs/intersection/road.hpp"

namespace dial::envs::intersection {

/// Which controller drives a vehicle.
enum class Behavior {
  idm,     ///< IDMVehicle: IDM longitudinal control, lane-following lateral control
  linear,  ///< LinearVehicle (Leurent et al. 2019): theta . features for both (the ego, and the fixed-behaviour variants)
};

/// A vehicle's state and controller settings. Plain data; the functions below act on it.
struct Vehicle {
  static constexpr double length = 5.0;
  static constexpr double width = 2.0;
  static constexpr double max_speed = 40.0;

  Vec2 position = Vec2::Zero();
  double heading = 0.0;  ///< radians, not wrapped (as in highway-env)
  double speed = 0.0;    ///< signed speed along the heading
  double steering = 0.0;       ///< current action: front-wheel angle
  double acceleration = 0.0;   ///< current action: longitudinal acceleration
  bool crashed = false;
  bool has_impact = false;     ///< a collision push is pending (applied, and the vehicle crashed, at its next step)
  Vec2 impact = Vec2::Zero();

  int lane = 0;         ///< closest lane (updated after every step)
  int target_lane = 0;  ///< lane followed by the lateral controller
  std::array<int, 4> route{};  ///< remaining lanes to follow, route[route_begin] first (highway-env's route list)
  int route_begin = 0, route_end = 0;

  double target_speed = 0.0;
  bool is_yielding = false;
  int yield_timer = 0;

  Behavior behavior = Behavior::idm;
  double idm_delta = 4.0;                 ///< IDM acceleration exponent
  std::array<double, 3> linear_acceleration{0.3, 0.3, 2.0};  ///< LinearVehicle theta_1..3
  std::array<double, 2> linear_steering{5.0, 5.0 / 0.6};     ///< LinearVehicle theta_4..5
  bool ego = false;
  int id = 0;  ///< spawn counter, for rendering and debugging

  [[nodiscard]] Vec2 direction() const noexcept { return {std::cos(heading), std::sin(heading)}; }
  /// speed * (cos psi, sin psi): the velocity used by the observation and collision checks (no slip angle).
  [[nodiscard]] Vec2 velocity() const noexcept { return speed * direction(); }
  [[nodiscard]] int route_size() const noexcept { return route_end - route_begin; }
  [[nodiscard]] int route_front() const noexcept { return route[static_cast<std::size_t>(route_begin)]; }
  void set_route(std::initializer_list<int> lanes) {
    require(lanes.size() <= route.size(), "intersection route has ", lanes.size(), " lanes, at most ", route.size());
    route_begin = 0;
    route_end = 0;
    for (const int l : lanes) route[static_cast<std::size_t>(route_end++)] = l;
  }
};

/// Signed distance along `lane_of_self` from `self` to `other` (highway-env lane_distance_to).
[[nodiscard]] inline double lane_distance(const Road& road, const Vehicle& self, const Vehicle& other) noexcept {
  const Lane& l = road.lanes()[static_cast<std::size_t>(self.lane)];
  return l.local_coordinates(other.position).longitudinal - l.local_coordinates(self.position).longitudinal;
}

/// Projection of other's position on self's heading (highway-env front_distance_to).
[[nodiscard]] inline double front_distance(const Vehicle& self, const Vehicle& other) noexcept {
  return self.direction().dot(other.position - self.position);
}

/// Kinematic bicycle step (highway-env Vehicle.step): clip the action (a crashed vehicle steers 0 and brakes with
/// a = -v; above 40 m/s a <= 40 - v, below -40 m/s a >= -40 - v), beta = atan(tan(delta) / 2),
/// x += v (cos(psi + beta), sin(psi + beta)) dt, apply a pending collision push (which marks the vehicle crashed),
/// psi += v sin(beta) / (L / 2) dt, v += a dt. The closest lane is updated by the caller (it needs the road).
inline void integrate(Vehicle& v, double dt) noexcept {
  if (v.crashed) {
    v.steering = 0.0;
    v.acceleration = -v.speed;
  }
  if (v.speed > Vehicle::max_speed) {
    v.acceleration = std::min(v.acceleration, Vehicle::max_speed - v.speed);
  } else if (v.speed < -Vehicle::max_speed) {  // highway-env: max(a, MIN_SPEED - v) with MIN_SPEED = -40
    v.acceleration = std::max(v.acceleration, -Vehicle::max_speed - v.speed);
  }
  const double beta = std::atan(0.5 * std::tan(v.steering));
  v.position += v.speed * dt * Vec2(std::cos(v.heading + beta), std::sin(v.heading + beta));
  if (v.has_impact) {
    v.position += v.impact;
    v.crashed = true;
    v.has_impact = false;
  }
  v.heading += v.speed * std::sin(beta) / (0.5 * Vehicle::length) * dt;
  v.speed += v.acceleration * dt;
}

/// The four corners of a rectangle centred at c with the given length (along heading) and width.
[[nodiscard]] inline std::array<Vec2, 4> rectangle_corners(const Vec2& c, double length, double width,
                                                           double heading) noexcept {
  const double co = std::cos(heading), si = std::sin(heading);
  const auto corner = [&](double x, double y) { return Vec2(c.x() + co * x - si * y, c.y() + si * x + co * y); };
  const double hl = 0.5 * length, hw = 0.5 * width;
  return {corner(-hl, -hw), corner(-hl, hw), corner(hl, hw), corner(hl, -hw)};
}

[[nodiscard]] inline std::array<Vec2, 4> polygon(const Vehicle& v) noexcept {
  return rectangle_corners(v.position, Vehicle::length, Vehicle::width, v.heading);
}

/// Outcome of a separating-axis test between two moving convex polygons.
struct CollisionCheck {
  bool intersecting = false;    ///< the polygons overlap now
  bool will_intersect = false;  ///< they overlap within the displacement (constant velocity over dt)
  Vec2 translation = Vec2::Zero();  ///< minimum translation of a that separates them (when will_intersect)
};

/// highway-env utils.are_polygons_intersecting on two quadrilaterals: the separating-axis theorem over the edge
/// normals of both, with a's projection interval swept by the relative displacement (da - db). The translation is the
/// smallest swept interval distance, along the axis pointing from b's centre to a's.
[[nodiscard]] inline CollisionCheck polygons_intersect(const std::array<Vec2, 4>& a, const std::array<Vec2, 4>& b,
                                                       const Vec2& displacement_a,
                                                       const Vec2& displacement_b) noexcept {
  CollisionCheck out;
  out.intersecting = true;
  out.will_intersect = true;
  double min_distance = std::numeric_limits<double>::infinity();
  Vec2 axis = Vec2::Zero();
  const Vec2 centre_difference = 0.25 * (a[0] + a[1] + a[2] + a[3]) - 0.25 * (b[0] + b[1] + b[2] + b[3]);
  const auto project = [](const std::array<Vec2, 4>& p, const Vec2& n, double& lo, double& hi) {
    lo = hi = p[0].dot(n);
    for (int i = 1; i < 4; ++i) {
      const double x = p[static_cast<std::size_t>(i)].dot(n);
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
  };
  const auto interval_distance = [](double min_a, double max_a, double min_b, double max_b) {
    return min_a < min_b ? min_b - max_a : min_a - max_b;
  };
  for (int poly = 0; poly < 2; ++poly) {
    const auto& p = poly == 0 ? a : b;
    for (int e = 0; e < 4; ++e) {
      const Vec2& p1 = p[static_cast<std::size_t>(e)];
      const Vec2& p2 = p[static_cast<std::size_t>((e + 1) % 4)];
      Vec2 normal(-p2.y() + p1.y(), p2.x() - p1.x());
      normal.normalize();
      double min_a = 0, max_a = 0, min_b = 0, max_b = 0;
      project(a, normal, min_a, max_a);
      project(b, normal, min_b, max_b);
      if (interval_distance(min_a, max_a, min_b, max_b) > 0) out.intersecting = false;
      const double velocity_projection = normal.dot(displacement_a - displacement_b);
      if (velocity_projection < 0) {
        min_a += velocity_projection;
      } else {
        max_a += velocity_projection;
      }
      const double distance = interval_distance(min_a, max_a, min_b, max_b);
      if (distance > 0) out.will_intersect = false;
      if (!out.intersecting && !out.will_intersect) return out;
      if (std::abs(distance) < min_distance) {
        min_distance = std::abs(distance);
        axis = centre_difference.dot(normal) > 0 ? normal : Vec2(-normal);
      }
    }
  }
  if (out.will_intersect) out.translation = min_distance * axis;
  return out;
}

/// True when two rectangles (centre, length, width, heading) overlap (the separating-axis test without motion).
[[nodiscard]] inline bool rectangles_overlap(const Vec2& c1, double l1, double w1, double h1, const Vec2& c2,
                                             double l2, double w2, double h2) noexcept {
  return polygons_intersect(rectangle_corners(c1, l1, w1, h1), rectangle_corners(c2, l2, w2, h2), Vec2::Zero(),
                            Vec2::Zero())
      .intersecting;
}

/// highway-env handle_collisions for a pair, with the step dt: a spherical pre-check, then the swept separating-axis
/// test. A pair that will intersect gets half of the minimum translation each as a pending impact (applied, with the
/// crash flag, at the next step); a pair that intersects now is marked crashed.
inline void handle_collision(Vehicle& a, Vehicle& b, double dt) noexcept {
  const double diagonal = std::sqrt(Vehicle::length * Vehicle::length + Vehicle::width * Vehicle::width);
  if ((b.position - a.position).norm() > diagonal + a.speed * dt) return;
  const CollisionCheck c = polygons_intersect(polygon(a), polygon(b), a.velocity() * dt, b.velocity() * dt);
  if (c.will_intersect) {
    a.impact = 0.5 * c.translation;
    b.impact = -0.5 * c.translation;
    a.has_impact = b.has_impact = true;
  }
  if (c.intersecting) a.crashed = b.crashed = true;
}

}  // namespace dial::envs::intersection
