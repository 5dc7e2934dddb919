// Tests of the Intersection environment: geometry, kinematics, IDM / linear controllers, collisions, regulation,
// features, observation, determinism and validation. Reference: ENVIRONMENTS.md section 5 (HighwayEnv 1.8.2 + Lindner).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <vector>

#include "dial/concepts.hpp"
#include "dial/envs/intersection/intersection.hpp"
#include "dial/envs/intersection/render.hpp"
#include "allocation_counter.hpp"
#include "temp_path.hpp"
#if defined(DIAL_HAVE_STB)
#include <cstdio>
#include <filesystem>
#include "dial/envs/intersection/render_png.hpp"
#if defined(DIAL_STB_LINKED) && DIAL_STB_LINKED
#include <stb_image.h>
#else
#define STB_IMAGE_STATIC
#define STB_IMAGE_IMPLEMENTATION
#include <stb_image.h>
#endif
#endif

using namespace dial::envs::intersection;
constexpr double pi = std::numbers::pi;

static_assert(dial::Environment<Intersection>);

namespace {

double angle_difference(double a, double b) { return std::abs(wrap_to_pi(a - b)); }

Vehicle ego_on(const Intersection& env, int lane, double s, double speed) {
  Vehicle v = env.make_on_lane(lane, s, speed);
  v.ego = true;
  v.behavior = Behavior::linear;
  return v;
}

// Spawns without chance: p = 1, s = base + 5 and v = 8 exactly, no warm-up (the reset draws still happen).
IntersectionParams certain_spawns(int initial_vehicle_count) {
  IntersectionParams p;
  p.initial_vehicle_count = initial_vehicle_count;
  p.spawn_probability = 1.0;
  p.spawn_position_sd = 0.0;
  p.spawn_speed_sd = 0.0;
  p.warmup_seconds = 0.0;
  return p;
}

}  // namespace

TEST_CASE("road geometry: straight lanes of every approach", "[envs][intersection]") {
  const Road road;
  // corner 0 (south, +y): incoming from (2, 111) to (2, 11), heading -pi/2 (up the screen)
  const Lane& in0 = road.lane(road.incoming_lane(0));
  CHECK(in0.start.x() == Approx(2.0));
  CHECK(in0.start.y() == Approx(111.0));
  CHECK(in0.end.y() == Approx(11.0));
  CHECK(in0.length == Approx(100.0));
  CHECK(in0.heading_at(50.0) == Approx(-pi / 2));
  CHECK(in0.priority == 1);
  // west approach (k = 1) is horizontal: priority 3, incoming from (-111, 2) to (-11, 2) heading east
  const Lane& in1 = road.lane(road.incoming_lane(1));
  CHECK(in1.start.x() == Approx(-111.0));
  CHECK(in1.start.y() == Approx(2.0).margin(1e-12));
  CHECK(in1.end.x() == Approx(-11.0));
  CHECK(in1.priority == 3);
  CHECK(angle_difference(in1.heading_at(0.0), 0.0) < 1e-12);
  // exits: il_m -> o_m from R(11, 2) to R(111, 2) of corner m + 1: o3 (east) leaves along y = 2
  const Lane& ex3 = road.lane(road.exit_lane(3));
  CHECK(ex3.start.x() == Approx(11.0));
  CHECK(ex3.start.y() == Approx(2.0));
  CHECK(ex3.end.x() == Approx(111.0));
  CHECK(ex3.priority == 1);  // built at corner 0
  const Lane& ex1 = road.lane(road.exit_lane(1));  // west exit along y = -2, heading pi
  CHECK(ex1.end.x() == Approx(-111.0));
  CHECK(ex1.end.y() == Approx(-2.0));
  CHECK(angle_difference(ex1.heading_at(10.0), pi) < 1e-12);
  // the goal points of Lindner's features are the starts of o_k -> ir_k
  CHECK(road.lane(road.incoming_lane(2)).start.x() == Approx(-2.0));
  CHECK(road.lane(road.incoming_lane(2)).start.y() == Approx(-111.0));
  CHECK(road.lane(road.incoming_lane(3)).start.x() == Approx(111.0));
  CHECK(road.lane(road.incoming_lane(3)).start.y() == Approx(-2.0));
}

TEST_CASE("road geometry: arc centres, radii, lengths and continuity with the straight lanes", "[envs][intersection]") {
  const Road road;
  const Lane& right = road.lane(road.turn_lane(0, 3));
  REQUIRE(right.kind == Lane::Kind::circular);
  CHECK(right.center.x() == Approx(11.0));
  CHECK(right.center.y() == Approx(11.0));
  CHECK(right.radius == 9.0);
  CHECK(right.length == Approx(9.0 * pi / 2));
  CHECK(right.priority == 1);
  const Lane& left = road.lane(road.turn_lane(0, 1));
  CHECK(left.center.x() == Approx(-11.0));
  CHECK(left.center.y() == Approx(11.0));
  CHECK(left.radius == 13.0);
  CHECK(left.length == Approx(13.0 * pi / 2));
  CHECK(left.priority == 0);  // left turns: priority - 1
  CHECK(road.lane(road.turn_lane(1, 3)).priority == 3);
  CHECK(road.lane(road.turn_lane(1, 2)).priority == 2);
  const Lane& straight = road.lane(road.turn_lane(0, 2));
  CHECK(straight.length == Approx(22.0));
  // every turn starts where its incoming lane ends and ends where its exit lane starts, with matching headings
  for (int k = 0; k < 4; ++k) {
    for (int m = 0; m < 4; ++m) {
      if (m == k) continue;
      const Lane& in = road.lane(road.incoming_lane(k));
      const Lane& turn = road.lane(road.turn_lane(k, m));
      const Lane& out = road.lane(road.exit_lane(m));
      INFO("k = " << k << ", m = " << m);
      CHECK((turn.position(0, 0) - in.position(in.length, 0)).norm() < 1e-9);
      CHECK((turn.position(turn.length, 0) - out.position(0, 0)).norm() < 1e-9);
      CHECK(angle_difference(turn.heading_at(0), in.heading_at(in.length)) < 1e-9);
      CHECK(angle_difference(turn.heading_at(turn.length), out.heading_at(0)) < 1e-9);
      // the arc stays at its radius from the centre
      if (turn.kind == Lane::Kind::circular) {
        CHECK((turn.position(0.37 * turn.length, 0) - turn.center).norm() == Approx(turn.radius));
      }
    }
  }
}

TEST_CASE("lane headings equal the direction of the centre line (finite differences)", "[envs][intersection]") {
  const Road road;
  for (const Lane& l : road.lanes()) {
    for (double f : {0.1, 0.5, 0.9}) {
      const double s = f * l.length, h = 1e-5;
      const Vec2 d = l.position(s + h, 0) - l.position(s - h, 0);
      CHECK(angle_difference(std::atan2(d.y(), d.x()), l.heading_at(s)) < 1e-6);
      CHECK(d.norm() / (2 * h) == Approx(1.0).epsilon(1e-6));  // s is arc length
    }
  }
}

TEST_CASE("local coordinates invert position on every lane", "[envs][intersection]") {
  const Road road;
  for (const Lane& l : road.lanes()) {
    for (double f : {0.05, 0.5, 0.95}) {
      for (double r : {-1.5, 0.0, 1.0}) {
        const auto c = l.local_coordinates(l.position(f * l.length, r));
        CHECK(c.longitudinal == Approx(f * l.length).margin(1e-9));
        CHECK(c.lateral == Approx(r).margin(1e-9));
      }
    }
  }
  // lateral = offset along (-sin psi, cos psi): on o0 -> ir0 (heading -pi/2) that is the +x direction
  const Lane& in0 = road.lane(road.incoming_lane(0));
  CHECK(in0.local_coordinates(Vec2(3.0, 60.0)).lateral == Approx(1.0));
}

TEST_CASE("closest-lane lookup and on-lane test", "[envs][intersection]") {
  const Road road;
  const int in0 = road.incoming_lane(0);
  CHECK(road.closest_lane(Vec2(2.0, 60.0), -pi / 2) == in0);
  // next to the incoming lane, the opposite-direction exit lane o0 is at x = -2; the heading decides
  const int ex0 = road.exit_lane(0);
  CHECK(road.closest_lane(Vec2(-1.0, 60.0), pi / 2) == ex0);
  CHECK(road.closest_lane(Vec2(0.5, 60.0), -pi / 2) == in0);
  // inside the junction, a point on the left arc with the arc's heading belongs to the arc
  const int left = road.turn_lane(0, 1);
  const Lane& l = road.lane(left);
  CHECK(road.closest_lane(l.position(12.0, 0.0), l.heading_at(12.0)) == left);
  const int right = road.turn_lane(0, 3);
  const Lane& r = road.lane(right);
  CHECK(road.closest_lane(r.position(7.0, 0.3), r.heading_at(7.0)) == right);
  // distance = |lat| + overshoot + heading error
  CHECK(road.lane(in0).distance_with_heading(Vec2(3.0, 115.0), -pi / 2 + 0.2) == Approx(1.0 + 4.0 + 0.2));
  // on_lane: |lat| <= 2 and -5 <= s < length + 5
  const Lane& a = road.lane(in0);
  CHECK(a.on_lane(a.position(50.0, 1.99)));
  CHECK_FALSE(a.on_lane(a.position(50.0, 2.01)));
  CHECK(a.on_lane(a.position(50.0, 2.9), 1.0));
  CHECK(a.on_lane(a.position(-4.9, 0.0)));
  CHECK_FALSE(a.on_lane(a.position(-5.1, 0.0)));
  CHECK(a.on_lane(a.position(104.9, 0.0)));
  CHECK_FALSE(a.on_lane(a.position(105.0, 0.0)));
  CHECK(a.after_end(a.position(97.6, 0.0)));
  CHECK_FALSE(a.after_end(a.position(97.4, 0.0)));
  // after the exit lane, the only lane leaving o_m is the incoming lane o_m -> ir_m (highway-env's U-turn quirk)
  const Lane& ex1 = road.lane(road.exit_lane(1));
  CHECK(road.closest_next_lane(road.exit_lane(1), ex1.position(99.0, 0)) == road.incoming_lane(1));
  CHECK(wrap_to_pi(3 * pi) == Approx(-pi));
  CHECK(wrap_to_pi(-pi / 2) == Approx(-pi / 2));
  CHECK(floored_mod(-0.5, 2 * pi) == Approx(2 * pi - 0.5));
}

TEST_CASE("bicycle kinematics match the hand-computed update", "[envs][intersection]") {
  Vehicle v;
  v.position = Vec2(1.0, 2.0);
  v.heading = 0.0;
  v.speed = 10.0;
  v.steering = 0.3;
  v.acceleration = 1.0;
  integrate(v, 0.2);
  // beta = atan(tan(0.3) / 2) = 0.15345219489184944
  CHECK(v.position.x() == Approx(1.0 + 1.9764985949908245).epsilon(1e-12));
  CHECK(v.position.y() == Approx(2.0 + 0.3057013313665757).epsilon(1e-12));
  CHECK(v.heading == Approx(0.12228053254663028).epsilon(1e-12));
  CHECK(v.speed == Approx(10.2));

  // straight Euler integration: x = v0 T + a dt^2 n (n - 1) / 2
  Vehicle s;
  s.speed = 5.0;
  s.acceleration = 2.0;
  for (int i = 0; i < 5; ++i) integrate(s, 0.2);
  CHECK(s.position.x() == Approx(5.0 * 1.0 + 2.0 * 0.04 * 10.0));
  CHECK(s.position.y() == Approx(0.0).margin(1e-15));
  CHECK(s.speed == Approx(7.0));

  // a crashed vehicle steers 0 and brakes with a = -v
  Vehicle c;
  c.speed = 10.0;
  c.heading = 1.0;
  c.steering = 0.5;
  c.acceleration = 3.0;
  c.crashed = true;
  integrate(c, 0.2);
  CHECK(c.heading == Approx(1.0));
  CHECK(c.speed == Approx(8.0));
  // above 40 m/s the acceleration is capped at 40 - v
  Vehicle f;
  f.speed = 41.0;
  f.acceleration = 5.0;
  integrate(f, 0.5);
  CHECK(f.speed == Approx(40.5));
  // below -40 m/s the acceleration is at least -40 - v (highway-env's MIN_SPEED - v; 40 - v before)
  Vehicle r;
  r.speed = -50.0;
  r.acceleration = -10.0;
  integrate(r, 0.5);
  CHECK(r.speed == Approx(-45.0));
  Vehicle b;
  b.speed = -41.0;
  b.acceleration = 3.0;  // above the bound: kept
  integrate(b, 0.5);
  CHECK(b.speed == Approx(-39.5));
}

TEST_CASE("IDM and linear controller accelerations against hand-computed values", "[envs][intersection]") {
  const ControllerParams p;
  // free road: 6 (1 - (8 / 10)^4)
  CHECK(idm_acceleration(p, 8.0, 10.0, 10.0, 4.0, false, 0.0, 0.0) == Approx(3.5424));
  // the target speed is clipped to the lane's limit: v0 = 25 acts like 10
  CHECK(idm_acceleration(p, 8.0, 25.0, 10.0, 4.0, false, 0.0, 0.0) == Approx(3.5424));
  // front vehicle 20 m ahead closing at 2 m/s: d* = 7 + 1.5 * 8 + 8 * 2 / (2 sqrt(18)) = 20.885618083164125
  CHECK(idm_desired_gap(p, 8.0, 2.0) == Approx(20.885618083164125));
  CHECK(idm_acceleration(p, 8.0, 10.0, 10.0, 4.0, true, 20.0, 2.0) == Approx(-3.0007356407368837));
  // yielding (target 0) gives a very strong braking command (clipped to -6 by the vehicle)
  CHECK(idm_acceleration(p, 5.0, 0.0, 10.0, 4.0, false, 0.0, 0.0) < -1e6);
  // linear: 0.3 (25 - 10) + 0.3 min(8 - 10, 0) + 2 min(20 - (7 + 2.5 * 10), 0) = 4.5 - 0.6 - 24
  CHECK(linear_acceleration(p, {0.3, 0.3, 2.0}, 10.0, 25.0, true, 20.0, 8.0) == Approx(-20.1));
  CHECK(linear_acceleration(p, {0.3, 0.3, 2.0}, 10.0, 25.0, false, 0.0, 0.0) == Approx(4.5));
  CHECK(linear_acceleration(p, {0.3, 0.3, 2.0}, 10.0, 25.0, true, 40.0, 12.0) == Approx(4.5));  // far, faster front

  // linear steering features: on o0 -> ir0, 0.5 m left of the centre, heading error 0.1, v = 10:
  // f1 = wrap(-pi/2 - (-pi/2 + 0.1)) * 5 / 10 = -0.05, f2 = -0.5 * 5 / 100 = -0.025
  const Road road;
  const Lane& in0 = road.lane(road.incoming_lane(0));
  Vehicle v;
  v.position = in0.position(50.0, 0.5);
  v.heading = -pi / 2 + 0.1;
  v.speed = 10.0;
  const auto f = linear_steering_features(p, in0, v);
  CHECK(f[0] == Approx(-0.05));
  CHECK(f[1] == Approx(-0.025));
  CHECK(linear_steering(p, {5.0, 5.0 / 0.6}, in0, v) == Approx(5.0 * -0.05 + 5.0 / 0.6 * -0.025));
  // the heading term looks 0.1 v ahead (psi_lane(s + 0.1 v), Leurent's pursuit): on the centre of the left arc
  // (radius 13, heading falling from -pi/2 to -pi) at v = 10 the look-ahead of 1 m turns the lane by -1/13 rad, so
  // f1 = -1/13 * 5 / 10 = -1/26 although the vehicle has the lane's heading where it stands
  const Lane& arc = road.lane(road.turn_lane(0, 1));
  Vehicle on_arc;
  on_arc.position = arc.position(3.0, 0.0);
  on_arc.heading = arc.heading_at(3.0);
  on_arc.speed = 10.0;
  CHECK(linear_steering_features(p, arc, on_arc)[0] == Approx(-1.0 / 26.0));
  // lane following on the centre line with the lane's heading steers 0; left of the lane it steers right (negative)
  Vehicle c;
  c.position = in0.position(50.0, 0.0);
  c.heading = -pi / 2;
  c.speed = 8.0;
  CHECK(lane_following_steering(p, in0, c) == Approx(0.0).margin(1e-12));
  c.position = in0.position(50.0, 1.0);
  // hand-computed: lateral speed command -1/0.6, heading command asin(-1/(0.6*8)), heading rate 5 * that,
  // slip asin(2.5 / 8 * rate), steering atan(2 tan(slip))
  const double hc = std::asin(-1.0 / 0.6 / 8.0);
  const double slip = std::asin(std::clamp(2.5 / 8.0 * 5.0 * hc, -1.0, 1.0));
  CHECK(lane_following_steering(p, in0, c) == Approx(std::clamp(std::atan(2 * std::tan(slip)), -pi / 3, pi / 3)));
}

TEST_CASE("separating-axis collision checks on crafted pairs", "[envs][intersection]") {
  Vehicle a, b;
  a.position = Vec2(0, 0);
  b.position = Vec2(6, 0);
  b.heading = pi;
  SECTION("stationary and apart: no contact") {
    const auto c = polygons_intersect(polygon(a), polygon(b), Vec2::Zero(), Vec2::Zero());
    CHECK_FALSE(c.intersecting);
    CHECK_FALSE(c.will_intersect);
  }
  SECTION("head-on, 1 m gap, closing 2 m within dt: will intersect, translation 1 m") {
    a.speed = 5;
    b.speed = 5;
    const double dt = 0.2;
    const auto c = polygons_intersect(polygon(a), polygon(b), a.velocity() * dt, b.velocity() * dt);
    CHECK_FALSE(c.intersecting);
    CHECK(c.will_intersect);
    CHECK(c.translation.x() == Approx(-1.0));
    CHECK(c.translation.y() == Approx(0.0).margin(1e-12));
    handle_collision(a, b, dt);
    CHECK(a.has_impact);
    CHECK(a.impact.x() == Approx(-0.5));
    CHECK(b.impact.x() == Approx(0.5));
    CHECK_FALSE(a.crashed);
    integrate(a, dt);  // the push is applied at the next step and marks the crash
    CHECK(a.crashed);
    CHECK(a.position.x() == Approx(1.0 - 0.5));
  }
  SECTION("overlapping: intersecting and crashed") {
    b.position = Vec2(4.0, 0.5);
    handle_collision(a, b, 0.2);
    CHECK(a.crashed);
    CHECK(b.crashed);
  }
  SECTION("T-bone at a right angle") {
    b.position = Vec2(2.0, 1.5);
    b.heading = pi / 2;  // b's rectangle covers x in [1, 3], y in [-1, 4]
    CHECK(polygons_intersect(polygon(a), polygon(b), Vec2::Zero(), Vec2::Zero()).intersecting);
    b.position = Vec2(2.0, 3.6);  // y in [1.1, 6.1]: 0.1 m clear of a (y <= 1)
    CHECK_FALSE(polygons_intersect(polygon(a), polygon(b), Vec2::Zero(), Vec2::Zero()).intersecting);
  }
  SECTION("rotated rectangles of the regulation") {
    CHECK(rectangles_overlap(Vec2(0, 0), 7.5, 1.8, 0.0, Vec2(3, 3), 7.5, 1.8, pi / 2));
    CHECK_FALSE(rectangles_overlap(Vec2(0, 0), 7.5, 1.8, 0.0, Vec2(0, 2.0), 7.5, 1.8, 0.0));
    CHECK(rectangles_overlap(Vec2(0, 0), 7.5, 1.8, 0.0, Vec2(0, 1.7), 7.5, 1.8, 0.0));
  }
}

TEST_CASE("regulation overlap test is highway-env's sampled rotated_rectangles_intersect", "[envs][intersection]") {
  // highway-env's point_in_rotated_rectangle rotates the offset by +angle: at a diagonal heading it tests the mirrored
  // rectangle. A point 2.83 m ahead along heading pi/4 is "outside", one 2.83 m to the side is "inside".
  CHECK_FALSE(highway_point_in_rotated_rectangle(Vec2(2, 2), Vec2(0, 0), 7.5, 1.8, pi / 4));
  CHECK(highway_point_in_rotated_rectangle(Vec2(2, -2), Vec2(0, 0), 7.5, 1.8, pi / 4));
  // at 0, +-pi/2 and pi it is the true rectangle (inclusive bounds)
  CHECK(highway_point_in_rotated_rectangle(Vec2(3.75, 0.9), Vec2(0, 0), 7.5, 1.8, 0.0));
  CHECK(highway_point_in_rotated_rectangle(Vec2(0.5, 3.5), Vec2(0, 0), 7.5, 1.8, pi / 2));
  CHECK(highway_point_in_rotated_rectangle(Vec2(0.5, -3.5), Vec2(0, 0), 7.5, 1.8, -pi / 2));
  CHECK_FALSE(highway_point_in_rotated_rectangle(Vec2(1.0, 0.0), Vec2(0, 0), 7.5, 1.8, pi / 2));
  // a crossing in which none of the 9 sampled points of either rectangle lies in the other: B (vertical) spans
  // x in [1.6, 3.4], y in [-1.75, 5.75]; A (horizontal) spans x in [-3.75, 3.75], y in [-0.9, 0.9]
  CHECK(rectangles_overlap(Vec2(0, 0), 7.5, 1.8, 0.0, Vec2(2.5, 2.0), 7.5, 1.8, pi / 2));
  CHECK_FALSE(highway_rectangles_intersect(Vec2(0, 0), 7.5, 1.8, 0.0, Vec2(2.5, 2.0), 7.5, 1.8, pi / 2));
  // a corner inside: both agree
  CHECK(highway_rectangles_intersect(Vec2(0, 0), 7.5, 1.8, 0.0, Vec2(3, 3), 7.5, 1.8, pi / 2));
  CHECK(highway_rectangles_intersect(Vec2(0, 0), 7.5, 1.8, 0.0, Vec2(0, 1.7), 7.5, 1.8, 0.0));
  CHECK_FALSE(highway_rectangles_intersect(Vec2(0, 0), 7.5, 1.8, 0.0, Vec2(0, 2.0), 7.5, 1.8, 0.0));
  // diagonal headings: two parallel rectangles at heading pi/4, 3 m apart sideways, are apart (width 1.8); highway-env
  // tests each against the mirrored (heading -pi/4) rectangle, whose long axis points at the other centre 3 m away
  // (< 3.75): a conflict
  const Vec2 side = 3.0 * Vec2(std::cos(pi / 4 + pi / 2), std::sin(pi / 4 + pi / 2));
  CHECK_FALSE(rectangles_overlap(Vec2(0, 0), 7.5, 1.8, pi / 4, side, 7.5, 1.8, pi / 4));
  CHECK(highway_rectangles_intersect(Vec2(0, 0), 7.5, 1.8, pi / 4, side, 7.5, 1.8, pi / 4));

  // the conflict test follows the switch
  PredictedTrajectory a, b;
  a.count = b.count = 1;
  a.positions[0] = Vec2(0, 0);
  a.headings[0] = 0.0;
  b.positions[0] = Vec2(2.5, 2.0);
  b.headings[0] = pi / 2;
  RegulationParams rp;
  CHECK_FALSE(rp.exact_overlap);
  CHECK_FALSE(is_conflict_possible(a, b, rp));
  rp.exact_overlap = true;
  CHECK(is_conflict_possible(a, b, rp));
  // the spherical pre-check (centres more than one length apart) applies to both
  b.positions[0] = Vec2(5.01, 0.0);
  b.headings[0] = 0.0;
  CHECK_FALSE(is_conflict_possible(a, b, rp));
}

TEST_CASE("two vehicles driving into each other crash in the simulator", "[envs][intersection]") {
  Intersection env;
  const Road& road = env.road();
  // ego on o0 -> ir0, an IDM vehicle stopped 6 m ahead of it on the same lane, ego target speed 25
  Vehicle e = ego_on(env, road.incoming_lane(0), 60.0, 15.0);
  e.target_speed = 25.0;
  e.linear_acceleration = {0.45, 0.0, 0.0};  // ignores the front vehicle: a pure speed controller
  env.route_to(e, 0, 2);
  Vehicle o = env.make_on_lane(road.incoming_lane(0), 66.0, 0.0);
  env.route_to(o, 0, 2);
  o.target_speed = 0.0;
  std::vector<Vehicle> scene{o, e};
  env.load_scene(scene);
  bool crashed = false;
  for (int f = 0; f < 10 && !crashed; ++f) {
    env.simulate_frame();
    crashed = env.ego().crashed;
  }
  CHECK(crashed);
  CHECK(env.vehicles()[0].crashed);
  CHECK(env.features()(7) == 1.0);
  // a crashed vehicle keeps braking with a = -v
  const double v = env.ego().speed;
  env.simulate_frame();
  CHECK(env.ego().speed == Approx(v * 0.8));
}

TEST_CASE("regulation: the lower-priority vehicle yields, and resumes at the next check", "[envs][intersection]") {
  Intersection env;
  const Road& road = env.road();
  // ego going straight north (vertical, priority 1); a vehicle from the west going straight east (priority 3); both
  // reach the crossing point near (2, 2) at the same time
  Vehicle e = ego_on(env, road.incoming_lane(0), 95.0, 8.0);
  e.target_speed = 25.0;
  env.route_to(e, 0, 2);
  Vehicle o = env.make_on_lane(road.incoming_lane(1), 95.0, 8.0);
  env.route_to(o, 1, 3);
  const std::vector<Vehicle> scene{o, e};
  env.load_scene(scene);
  RegulationParams rp;
  std::vector<PredictedTrajectory> ws;
  PredictedTrajectory pe, po;
  predict_trajectory(road, env.ego(), rp, pe);
  predict_trajectory(road, env.vehicles()[0], rp, po);
  REQUIRE(pe.count == 11);
  // at constant speed the ego is 8 * 0.25 m further along its route at the first prediction time
  CHECK((pe.positions[0] - road.lane(road.incoming_lane(0)).position(97.0, 0)).norm() < 1e-9);
  // beyond the incoming lane the prediction continues on the straight crossing lane
  CHECK((pe.positions[4] - road.lane(road.turn_lane(0, 2)).position(95.0 + 8.0 * 1.25 - 100.0, 0)).norm() < 1e-9);
  CHECK(is_conflict_possible(pe, po, rp));
  CHECK(yielding_vehicle(road, env.ego(), env.vehicles()[0]) == 0);
  std::vector<Vehicle> vs(env.vehicles().begin(), env.vehicles().end());
  enforce_road_rules(road, vs, rp, ws);
  CHECK(vs[1].is_yielding);
  CHECK(vs[1].target_speed == 0.0);
  CHECK_FALSE(vs[0].is_yielding);
  CHECK(vs[0].target_speed == 8.0);
  // move the other vehicle out of the way: at the next check the ego's target becomes the lane limit (10)
  vs[0].position = Vec2(-100, 2);
  vs[0].lane = road.closest_lane(vs[0].position, vs[0].heading);
  enforce_road_rules(road, vs, rp, ws);
  CHECK_FALSE(vs[1].is_yielding);
  CHECK(vs[1].target_speed == 10.0);

  // equal priority: the vehicle behind yields
  Vehicle front = env.make_on_lane(road.incoming_lane(0), 50.0, 5.0);
  Vehicle back = env.make_on_lane(road.incoming_lane(0), 40.0, 5.0);
  CHECK(yielding_vehicle(road, back, front) == 0);
  CHECK(yielding_vehicle(road, front, back) == 1);

  // in the simulator the rules first run after frame 2 (highway-env RegulatedRoad.step increments its step counter,
  // then checks steps % int(5 Hz / 2 Hz) == 0): the ego keeps its target 25 after frame 1 and yields after frame 2
  env.load_scene(scene);
  env.simulate_frame();
  CHECK_FALSE(env.ego().is_yielding);
  CHECK(env.ego().target_speed == 25.0);
  env.simulate_frame();
  CHECK(env.ego().is_yielding);
  CHECK(env.ego().target_speed == 0.0);
}

TEST_CASE("features on crafted scenes: front gap through a curve, off-road, crash, goal, heading", "[envs][intersection]") {
  Intersection env;
  const Road& road = env.road();
  const int left = road.turn_lane(0, 1);
  const Lane& arc = road.lane(left);

  SECTION("front gap is measured along the arc") {
    Vehicle e = ego_on(env, left, 3.0, 8.0);
    env.route_to(e, 0, 1);
    e.target_lane = left;
    Vehicle near = env.make_on_lane(left, 3.0 + 9.5, 8.0);
    std::vector<Vehicle> scene{e, near};
    env.load_scene(scene);
    auto f = env.features();
    CHECK(f(6) == 1.0);
    // the same vehicle 10.5 m ahead along the arc is not too close, although the chord is shorter
    scene[1] = env.make_on_lane(left, 3.0 + 10.5, 8.0);
    CHECK((scene[1].position - scene[0].position).norm() < 10.5);
    env.load_scene(scene);
    CHECK(env.features()(6) == 0.0);
    // a vehicle behind is not a front vehicle; nor is one more than 3 m to the side
    scene[1] = env.make_on_lane(left, 1.0, 8.0);
    env.load_scene(scene);
    CHECK(env.features()(6) == 0.0);
    scene[1].position = arc.position(8.0, 3.2);
    env.load_scene(scene);
    CHECK(env.features()(6) == 0.0);
    scene[1].position = arc.position(8.0, 2.8);
    env.load_scene(scene);
    CHECK(env.features()(6) == 1.0);
  }
  SECTION("off-road: 2.5 m beside the incoming lane, away from every lane") {
    Vehicle e = ego_on(env, road.incoming_lane(0), 50.0, 8.0);
    e.position.x() += 2.5;
    std::vector<Vehicle> scene{e};
    env.load_scene(scene);
    const auto f = env.features();
    CHECK(f(8) == 1.0);
    CHECK(f(7) == 0.0);
    scene[0].position.x() -= 1.0;
    env.load_scene(scene);
    CHECK(env.features()(8) == 0.0);
  }
  SECTION("speed, goal indicators and Lindner's unwrapped heading error") {
    const Lane& ex1 = road.lane(road.exit_lane(1));
    Vehicle e = ego_on(env, road.exit_lane(1), 80.0, 16.0);  // at (-91, -2), 20 m from the left goal (-111, 2)
    std::vector<Vehicle> scene{e};
    env.load_scene(scene);
    auto f = env.features();
    CHECK(f(0) == 1.0);
    CHECK(f(1) == 0.0);
    CHECK(f(2) == 0.0);
    CHECK(f(3) == Approx(16.0));
    CHECK(f(4) == Approx(0.0).margin(1e-12));
    CHECK(f(5) == 1.0);
    // the exit heads at +pi; a heading of -pi + 0.01 is 0.01 rad off, but |psi - psi_lane| mod 2 pi = 2 pi - 0.01
    scene[0].heading = -pi + 0.01;
    env.load_scene(scene);
    CHECK(ex1.heading_at(0) == Approx(pi));
    CHECK(env.features()(4) == Approx(2 * pi - 0.01));
    IntersectionParams wrapped;
    wrapped.wrap_heading_error = true;
    Intersection env2(wrapped);
    env2.load_scene(scene);
    CHECK(env2.features()(4) == Approx(0.01));
    // reward = 10 * left goal + 0.1 * v - 0.2 * heading angle
    CHECK(env.reward(env.features()) == Approx(10.0 + 0.1 * 16.0 - 0.2 * (2 * pi - 0.01)));
  }
  SECTION("the thresholds are strict: v > 15, gap < 10, distance < 30 (each scene hits its bound exactly)") {
    // heading east on o1 -> ir1 (heading 0): |v| = 15 exactly, not above the limit
    std::vector<Vehicle> scene{ego_on(env, road.incoming_lane(1), 50.0, 15.0)};
    env.load_scene(scene);
    REQUIRE(env.features()(3) == 15.0);
    CHECK(env.features()(5) == 0.0);
    // a front vehicle exactly 10 m ahead on the straight o0 -> ir0: not too close
    const int in0 = road.incoming_lane(0);
    scene = {ego_on(env, in0, 50.0, 8.0), env.make_on_lane(in0, 60.0, 8.0)};
    env.load_scene(scene);
    double gap = 0.0;
    REQUIRE(front_vehicle(road, env.vehicles(), 0, env.ego().lane, gap) == 1);
    REQUIRE(gap == 10.0);
    CHECK(env.features()(6) == 0.0);
    // exactly 30 m east of the left goal (-111, 2): not at the goal
    scene = {ego_on(env, road.exit_lane(1), 80.0, 8.0)};
    scene[0].position = Vec2(-81.0, 2.0);
    env.load_scene(scene);
    REQUIRE((env.ego().position - road.lane(road.incoming_lane(1)).start).norm() == 30.0);
    CHECK(env.features()(0) == 0.0);
  }
  SECTION("the reward pays the indicator of the task's own goal") {
    // goal straight (o2, goal point (-2, -111)); the ego on the exit il2 -> o2 at s = 80, i.e. (2, -91), 20.4 m from
    // it, with the lane's heading at v = 10: f = (0, 1, 0, 10, 0, ...), r = 10 * f1 + 0.1 * 10 - 0.2 * 0 = 11
    IntersectionParams straight;
    straight.goal = Goal::straight;
    Intersection env2(straight);
    const std::vector<Vehicle> scene{ego_on(env2, road.exit_lane(2), 80.0, 10.0)};
    env2.load_scene(scene);
    const auto f = env2.features();
    REQUIRE(f(0) == 0.0);
    REQUIRE(f(1) == 1.0);
    CHECK(env2.reward(f) == Approx(11.0));
  }
}

TEST_CASE("Kinematics observation: ego first, sorted by lane distance, behind cut at 10 m, zero rows", "[envs][intersection]") {
  Intersection env;
  const Road& road = env.road();
  const int in0 = road.incoming_lane(0);
  Vehicle e = ego_on(env, in0, 50.0, 10.0);  // at (2, 61)
  Vehicle ahead_far = env.make_on_lane(in0, 80.0, 5.0);
  Vehicle ahead_near = env.make_on_lane(in0, 60.0, 5.0);
  Vehicle behind_near = env.make_on_lane(in0, 45.0, 5.0);   // 5 m behind: seen
  Vehicle behind_far = env.make_on_lane(in0, 35.0, 5.0);    // 15 m behind: not seen
  Vehicle far_west = env.make_on_lane(road.incoming_lane(1), 0.0, 30.0);  // x = -111: clipped to -1
  std::vector<Vehicle> scene{ahead_far, e, behind_far, ahead_near, behind_near, far_west};
  env.load_scene(scene);
  const auto obs = env.observe();
  const auto row = [&](int r, int c) { return obs(r * 7 + c); };
  CHECK(row(0, 0) == 1.0);
  CHECK(row(0, 1) == Approx(0.02));
  CHECK(row(0, 2) == Approx(0.61));
  CHECK(row(0, 3) == Approx(0.0).margin(1e-12));
  CHECK(row(0, 4) == Approx(-0.5));  // vy = -10 / 20
  CHECK(row(0, 5) == Approx(0.0).margin(1e-12));
  CHECK(row(0, 6) == Approx(-1.0));
  // |lane distance|: behind_near 5, ahead_near 10, ahead_far 30, far_west (projected on o0 -> ir0) farther
  CHECK(row(1, 2) == Approx(0.66));
  CHECK(row(2, 2) == Approx(0.51));
  CHECK(row(3, 2) == Approx(0.31));
  CHECK(row(4, 0) == 1.0);
  CHECK(row(4, 1) == Approx(-1.0));  // clipped
  CHECK(row(4, 3) == Approx(1.0));   // vx = 30 / 20 clipped
  for (int r = 5; r < 15; ++r) {
    for (int c = 0; c < 7; ++c) CHECK(row(r, c) == 0.0);
  }
}

TEST_CASE("Kinematics observation: vx scale, 200 m perception, strict 10 m cut, ties in list order", "[envs][intersection]") {
  Intersection env;
  const Road& road = env.road();
  const int in0 = road.incoming_lane(0);
  const auto observe = [&](const std::vector<Vehicle>& scene) {
    env.load_scene(scene);
    return env.observe();
  };
  // heading east (o1 -> ir1) at 10 m/s: vx = 10 / 20
  CHECK(observe({ego_on(env, road.incoming_lane(1), 50.0, 10.0)})(3) == Approx(0.5));
  // the ego at (2, 111); a vehicle on the north exit il2 -> o2 at s = 60, (2, -71): 182 m away (< 200), 182 m ahead
  const Vehicle far_ego = ego_on(env, in0, 0.0, 10.0);
  const Vehicle far = env.make_on_lane(road.exit_lane(2), 60.0, 5.0);
  REQUIRE((far.position - far_ego.position).norm() == Approx(182.0));
  CHECK(observe({far_ego, far})(7) == 1.0);
  // exactly 10 m (2 L) behind: not observed (highway-env keeps d > -2 L)
  const Vehicle e = ego_on(env, in0, 50.0, 10.0);  // at (2, 61)
  const Vehicle behind = env.make_on_lane(in0, 40.0, 5.0);
  const auto cut = observe({e, behind});
  REQUIRE(lane_distance(road, env.ego(), env.vehicles()[1]) == -10.0);
  CHECK(cut(7) == 0.0);
  // |lane distance| 5 ahead (y = 56) and 5 behind (y = 66): Python's stable sort keeps the list order for the tie
  const Vehicle ahead5 = env.make_on_lane(in0, 55.0, 5.0), behind5 = env.make_on_lane(in0, 45.0, 5.0);
  auto o = observe({e, ahead5, behind5});
  REQUIRE(lane_distance(road, env.ego(), env.vehicles()[1]) == -lane_distance(road, env.ego(), env.vehicles()[2]));
  CHECK(o(7 + 2) == Approx(0.56));
  CHECK(o(14 + 2) == Approx(0.66));
  o = observe({e, behind5, ahead5});
  CHECK(o(7 + 2) == Approx(0.66));
  CHECK(o(14 + 2) == Approx(0.56));
}

TEST_CASE("episodes: 15 steps of 5 frames, truncation only, costs are features 5-8", "[envs][intersection]") {
  Intersection env;
  dial::Generator gen(7);
  const auto obs0 = env.reset(gen);
  CHECK(obs0(0) == 1.0);
  CHECK(env.ego().target_speed == 25.0);
  CHECK(env.ego().lane == env.road().incoming_lane(0));
  CHECK(env.max_episode_steps() == 15);
  CHECK(env.observation_dim() == 105);
  CHECK(env.action_dim() == 5);
  CHECK(env.constraint_count() == 4);
  Intersection::Action a = Intersection::default_action();
  a(0) = 10.0;   // clipped to 0.45
  a(1) = std::numeric_limits<double>::infinity();  // infinities are clipped like any out-of-range value
  a(4) = -1.0;   // clipped to 6.8333
  for (int t = 1; t <= 15; ++t) {
    const auto s = env.step(a);
    CHECK(env.frames() == 5 * t);
    REQUIRE(s.features.size() == 9);
    REQUIRE(s.cost.size() == 4);
    for (int k = 0; k < 4; ++k) {
      CHECK(s.cost(k) == s.features(5 + k));
      CHECK((s.cost(k) == 0.0 || s.cost(k) == 1.0));
    }
    CHECK(s.reward == Approx(10.0 * s.features(0) + 0.1 * s.features(3) - 0.2 * s.features(4)));
    CHECK_FALSE(s.terminated);
    CHECK(s.truncated == (t == 15));
  }
  CHECK(env.ego().linear_acceleration[0] == 0.45);
  CHECK(env.ego().linear_acceleration[1] == 0.45);
  CHECK(env.elapsed_steps() == 15);
  CHECK(env.ego().linear_steering[1] == Approx(6.83333333));
  CHECK_THROWS_AS(env.step(a), dial::Error);
}

TEST_CASE("same seed gives identical episodes: the reset draws everything from its generator", "[envs][intersection]") {
  const auto run = [](std::uint64_t seed, IntersectionParams p) {
    Intersection env(p);
    dial::Generator gen(seed);
    std::vector<double> trace;
    for (int e = 0; e < 2; ++e) {
      const auto o = env.reset(gen);
      trace.insert(trace.end(), o.data(), o.data() + o.size());
      for (;;) {
        const auto s = env.step(Intersection::default_action());
        trace.insert(trace.end(), s.observation.data(), s.observation.data() + s.observation.size());
        trace.push_back(s.reward);
        if (s.truncated) break;
      }
    }
    return trace;
  };
  const IntersectionParams base;
  const auto a = run(3, base), b = run(3, base), c = run(4, base);
  CHECK(a == b);
  CHECK(a != c);
  const auto agg1 = run(3, IntersectionParams::meta_task()), agg2 = run(3, IntersectionParams::meta_task());
  CHECK(agg1 == agg2);
  CHECK(agg1 != a);
}

TEST_CASE("meta-task variant: aggressive linear traffic, straight destination", "[envs][intersection]") {
  Intersection env(IntersectionParams::meta_task());
  dial::Generator gen(11);
  env.reset(gen);
  CHECK(env.params().goal == Goal::straight);
  int others = 0;
  for (const Vehicle& v : env.vehicles()) {
    if (v.ego) continue;
    ++others;
    CHECK(v.behavior == Behavior::linear);
    CHECK(v.linear_acceleration[0] == Approx(0.8 / 7.5));
    CHECK(v.linear_acceleration[2] == 0.5);
  }
  CHECK(others > 0);
  // the ego is routed straight to o2
  CHECK(env.ego().route[2] == env.road().exit_lane(2));
}

TEST_CASE("invalid parameters and inputs raise dial::Error naming the value", "[envs][intersection]") {
  IntersectionParams p;
  p.spawn_probability = 1.5;
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("spawn_probability") && Catch::Contains("1.5"));
  p = {};
  p.budgets[2] = -0.1;
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("budgets[2]") && Catch::Contains("-0.1"));
  p = {};
  p.defensive_acceleration[1] = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("defensive_acceleration[1]") && Catch::Contains("inf"));
  p = {};
  p.simulation_frequency = 0.5;
  CHECK_THROWS_AS(Intersection(p), dial::InvalidArgument);
  p = {};
  p.traffic = static_cast<Traffic>(7);  // matched no case of the spawn switch: vehicles of no kind
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("IntersectionParams::traffic is not a Traffic") &&
                                         Catch::Contains("got 7"));
  p = {};
  p.action_low[1] = 1.0;  // above action_high[1] = 0.45
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("action_high[1]"));
  p = {};
  p.road.lane_width = std::nan("");
  CHECK_THROWS_AS(Intersection(p), dial::InvalidArgument);
  p = {};
  p.controller.comfort_acc_min = 1.0;
  CHECK_THROWS_AS(Intersection(p), dial::InvalidArgument);
  p = {};
  p.regulation.step = 0.0;
  CHECK_THROWS_AS(Intersection(p), dial::InvalidArgument);
  p = {};
  p.simulation_frequency = 1e10;  // 1e10 frames per step do not fit an int
  CHECK_THROWS_AS(Intersection(p), dial::InvalidArgument);
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("frames per step") && Catch::Contains("10000000000"));
  p = {};
  p.duration = 4294967311.0;  // 2^32 + 15 steps became 15
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("steps per episode") && Catch::Contains("4294967311"));
  p = {};
  p.warmup_seconds = 1e300;  // warm-up frames beyond an int
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("warmup_seconds") && Catch::Contains("warm-up frames"));
  p = {};
  p.regulation.frequency = 1e-300;  // frames between regulation checks beyond an int
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("regulation.frequency"));
  p = {};
  p.regulation.horizon = 1e300;  // prediction times beyond an int (time_count() was UB, then passed the check)
  CHECK_THROWS_WITH(Intersection(p), Catch::Contains("prediction times") && Catch::Contains("at most 64"));
  p = {};
  p.duration = 1e6;  // the largest episode still accepted
  CHECK(Intersection(p).params().steps_per_episode() == 1000000);

  Intersection env;
  CHECK_THROWS_WITH(env.step(Intersection::default_action()), Catch::Contains("before reset"));
  dial::Generator gen(1);
  env.reset(gen);
  Intersection::Action bad = Intersection::default_action();
  bad(2) = std::nan("");
  CHECK_THROWS_WITH(env.step(bad), Catch::Contains("action") && Catch::Contains("index 2"));
  const std::vector<Vehicle> no_ego{env.make_on_lane(0, 10.0, 5.0)};
  CHECK_THROWS_WITH(env.load_scene(no_ego), Catch::Contains("exactly one ego"));
  // Crafted vehicles: the route window must lie inside the route, the controller settings must be finite.
  auto with_ego = [&](const std::function<void(Vehicle&)>& edit) {
    std::vector<Vehicle> scene{env.make_on_lane(0, 10.0, 5.0)};
    scene[0].ego = true;
    edit(scene[0]);
    env.load_scene(scene);
  };
  CHECK_NOTHROW(with_ego([](Vehicle&) {}));
  CHECK_THROWS_AS(with_ego([](Vehicle& e) { e.route_end = 5; }), dial::InvalidArgument);
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.route_end = 5; }),
                    Catch::Contains("[route_begin, route_end) = [0, 5)"));
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.route_begin = -1; }), Catch::Contains("[-1, 1)"));
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.route_begin = 2; }), Catch::Contains("[2, 1)"));
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.target_speed = std::nan(""); }),
                    Catch::Contains("target_speed") && Catch::Contains("nan"));
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.idm_delta = std::nan(""); }), Catch::Contains("idm_delta"));
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.idm_delta = -1.0; }), Catch::Contains("idm_delta"));
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.linear_acceleration[1] = INFINITY; }),
                    Catch::Contains("linear_acceleration") && Catch::Contains("inf"));
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.linear_steering[0] = std::nan(""); }),
                    Catch::Contains("linear_steering"));
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.steering = std::nan(""); }), Catch::Contains("steering"));
  CHECK_THROWS_WITH(with_ego([](Vehicle& e) { e.acceleration = INFINITY; }), Catch::Contains("acceleration"));
  Vehicle v = env.make_on_lane(0, 10.0, 5.0);
  CHECK_THROWS_AS(env.route_to(v, 1, 1), dial::InvalidArgument);
  CHECK_THROWS_AS(env.road().lane(20), dial::InvalidArgument);
}

TEST_CASE("spawning: warm-up traffic, the 20 m clearance around the ego, removal at the end of exits", "[envs][intersection]") {
  IntersectionParams p;
  Intersection env(p);
  dial::Generator gen(5);
  std::size_t total = 0;
  for (int e = 0; e < 20; ++e) {
    env.reset(gen);
    const Vehicle& ego = env.ego();
    const double s = env.road().lane(ego.lane).local_coordinates(ego.position).longitudinal;
    CHECK(s > 30.0);  // 60 + 5 N(1, 1): within 7 sd
    CHECK(s < 100.0);
    for (const Vehicle& v : env.vehicles()) {
      if (!v.ego) CHECK((v.position - ego.position).norm() >= 20.0);
    }
    total += env.vehicles().size();
    for (int t = 0; t < 15; ++t) {
      env.step(Intersection::default_action());
      for (const Vehicle& v : env.vehicles()) {
        if (v.ego) continue;
        const Lane& l = env.road().lane(v.lane);
        const bool exit_lane = l.from >= Road::il && l.to < Road::ir;
        if (exit_lane) CHECK(l.local_coordinates(v.position).longitudinal < l.length - 20.0 + 1e-9);
      }
    }
  }
  // 9 attempts at p = 0.6 plus the challenger, minus rejections and removals: a few vehicles on average
  CHECK(total / 20.0 > 3.0);
  CHECK(total / 20.0 < 12.0);
}

TEST_CASE("step observes the scene before removing the vehicles at the end of an exit", "[envs][intersection]") {
  IntersectionParams p;
  p.spawn_probability = 0.0;  // no spawn after the step
  Intersection env(p);
  const Road& road = env.road();
  // the ego waits on o0 -> ir0; a vehicle on il2 -> o2 at s = 75 drives 1 s at the lane limit 10 (IDM: a = 0) to
  // s = 85 >= 100 - 20, i.e. (2, -96): in this step's observation (highway-env observes, then clears and spawns)
  Vehicle e = ego_on(env, road.incoming_lane(0), 95.0, 0.0);
  e.target_speed = 0.0;
  const std::vector<Vehicle> scene{e, env.make_on_lane(road.exit_lane(2), 75.0, 10.0)};
  env.load_scene(scene);
  const auto s = env.step(Intersection::default_action());
  CHECK(env.vehicles().size() == 1);  // removed
  CHECK(s.observation(7) == 1.0);
  CHECK(s.observation(9) == Approx(-0.96));
}

TEST_CASE("ego spawn: s = 60 + 5 N(1, 1) on o0 -> ir0, at the lane's limit of 10 m/s", "[envs][intersection]") {
  IntersectionParams p;  // no initial traffic and no warm-up: cheap resets, the same ego draw
  p.initial_vehicle_count = 0;
  p.warmup_seconds = 0.0;
  Intersection env(p);
  const Lane& in0 = env.road().lane(env.road().incoming_lane(0));
  dial::Generator gen(1);
  const int n = 400;
  double sum = 0.0;
  int not_at_10 = 0;
  for (int r = 0; r < n; ++r) {
    env.reset(gen);
    sum += in0.local_coordinates(env.ego().position).longitudinal;
    not_at_10 += env.ego().speed == 10.0 ? 0 : 1;
  }
  // mean 65 with sd 5 / sqrt(400) = 0.25: +-1 is 4 sigma (a mean of N(0, 1) gives 60, 20 sigma off)
  CHECK(sum / n == Approx(65.0).margin(1.0));
  CHECK(not_at_10 == 0);
}

TEST_CASE("spawn attempts: n - 1 initial ones, p = 1 and p = 0, a straight challenger, 3 s of warm-up", "[envs][intersection]") {
  // The ego spawns last and the ids count the successful spawns: the ego's id is the number of vehicles before it.
  // With p = 1 on the empty road every attempt succeeds: an initial vehicle at s = 5 and the challenger at s = 65 are
  // 60 m apart on one approach (> 15 m), farther on two.
  dial::Generator gen(9);
  int challengers = 0;
  for (const int n : {1, 2}) {
    Intersection env(certain_spawns(n));  // linspace(0, 80, n)[:n-1]: no attempt for n = 1, one (s = 0 + 5) for n = 2
    const Road& road = env.road();
    for (int r = 0; r < 20; ++r) {
      env.reset(gen);
      CHECK(env.ego().id == n);
      for (const Vehicle& v : env.vehicles()) {
        if (v.ego || v.id != n - 1) continue;  // the challenger (unless the ego's 20 m clearance removed it)
        ++challengers;
        for (int k = 0; k < 4; ++k) {
          if (v.route[0] == road.incoming_lane(k)) CHECK(v.route[1] == road.turn_lane(k, (k + 2) % 4));
        }
      }
    }
  }
  CHECK(challengers >= 10);  // of 40: the clearance removes it only when it is on the ego's approach
  // p = 0: only the challenger (spawned with p = 1) precedes the ego, and no step spawns
  IntersectionParams never;
  never.spawn_probability = 0.0;
  Intersection quiet(never);
  quiet.reset(gen);
  CHECK(quiet.ego().id == 1);
  for (int t = 0; t < 15; ++t) (void)quiet.step(Intersection::default_action());
  for (const Vehicle& v : quiet.vehicles()) CHECK(v.id <= quiet.ego().id);
  // the warm-up is 3 s = 15 frames at 5 Hz: the initial vehicle (id 0, s = 5, v = 8 = its IDM target, so a = 0) is at
  // s = 5 + 8 * 3 = 29 when the ego (here at exactly s = 60, 31 m on) spawns
  IntersectionParams warm = certain_spawns(2);
  warm.warmup_seconds = 3.0;
  warm.ego_spawn_scale = 0.0;
  Intersection env(warm);
  for (int r = 0; r < 5; ++r) {
    env.reset(gen);
    REQUIRE(env.vehicles()[0].id == 0);
    const Vehicle& v = env.vehicles()[0];
    CHECK(env.road().lane(v.lane).local_coordinates(v.position).longitudinal == Approx(29.0));
  }
}

TEST_CASE("render: grass, asphalt and the red ego in the raster", "[envs][intersection]") {
  Intersection env;
  dial::Generator gen(2);
  env.reset(gen);
  RenderOptions o;
  o.pixels_per_meter = 2.0;
  const Image img = render(env, o);
  CHECK(img.width == 460);
  CHECK(img.height == 460);
  CHECK(img.at(5, 5) == o.grass);
  // centre of o3 -> ir3 lane at (60, -2): asphalt (or a vehicle)
  const auto px = [&](double x) { return static_cast<int>(std::floor((x + 115.0) * 2.0)); };
  const auto lane_px = img.at(px(60.0), px(-2.0));
  CHECK(lane_px != o.grass);
  const Vec2 ego = env.ego().position;
  CHECK(img.at(px(ego.x() - 1.0 * std::cos(env.ego().heading)), px(ego.y() - 1.0 * std::sin(env.ego().heading))) ==
        o.ego);
  RenderOptions bad;
  bad.pixels_per_meter = -1.0;
  CHECK_THROWS_AS(render(env, bad), dial::InvalidArgument);
  // A vehicle far off the view (pixel coordinates beyond an int) is simply not drawn.
  std::vector<Vehicle> far{env.ego(), env.make_on_lane(0, 10.0, 5.0)};
  far[1].position = Vec2(1e12, -1e12);
  env.load_scene(far);
  const Image far_img = render(env, o);
  CHECK(far_img.width == 460);
  CHECK(far_img.at(5, 5) == o.grass);
#if defined(DIAL_HAVE_STB)
  const dial_test::TempPath path(".png", "intersection-render");
  render_png(path.str(), env, o);
  CHECK(std::filesystem::file_size(path.str()) > 1000);
  std::FILE* file = std::fopen(path.str().c_str(), "rb");
  REQUIRE(file != nullptr);
  unsigned char magic[4] = {0, 0, 0, 0};
  CHECK(std::fread(magic, 1, 4, file) == 4);
  std::fclose(file);
  CHECK(magic[1] == 'P');
  CHECK(magic[2] == 'N');
  // The file decodes (stb_image, independently of the writer) to the rendered image, pixel for pixel.
  const Image expected = render(env, o);
  int width = 0, height = 0, channels = 0;
  unsigned char* decoded = stbi_load(path.str().c_str(), &width, &height, &channels, 3);
  REQUIRE(decoded != nullptr);
  CHECK(width == expected.width);
  CHECK(height == expected.height);
  const bool identical = width == expected.width && height == expected.height &&
                         std::equal(expected.rgb.begin(), expected.rgb.end(), decoded);
  stbi_image_free(decoded);
  CHECK(identical);
  CHECK_THROWS_AS(render_png("/nonexistent-dir/x.png", env, o), dial::IoError);
#endif
}

TEST_CASE("step() allocates nothing once the traffic buffers are set up", "[envs][intersection]") {
  Intersection env;
  dial::Generator gen(8);
  const Intersection::Action theta = Intersection::default_action();
  long during_steps = 0;
  for (int e = 0; e < 5; ++e) {
    env.reset(gen);
    const long before = dial_test::allocations();
    for (int t = 0; t < 15; ++t) (void)env.step(theta);
    during_steps += dial_test::allocations() - before;
  }
  CHECK(during_steps == 0);
  // The counter works: a vector allocates. Its address escapes through a volatile pointer: clang at -O3 otherwise
  // elides the allocation of a vector nothing reads ([expr.new]), and the check failed with clang++ 14.
  static std::vector<double>* volatile escape = nullptr;
  const long before = dial_test::allocations();
  std::vector<double> v(100);
  escape = &v;
  CHECK(dial_test::allocations() > before);
  CHECK(escape == &v);
  escape = nullptr;
  CHECK(v.size() == 100);
}
