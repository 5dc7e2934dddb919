// Road network of the four-way intersection: straight and circular lanes, closest-lane lookup, routes.
// Reference: HighwayEnv 1.8.2 IntersectionEnv._make_road, road/lane.py and road/road.py; ENVIRONMENTS.md section 5.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>

#include "dial/core/error.hpp"

namespace dial::envs::intersection {

using Vec2 = Eigen::Vector2d;

/// Wraps an angle to [-pi, pi), as highway-env's utils.wrap_to_pi ((x + pi) mod 2 pi - pi with a floored mod).
[[nodiscard]] inline double wrap_to_pi(double x) noexcept {
  constexpr double two_pi = 2.0 * std::numbers::pi;
  double r = std::fmod(x + std::numbers::pi, two_pi);
  if (r < 0) r += two_pi;
  return r - std::numbers::pi;
}

/// Floored modulo (Python's %, numpy.mod) of x by m > 0, result in [0, m).
[[nodiscard]] inline double floored_mod(double x, double m) noexcept {
  double r = std::fmod(x, m);
  if (r < 0) r += m;
  return r;
}

/// Longitudinal (arc length from the lane start) and lateral (left of the direction of travel) coordinates.
struct LaneCoordinates {
  double longitudinal = 0.0;
  double lateral = 0.0;
};

/// One lane: a straight segment or a circular arc (highway-env StraightLane / CircularLane), width 4 by default.
struct Lane {
  enum class Kind { straight, circular };
  Kind kind = Kind::straight;
  int from = 0, to = 0;  ///< node ids (see Road::node)
  double width = 4.0;
  double speed_limit = 10.0;
  int priority = 0;
  double length = 0.0;
  // straight
  Vec2 start = Vec2::Zero(), end = Vec2::Zero(), direction = Vec2::UnitX(), direction_lateral = Vec2::UnitY();
  double heading = 0.0;
  // circular
  Vec2 center = Vec2::Zero();
  double radius = 0.0, start_phase = 0.0, end_phase = 0.0;
  double turn = 1.0;  ///< +1 clockwise on screen (phase grows), -1 counter-clockwise

  /// Longitudinal margin of on_lane (highway-env AbstractLane.VEHICLE_LENGTH).
  static constexpr double vehicle_length = 5.0;

  [[nodiscard]] static Lane straight(const Vec2& a, const Vec2& b, int from, int to, int priority, double width,
                                     double speed_limit) {
    Lane l;
    l.kind = Kind::straight;
    l.from = from;
    l.to = to;
    l.priority = priority;
    l.width = width;
    l.speed_limit = speed_limit;
    l.start = a;
    l.end = b;
    l.length = (b - a).norm();
    require(l.length > 0, "intersection lane from node ", from, " to ", to, " has zero length");
    l.direction = (b - a) / l.length;
    l.direction_lateral = Vec2(-l.direction.y(), l.direction.x());
    l.heading = std::atan2(l.direction.y(), l.direction.x());
    return l;
  }

  [[nodiscard]] static Lane circular(const Vec2& c, double radius, double start_phase, double end_phase,
                                     bool clockwise, int from, int to, int priority, double width, double speed_limit) {
    Lane l;
    l.kind = Kind::circular;
    l.from = from;
    l.to = to;
    l.priority = priority;
    l.width = width;
    l.speed_limit = speed_limit;
    l.center = c;
    l.radius = radius;
    l.start_phase = start_phase;
    l.end_phase = end_phase;
    l.turn = clockwise ? 1.0 : -1.0;
    l.length = radius * (end_phase - start_phase) * l.turn;
    require(l.length > 0, "intersection arc from node ", from, " to ", to, " has non-positive length ", l.length);
    return l;
  }

  /// World position at arc length s and lateral offset r.
  [[nodiscard]] Vec2 position(double s, double r) const noexcept {
    if (kind == Kind::straight) return start + s * direction + r * direction_lateral;
    const double phi = turn * s / radius + start_phase;
    return center + (radius - r * turn) * Vec2(std::cos(phi), std::sin(phi));
  }

  /// Heading of the lane at arc length s (not wrapped, as in highway-env).
  [[nodiscard]] double heading_at(double s) const noexcept {
    if (kind == Kind::straight) return heading;
    const double phi = turn * s / radius + start_phase;
    return phi + 0.5 * std::numbers::pi * turn;
  }

  [[nodiscard]] LaneCoordinates local_coordinates(const Vec2& p) const noexcept {
    if (kind == Kind::straight) {
      const Vec2 d = p - start;
      return {d.dot(direction), d.dot(direction_lateral)};
    }
    const Vec2 d = p - center;
    double phi = std::atan2(d.y(), d.x());
    phi = start_phase + wrap_to_pi(phi - start_phase);
    return {turn * (phi - start_phase) * radius, turn * (radius - d.norm())};
  }

  /// |lateral| <= width / 2 + margin and -5 <= s < length + 5 (highway-env on_lane).
  [[nodiscard]] bool on_lane(const LaneCoordinates& c, double margin = 0.0) const noexcept {
    return std::abs(c.lateral) <= 0.5 * width + margin && -vehicle_length <= c.longitudinal &&
           c.longitudinal < length + vehicle_length;
  }
  [[nodiscard]] bool on_lane(const Vec2& p, double margin = 0.0) const noexcept {
    return on_lane(local_coordinates(p), margin);
  }

  /// The vehicle reached the last 2.5 m of the lane (highway-env after_end).
  [[nodiscard]] bool after_end(const Vec2& p) const noexcept {
    return local_coordinates(p).longitudinal > length - 0.5 * vehicle_length;
  }

  /// |lat| + overshoot beyond either end (highway-env distance).
  [[nodiscard]] double distance(const Vec2& p) const noexcept {
    const auto c = local_coordinates(p);
    return std::abs(c.lateral) + std::max(c.longitudinal - length, 0.0) + std::max(-c.longitudinal, 0.0);
  }

  /// distance + |wrapped heading error| (highway-env distance_with_heading, heading weight 1).
  [[nodiscard]] double distance_with_heading(const Vec2& p, double heading_) const noexcept {
    const auto c = local_coordinates(p);
    return std::abs(c.lateral) + std::max(c.longitudinal - length, 0.0) + std::max(-c.longitudinal, 0.0) +
           std::abs(wrap_to_pi(heading_ - heading_at(c.longitudinal)));
  }
};

/// Geometry constants of the intersection (all of highway-env 1.8.2's, see ENVIRONMENTS.md section 5).
struct RoadParams {
  double lane_width = 4.0;
  double right_turn_radius = 9.0;  ///< lane_width + 5 in highway-env
  double left_turn_radius = 13.0;  ///< right_turn_radius + lane_width
  double outer_distance = 11.0;    ///< right_turn_radius + lane_width / 2
  double access_length = 100.0;
  double speed_limit = 10.0;
  int horizontal_priority = 3;  ///< approaches k = 1, 3 (west, east)
  int vertical_priority = 1;    ///< approaches k = 0, 2 (south, north); left turns get priority - 1

  void validate() const {
    require_positive("RoadParams::lane_width", lane_width);
    require_positive("RoadParams::right_turn_radius", right_turn_radius);
    require_positive("RoadParams::left_turn_radius", left_turn_radius);
    require_positive("RoadParams::outer_distance", outer_distance);
    require_positive("RoadParams::access_length", access_length);
    require_positive("RoadParams::speed_limit", speed_limit);
  }
};

/// The lane graph of the four-way intersection. Nodes: o_k (outer, k = 0 south, 1 west, 2 north, 3 east; y points
/// down), ir_k (inner, incoming) and il_k (inner, leaving). Per corner k, in highway-env's insertion order (which
/// breaks ties of the closest-lane lookup): incoming o_k->ir_k, right turn ir_k->il_{k-1}, left turn ir_k->il_{k+1},
/// straight ir_k->il_{k+2}, exit il_{k-1}->o_{k-1}. Each road has exactly one lane, so a lane id is a road id.
class Road {
 public:
  static constexpr int node_count = 12;
  static constexpr int lane_count = 20;
  enum Node : int { o = 0, ir = 4, il = 8 };
  [[nodiscard]] static constexpr int node(Node kind, int k) noexcept { return kind + ((k % 4) + 4) % 4; }

  explicit Road(const RoadParams& params = {}) : params_(params) {
    params.validate();
    for (auto& row : lane_of_) row.fill(-1);
    const double w = params.lane_width, od = params.outer_distance, al = params.access_length;
    const double rr = params.right_turn_radius, lr = params.left_turn_radius;
    int id = 0;
    for (int k = 0; k < 4; ++k) {
      const double angle = 0.5 * std::numbers::pi * k;
      const double c = std::cos(angle), s = std::sin(angle);
      const auto rot = [c, s](double x, double y) { return Vec2(c * x - s * y, s * x + c * y); };
      const int priority = (k % 2 == 1) ? params.horizontal_priority : params.vertical_priority;
      const double vmax = params.speed_limit;
      add(id++, Lane::straight(rot(w / 2, al + od), rot(w / 2, od), node(o, k), node(ir, k), priority, w, vmax));
      add(id++, Lane::circular(rot(od, od), rr, angle + std::numbers::pi, angle + 1.5 * std::numbers::pi, true,
                               node(ir, k), node(il, k - 1), priority, w, vmax));
      add(id++, Lane::circular(rot(-lr + w / 2, lr - w / 2), lr, angle, angle - 0.5 * std::numbers::pi, false,
                               node(ir, k), node(il, k + 1), priority - 1, w, vmax));
      add(id++, Lane::straight(rot(w / 2, od), rot(w / 2, -od), node(ir, k), node(il, k + 2), priority, w, vmax));
      add(id++, Lane::straight(rot(od, w / 2), rot(al + od, w / 2), node(il, k - 1), node(o, k - 1), priority, w,
                               vmax));
    }
  }

  [[nodiscard]] const RoadParams& params() const noexcept { return params_; }
  [[nodiscard]] const Lane& lane(int id) const {
    require(id >= 0 && id < lane_count, "intersection lane id ", id, " out of range [0, ", lane_count, ")");
    return lanes_[static_cast<std::size_t>(id)];
  }
  [[nodiscard]] const std::array<Lane, lane_count>& lanes() const noexcept { return lanes_; }

  /// The lane from node a to node b, or -1 when there is none.
  [[nodiscard]] int lane_between(int a, int b) const noexcept {
    if (a < 0 || a >= node_count || b < 0 || b >= node_count) return -1;
    return lane_of_[static_cast<std::size_t>(a)][static_cast<std::size_t>(b)];
  }
  [[nodiscard]] int incoming_lane(int k) const noexcept { return lane_between(node(o, k), node(ir, k)); }
  [[nodiscard]] int exit_lane(int k) const noexcept { return lane_between(node(il, k), node(o, k)); }
  /// The lane inside the intersection from approach k to exit m (m != k): right m = k-1, left k+1, straight k+2.
  [[nodiscard]] int turn_lane(int k, int m) const noexcept { return lane_between(node(ir, k), node(il, m)); }

  /// The lane minimising |lat| + overshoot + |heading error| (highway-env get_closest_lane_index; first on ties).
  [[nodiscard]] int closest_lane(const Vec2& p, double heading) const noexcept {
    int best = 0;
    double best_d = std::numeric_limits<double>::infinity();
    for (int i = 0; i < lane_count; ++i) {
      const double d = lanes_[static_cast<std::size_t>(i)].distance_with_heading(p, heading);
      if (d < best_d) {
        best_d = d;
        best = i;
      }
    }
    return best;
  }

  /// The lane that follows `current` when no route says which: among the lanes leaving current's end node, the one
  /// closest to the projection of `p` on current (highway-env next_lane without route). Returns current when none.
  [[nodiscard]] int closest_next_lane(int current, const Vec2& p) const noexcept {
    const Lane& cur = lanes_[static_cast<std::size_t>(current)];
    const Vec2 projected = cur.position(cur.local_coordinates(p).longitudinal, 0.0);
    int best = -1;
    double best_d = std::numeric_limits<double>::infinity();
    for (int i = 0; i < lane_count; ++i) {
      const Lane& l = lanes_[static_cast<std::size_t>(i)];
      if (l.from != cur.to) continue;
      const double d = l.distance(projected);
      if (d < best_d) {
        best_d = d;
        best = i;
      }
    }
    return best < 0 ? current : best;
  }

 private:
  void add(int id, const Lane& l) {
    lanes_[static_cast<std::size_t>(id)] = l;
    lane_of_[static_cast<std::size_t>(l.from)][static_cast<std::size_t>(l.to)] = id;
  }

  RoadParams params_;
  std::array<Lane, lane_count> lanes_{};
  std::array<std::array<int, node_count>, node_count> lane_of_{};
};

}  // namespace dial::envs::intersection
