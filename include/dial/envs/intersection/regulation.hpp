// Right-of-way regulation of the intersection: constant-speed trajectory prediction, conflict test, yielding.
// Reference: HighwayEnv 1.8.2 road/regulation.py (RegulatedRoad) and ControlledVehicle.predict_trajectory_constant_speed.
#pragma once

#include <array>
#include <cmath>
#include <span>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/envs/intersection/road.hpp"
#include "dial/envs/intersection/vehicle.hpp"

namespace dial::envs::intersection {

/// Constants of the regulation (highway-env RegulatedRoad).
struct RegulationParams {
  double frequency = 2.0;       ///< rules enforced every int(sim_frequency / frequency) frames
  double horizon = 3.0;         ///< prediction horizon [s]
  double step = 0.25;           ///< prediction times arange(step, horizon, step)
  int yield_duration = 0;       ///< checks a yielding vehicle waits before its target speed is restored
  double length_factor = 1.5;   ///< conflict rectangles are (length_factor L) x (width_factor W)
  double width_factor = 0.9;
  /// false (default, highway-env): utils.rotated_rectangles_intersect, 9 sampled points of each rectangle tested in
  /// the other with highway-env's point_in_rotated_rectangle (see highway_point_in_rotated_rectangle); true: the exact
  /// separating-axis overlap (an extension, not highway-env's behaviour).
  bool exact_overlap = false;

  static constexpr int max_times = 64;

  /// Number of prediction times, as numpy.arange(step, horizon, step).
  [[nodiscard]] int time_count() const noexcept {
    return static_cast<int>(std::ceil((horizon - step) / step - 1e-9));
  }

  void validate() const {
    require_positive("RegulationParams::frequency", frequency);
    require_positive("RegulationParams::step", step);
    require(horizon > step && std::isfinite(horizon), "RegulationParams::horizon must exceed step (", step, "), got ",
            horizon);
    // On the double first: time_count() converts it to int.
    require((horizon - step) / step <= static_cast<double>(max_times) + 1.0, "RegulationParams: horizon / step gives ",
            (horizon - step) / step, " prediction times, at most ", max_times);
    require(time_count() <= max_times, "RegulationParams: horizon / step gives ", time_count(),
            " prediction times, at most ", max_times);
    require(yield_duration >= 0, "RegulationParams::yield_duration must be non-negative, got ", yield_duration);
    require_positive("RegulationParams::length_factor", length_factor);
    require_positive("RegulationParams::width_factor", width_factor);
  }
};

/// Predicted poses of one vehicle at the regulation's prediction times.
struct PredictedTrajectory {
  std::array<Vec2, RegulationParams::max_times> positions{};
  std::array<double, RegulationParams::max_times> headings{};
  int count = 0;
};

/// Constant-speed prediction along the route: s = s_0 + v t on the vehicle's closest lane, walked along the remaining
/// route (or the closest lane alone when the route is empty), lateral offset 0.
inline void predict_trajectory(const Road& road, const Vehicle& v, const RegulationParams& params,
                               PredictedTrajectory& out) noexcept {
  const double s0 = road.lanes()[static_cast<std::size_t>(v.lane)].local_coordinates(v.position).longitudinal;
  out.count = params.time_count();
  for (int i = 0; i < out.count; ++i) {
    const double t = params.step * (i + 1);
    double s = s0 + v.speed * t;
    int r = v.route_begin;
    int lane_id = v.route_size() > 0 ? v.route[static_cast<std::size_t>(r)] : v.lane;
    while (v.route_end - r > 1 && s > road.lanes()[static_cast<std::size_t>(lane_id)].length) {
      s -= road.lanes()[static_cast<std::size_t>(lane_id)].length;
      ++r;
      lane_id = v.route[static_cast<std::size_t>(r)];
    }
    const Lane& l = road.lanes()[static_cast<std::size_t>(lane_id)];
    out.positions[static_cast<std::size_t>(i)] = l.position(s, 0.0);
    out.headings[static_cast<std::size_t>(i)] = l.heading_at(s);
  }
}

/// highway-env utils.point_in_rotated_rectangle exactly as written in 1.8.2 (and every later release): the offset p - c
/// is multiplied by the rotation R(angle), not by its inverse R(-angle), before the axis-aligned test (inclusive
/// bounds). For angles 0, +-pi/2 and pi both give the same answer (the rectangle is centrally symmetric); for other
/// headings (vehicles on the turn arcs) the test is against the rectangle mirrored to heading -angle.
[[nodiscard]] inline bool highway_point_in_rotated_rectangle(const Vec2& p, const Vec2& c, double length,
                                                             double width, double angle) noexcept {
  const double co = std::cos(angle), si = std::sin(angle);
  const Vec2 d = p - c;
  const double x = co * d.x() - si * d.y();
  const double y = si * d.x() + co * d.y();
  return -0.5 * length <= x && x <= 0.5 * length && -0.5 * width <= y && y <= 0.5 * width;
}

/// highway-env utils.has_corner_inside: one of 9 points of rectangle 1 (centre, the 4 edge midpoints, the 4 corners,
/// correctly rotated by a1) lies in rectangle 2 by highway_point_in_rotated_rectangle.
[[nodiscard]] inline bool highway_has_corner_inside(const Vec2& c1, double l1, double w1, double a1, const Vec2& c2,
                                                    double l2, double w2, double a2) noexcept {
  const double co = std::cos(a1), si = std::sin(a1);
  const double hl = 0.5 * l1, hw = 0.5 * w1;
  const std::array<std::array<double, 2>, 9> points{{{0, 0}, {-hl, 0}, {hl, 0}, {0, -hw}, {0, hw}, {-hl, -hw},
                                                     {-hl, hw}, {hl, -hw}, {hl, hw}}};
  for (const auto& q : points) {
    const Vec2 p(c1.x() + co * q[0] - si * q[1], c1.y() + si * q[0] + co * q[1]);
    if (highway_point_in_rotated_rectangle(p, c2, l2, w2, a2)) return true;
  }
  return false;
}

/// highway-env utils.rotated_rectangles_intersect: has_corner_inside(1, 2) or has_corner_inside(2, 1). It misses
/// crossings where no sampled point lies inside the other rectangle, and (through the rotation above) it tests
/// against mirrored rectangles at diagonal headings.
[[nodiscard]] inline bool highway_rectangles_intersect(const Vec2& c1, double l1, double w1, double a1, const Vec2& c2,
                                                       double l2, double w2, double a2) noexcept {
  return highway_has_corner_inside(c1, l1, w1, a1, c2, l2, w2, a2) ||
         highway_has_corner_inside(c2, l2, w2, a2, c1, l1, w1, a1);
}

/// True when the two predicted trajectories come within one vehicle length and their enlarged rectangles overlap at
/// the same prediction time (highway-env's sampled test, or the exact one with `exact_overlap`).
[[nodiscard]] inline bool is_conflict_possible(const PredictedTrajectory& a, const PredictedTrajectory& b,
                                               const RegulationParams& params) noexcept {
  const double l = params.length_factor * Vehicle::length, w = params.width_factor * Vehicle::width;
  for (int i = 0; i < a.count && i < b.count; ++i) {
    const auto k = static_cast<std::size_t>(i);
    if ((a.positions[k] - b.positions[k]).norm() > Vehicle::length) continue;
    const bool overlap =
        params.exact_overlap
            ? rectangles_overlap(a.positions[k], l, w, a.headings[k], b.positions[k], l, w, b.headings[k])
            : highway_rectangles_intersect(a.positions[k], l, w, a.headings[k], b.positions[k], l, w, b.headings[k]);
    if (overlap) return true;
  }
  return false;
}

/// The vehicle that must yield: the one on the lower-priority lane, or on equal priority the one behind
/// (highway-env respect_priorities). Returns 0 for a, 1 for b.
[[nodiscard]] inline int yielding_vehicle(const Road& road, const Vehicle& a, const Vehicle& b) noexcept {
  const int pa = road.lanes()[static_cast<std::size_t>(a.lane)].priority;
  const int pb = road.lanes()[static_cast<std::size_t>(b.lane)].priority;
  if (pa > pb) return 1;
  if (pa < pb) return 0;
  return front_distance(a, b) > front_distance(b, a) ? 0 : 1;
}

/// One regulation check (highway-env enforce_road_rules): first restore the target speed (the lane's speed limit) of
/// vehicles that yielded long enough, then make the lower-priority vehicle of every conflicting pair yield (target
/// speed 0). `workspace` holds one prediction per vehicle and is resized only when the traffic grows.
inline void enforce_road_rules(const Road& road, std::span<Vehicle> vehicles, const RegulationParams& params,
                               std::vector<PredictedTrajectory>& workspace) {
  for (Vehicle& v : vehicles) {
    if (!v.is_yielding) continue;
    if (v.yield_timer >= params.yield_duration) {
      v.target_speed = road.lanes()[static_cast<std::size_t>(v.lane)].speed_limit;
      v.is_yielding = false;
    } else {
      ++v.yield_timer;
    }
  }
  if (workspace.size() < vehicles.size()) workspace.resize(vehicles.size());
  for (std::size_t i = 0; i < vehicles.size(); ++i) predict_trajectory(road, vehicles[i], params, workspace[i]);
  for (std::size_t i = 0; i + 1 < vehicles.size(); ++i) {
    for (std::size_t j = i + 1; j < vehicles.size(); ++j) {
      if (!is_conflict_possible(workspace[i], workspace[j], params)) continue;
      Vehicle& y = yielding_vehicle(road, vehicles[i], vehicles[j]) == 0 ? vehicles[i] : vehicles[j];
      y.target_speed = 0.0;
      y.is_yielding = true;
      y.yield_timer = 0;
    }
  }
}

}  // namespace dial::envs::intersection
