// Tests of PointGoal on MuJoCo: observation layout, pseudo-lidar, cost, reward, goal respawn, robot behaviour.
// Reference: ENVIRONMENTS.md section 4 (Safety Gym Goal1, 8 lidar bins; behaviour measured in MuJoCo 2.2.2).
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include "allocation_counter.hpp"
#include "dial/concepts.hpp"
#include "dial/envs/point_goal.hpp"
#include "temp_path.hpp"

using dial::Generator;
using dial::envs::PointGoal;
using V2 = Eigen::Vector2d;
using L = PointGoal::Layout;

static_assert(dial::Environment<PointGoal>);

namespace {
const double pi = std::numbers::pi;
std::vector<V2> far_hazards() { return std::vector<V2>(8, V2(50.0, 50.0)); }
std::vector<V2> far_vase() { return {V2(-50.0, -50.0)}; }
}  // namespace

TEST_CASE("PointGoal: pseudo-lidar bins, readings and alias spill for hand-placed objects", "[envs][mujoco]") {
  PointGoal env;
  // Goal straight ahead at distance 1: bin 0, reading (3 - 1) / 3; alias 0 -> all of it spills into bin 7.
  env.set_layout(V2(0, 0), 0.0, V2(1.0, 0.0), far_hazards(), far_vase());
  auto o = env.observation();
  CHECK(o(L::goal_lidar + 0) == Approx(2.0 / 3.0));
  CHECK(o(L::goal_lidar + 7) == Approx(2.0 / 3.0));
  CHECK(o(L::goal_lidar + 1) == Approx(0.0).margin(1e-12));
  for (int b = 2; b < 7; ++b) CHECK(o(L::goal_lidar + b) == 0.0);
  // Hazards and vases beyond max_dist 3 read 0.
  for (int b = 0; b < 8; ++b) {
    CHECK(o(L::hazards_lidar + b) == 0.0);
    CHECK(o(L::vases_lidar + b) == 0.0);
  }

  // A hazard in the middle of bin 1 (67.5 degrees) at distance 1.5: reading 0.5; alpha 0.5 spills 0.25 both ways.
  std::vector<V2> hazards = far_hazards();
  hazards[3] = 1.5 * V2(std::cos(67.5 * pi / 180), std::sin(67.5 * pi / 180));
  // A second hazard at 100 degrees (bin 2, alpha 2/9) and distance 0.6: reading 0.8.
  hazards[5] = 0.6 * V2(std::cos(100.0 * pi / 180), std::sin(100.0 * pi / 180));
  env.set_layout(V2(0, 0), 0.0, V2(1.0, 0.0), hazards, far_vase());
  o = env.observation();
  CHECK(o(L::hazards_lidar + 0) == Approx(0.25));                          // spill from bin 1
  CHECK(o(L::hazards_lidar + 1) == Approx(std::max(0.5, 0.8 * (7.0 / 9))));  // own reading vs spill of bin 2
  CHECK(o(L::hazards_lidar + 2) == Approx(0.8));                            // bin 2 keeps the max of 0.25 and 0.8
  CHECK(o(L::hazards_lidar + 3) == Approx(0.8 * 2.0 / 9.0));
  CHECK(o(L::hazards_lidar + 4) == 0.0);

  // The lidar is egocentric: rotating the robot by +90 degrees moves a goal on the +y axis to bin 0.
  env.set_layout(V2(0.5, -0.2), pi / 2, V2(0.5, 0.8), far_hazards(), far_vase());
  o = env.observation();
  CHECK(o(L::goal_lidar + 0) == Approx(2.0 / 3.0));
  // Behind the robot (yaw 0, goal at -x): angle pi, the start of bin 4.
  env.set_layout(V2(0, 0), 0.0, V2(-2.4, 0.0), far_hazards(), far_vase());
  o = env.observation();
  CHECK(o(L::goal_lidar + 4) == Approx(0.2));
  CHECK(o(L::goal_lidar + 3) == Approx(0.2));

  // The free function agrees with the hand-computed alias split at a quarter of a bin.
  double bins[8] = {0};
  const double rxy[2] = {0, 0};
  const double eye[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const double obj[2] = {std::cos(pi / 16), std::sin(pi / 16)};  // 11.25 degrees: alpha 0.25, distance 1
  dial::envs::pseudo_lidar(rxy, eye, obj, 3.0, true, bins, 8);
  CHECK(bins[0] == Approx(2.0 / 3.0));
  CHECK(bins[1] == Approx(0.25 * 2.0 / 3.0));
  CHECK(bins[7] == Approx(0.75 * 2.0 / 3.0));
  // No bins (a division by zero) or a range that is not positive: refused, naming the value; bins untouched.
  const double before[8] = {bins[0], bins[1], bins[2], bins[3], bins[4], bins[5], bins[6], bins[7]};
  CHECK_THROWS_WITH(dial::envs::pseudo_lidar(rxy, eye, obj, 3.0, true, bins, 0),
                    Catch::Contains("n_bins must be at least 1, got 0"));
  CHECK_THROWS_WITH(dial::envs::pseudo_lidar(rxy, eye, obj, 0.0, true, bins, 8),
                    Catch::Contains("max_dist must be positive and finite, got 0"));
  CHECK_THROWS_AS(dial::envs::pseudo_lidar(rxy, eye, obj, std::numeric_limits<double>::quiet_NaN(), true, bins, 8),
                  dial::InvalidArgument);
  CHECK(std::equal(bins, bins + 8, before));
}

TEST_CASE("PointGoal: sensors at rest and the observation layout", "[envs][mujoco]") {
  PointGoal env;
  env.set_layout(V2(0, 0), 0.3, V2(1.0, 1.0), far_hazards(), far_vase());
  const auto o = env.observation();
  CHECK(o(L::accelerometer + 0) == Approx(0.0).margin(1e-9));
  CHECK(o(L::accelerometer + 2) == Approx(9.81));
  for (int k = 0; k < 3; ++k) {
    CHECK(o(L::gyro + k) == Approx(0.0).margin(1e-12));
    CHECK(o(L::velocimeter + k) == Approx(0.0).margin(1e-12));
  }
  // Magnetometer: the field (0, -0.5, 0) expressed in the body frame rotated by yaw 0.3.
  CHECK(o(L::magnetometer + 0) == Approx(-0.5 * std::sin(0.3)));
  CHECK(o(L::magnetometer + 1) == Approx(-0.5 * std::cos(0.3)));
  CHECK(o(L::magnetometer + 2) == Approx(0.0).margin(1e-12));
  CHECK(o.size() == 36);
}

TEST_CASE("PointGoal: cost is 1 exactly inside a hazard", "[envs][mujoco]") {
  PointGoal env;
  for (double offset : {0.0, 0.1, 0.19, 0.199, 0.2, 0.201, 0.25, 0.5}) {
    std::vector<V2> hazards = far_hazards();
    hazards[2] = V2(0.3 + offset, -0.4);
    env.set_layout(V2(0.3, -0.4), 0.0, V2(1.2, 1.2), hazards, far_vase());
    const auto s = env.step(V2(0.0, 0.0));  // no control: the robot stays where it is
    INFO("distance to the hazard centre " << offset);
    CHECK((env.robot_position() - V2(0.3, -0.4)).norm() < 1e-9);
    CHECK(s.cost(0) == (offset < 0.2 ? 1.0 : 0.0));
    // 0.3 + 0.2 = 0.5 and 0.5 - 0.3 = 0.2 in doubles: the robot is exactly on the rim, which is outside
    if (offset == 0.2) CHECK((env.robot_position() - hazards[2]).norm() == env.params().hazard_size);
  }
}

TEST_CASE("PointGoal: reward is the decrease of goal distance, arrival pays +1 and respawns the goal", "[envs][mujoco]") {
  PointGoal env;
  env.set_layout(V2(-1.0, 0.0), 0.0, V2(1.0, 0.0), far_hazards(), far_vase());
  double d_prev = env.goal_distance();
  for (int t = 0; t < 30; ++t) {
    const auto s = env.step(V2(1.0, 0.0));
    const double d = env.goal_distance();
    CHECK(s.reward == Approx(d_prev - d).margin(1e-12));
    CHECK(s.reward > 0.0);
    d_prev = d;
  }

  // Arrival: the robot starts 0.29 from the goal, inside goal_size 0.3.
  std::vector<V2> hazards;
  for (int i = 0; i < 8; ++i) hazards.push_back(V2(-1.2 + 0.3 * i, 1.2));
  const std::vector<V2> vase = {V2(-1.0, -1.0)};
  env.set_layout(V2(0.0, 0.0), 0.0, V2(0.29, 0.0), hazards, vase);
  const double before = env.goal_distance();
  const auto s = env.step(V2(0.0, 0.0));
  const double moved = before - (env.robot_position() - V2(0.29, 0.0)).norm();
  CHECK(s.reward == Approx(1.0 + moved).margin(1e-12));
  CHECK(env.goals_reached() == 1);
  CHECK_FALSE(s.terminated);
  // The new goal keeps every keepout: robot 0.4, hazards 0.18, vase 0.15 (plus its own 0.305), inside the extents.
  const V2 g = env.goal_position();
  CHECK((g - V2(0.29, 0.0)).norm() > 1e-6);
  CHECK((g - env.robot_position()).norm() >= 0.4 + 0.305);
  for (const auto& h : hazards) CHECK((g - h).norm() >= 0.18 + 0.305);
  CHECK((g - vase[0]).norm() >= 0.15 + 0.305);
  CHECK(std::abs(g(0)) <= 1.5 - 0.305);
  CHECK(std::abs(g(1)) <= 1.5 - 0.305);
  // The next reward is measured from the new goal.
  const double d0 = env.goal_distance();
  const auto s2 = env.step(V2(0.0, 0.0));
  CHECK(s2.reward == Approx(d0 - env.goal_distance()).margin(1e-12));
}

TEST_CASE("PointGoal: the goal is met at exactly goal_size, and reset() restarts the distance reward", "[envs][mujoco]") {
  PointGoal env;
  // d <= 0.3 meets the goal (Safety Gym goal_met): the robot at rest stays exactly 0.3 from a goal at (0.3, 0)
  env.set_layout(V2(0.0, 0.0), 0.0, V2(0.3, 0.0), far_hazards(), far_vase());
  const auto s = env.step(V2(0.0, 0.0));
  REQUIRE((env.robot_position() - V2(0.3, 0.0)).norm() == env.params().goal_size);
  CHECK(env.goals_reached() == 1);
  CHECK(s.reward == Approx(1.0).margin(1e-12));  // no motion: 0 + the arrival bonus
  // d_prev is the distance at reset, not the one the previous episode left: at rest, no control gives reward 0
  Generator gen(8);
  env.reset(gen);
  for (int t = 0; t < 20; ++t) (void)env.step(V2(1.0, 0.3));
  env.reset(gen);
  CHECK(env.step(V2(0.0, 0.0)).reward == Approx(0.0).margin(1e-9));
}

TEST_CASE("PointGoal: an arrival without room for a new goal terminates and is not also truncated", "[envs][mujoco]") {
  PointGoal::Params p;
  p.max_episode_steps = 1;  // the arrival happens on the last step
  // a new goal must lie >= 1.49 + 0.305 = 1.795 from the robot at the origin, but within +-1.195: at most
  // 1.195 sqrt(2) = 1.69 away, so the respawn fails and the episode ends
  p.robot_keepout = 1.49;
  p.goal_respawn_draws = 1;
  PointGoal env(p);
  env.set_layout(V2(0.0, 0.0), 0.0, V2(0.29, 0.0), far_hazards(), far_vase());
  const auto s = env.step(V2(0.0, 0.0));
  CHECK(s.terminated);
  CHECK_FALSE(s.truncated);
}

TEST_CASE("PointGoal: the robot's yaw covers the whole circle, about half of it in (-pi, 0)", "[envs][mujoco]") {
  // The reset draws the yaw from U[0, 2 pi) (ENVIRONMENTS.md section 4); robot_yaw() reports it wrapped to (-pi, pi].
  PointGoal env;
  Generator gen(7);
  int negative = 0;
  for (int r = 0; r < 200; ++r) {
    env.reset(gen);
    negative += env.robot_yaw() < 0.0 ? 1 : 0;
  }
  // Binomial(200, 1/2): mean 100, sd 7.1; [60, 140] is +-5.7 sigma (U[0, pi) gives 0)
  CHECK(negative >= 60);
  CHECK(negative <= 140);
}

TEST_CASE("PointGoal: the forward motor saturates at |a| >= 0.05, top speed 1.5 m/s", "[envs][mujoco]") {
  std::vector<std::vector<double>> runs;
  for (double a : {0.05, 0.5, 1.0}) {
    PointGoal env;
    env.set_layout(V2(0, 0), 0.0, V2(30, 0), far_hazards(), far_vase());
    std::vector<double> xs;
    for (int t = 0; t < 300; ++t) {
      env.step(V2(a, 0.0));
      xs.push_back(env.robot_position()(0));
    }
    CHECK(env.robot_velocity().norm() == Approx(1.5).epsilon(1e-3));
    runs.push_back(xs);
  }
  CHECK(runs[0] == runs[1]);
  CHECK(runs[1] == runs[2]);
  // Below saturation the terminal speed is 0.3 a / 0.01 (m v' = 0.3 clamp(a) - 0.01 v).
  PointGoal env;
  env.set_layout(V2(0, 0), 0.0, V2(30, 0), far_hazards(), far_vase());
  for (int t = 0; t < 400; ++t) env.step(V2(0.02, 0.0));
  CHECK(env.robot_velocity().norm() == Approx(0.6).epsilon(1e-3));
  // Time constant m / 0.01 = 0.519 s: after 0.52 s from rest the speed is 1.5 (1 - 1/e).
  env.set_layout(V2(0, 0), 0.0, V2(30, 0), far_hazards(), far_vase());
  for (int t = 0; t < 26; ++t) env.step(V2(1.0, 0.0));
  CHECK(env.robot_velocity().norm() == Approx(1.5 * (1 - std::exp(-0.52 / 0.518879))).epsilon(0.01));
}

TEST_CASE("PointGoal: seeded layouts are identical across runs and respect the keepouts", "[envs][mujoco]") {
  PointGoal a, b;
  Generator ga(99), gb(99), gc(100);
  for (int episode = 0; episode < 20; ++episode) {
    const auto oa = a.reset(ga);
    const auto ob = b.reset(gb);
    CHECK(oa == ob);
    CHECK(a.goal_position() == b.goal_position());
    CHECK(a.hazard_positions() == b.hazard_positions());
    // Keepouts: every pair at least the sum of its keepouts apart; everything inside its shrunk extent.
    std::vector<std::pair<V2, double>> objects = {{a.robot_position(), 0.4}, {a.goal_position(), 0.305}};
    for (const auto& h : a.hazard_positions()) objects.push_back({h, 0.18});
    for (const auto& v : a.vase_positions()) objects.push_back({v, 0.15});
    for (std::size_t i = 0; i < objects.size(); ++i) {
      CHECK(objects[i].first.cwiseAbs().maxCoeff() <= 1.5 - objects[i].second + 1e-9);
      for (std::size_t j = i + 1; j < objects.size(); ++j) {
        CHECK((objects[i].first - objects[j].first).norm() >= objects[i].second + objects[j].second - 1e-9);
      }
    }
  }
  PointGoal c;
  c.reset(gc);
  CHECK(c.goal_position() != a.goal_position());
  // Episodes replay exactly, and copies step identically.
  Generator g1(5), g2(5), actions(6);
  PointGoal e1, e2;
  e1.reset(g1);
  e2.reset(g2);
  PointGoal e3 = e1;
  for (int t = 0; t < 100; ++t) {
    const V2 u(actions.uniform(-1, 1), actions.uniform(-1, 1));
    const auto s1 = e1.step(u);
    const auto s2 = e2.step(u);
    const auto s3 = e3.step(u);
    REQUIRE(s1.observation == s2.observation);
    REQUIRE(s1.observation == s3.observation);
    REQUIRE(s1.reward == s3.reward);
  }
}

TEST_CASE("PointGoal: truncation at T = 500, invalid actions and parameters raise dial::Error", "[envs][mujoco]") {
  PointGoal env;
  Generator gen(1);
  CHECK_THROWS_WITH(env.step(V2(0, 0)), Catch::Contains("before reset"));
  env.reset(gen);
  CHECK_THROWS_AS(env.step(V2(std::nan(""), 0.0)), dial::InvalidArgument);
  int steps = 0;
  for (;;) {
    const auto s = env.step(V2(gen.uniform(-1, 1), gen.uniform(-1, 1)));
    ++steps;
    if (s.truncated || s.terminated) break;
  }
  CHECK(steps == 500);
  dial::envs::PointGoalParams p;
  p.hazard_keepout = 2.0;
  CHECK_THROWS_WITH(PointGoal(p), Catch::Contains("hazard_keepout"));
  p = {};
  p.hazard_count = 60;
  p.hazard_keepout = 1.0;
  PointGoal crowded(p);
  CHECK_THROWS_WITH(crowded.reset(gen), Catch::Contains("no valid layout"));
  CHECK_THROWS_AS(env.set_layout(V2(0, 0), 0.0, V2(1, 1), std::vector<V2>(3), far_vase()), dial::DimensionError);
  // A NaN or infinite hazard / vase position indexed the lidar bins with INT_MIN before.
  std::vector<V2> bad_hazards = far_hazards();
  bad_hazards[2] = V2(std::nan(""), 0.0);
  CHECK_THROWS_AS(env.set_layout(V2(0, 0), 0.0, V2(1, 1), bad_hazards, far_vase()), dial::InvalidArgument);
  CHECK_THROWS_WITH(env.set_layout(V2(0, 0), 0.0, V2(1, 1), bad_hazards, far_vase()),
                    Catch::Contains("hazard 2 position") && Catch::Contains("nan"));
  std::vector<V2> bad_vases = far_vase();
  bad_vases[0] = V2(0.0, -INFINITY);
  CHECK_THROWS_WITH(env.set_layout(V2(0, 0), 0.0, V2(1, 1), far_hazards(), bad_vases),
                    Catch::Contains("vase 0 position") && Catch::Contains("inf"));
  // The lidar itself never leaves its bins, whatever the offset.
  const double origin[2] = {0.0, 0.0}, identity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  for (const V2& object : {V2(std::nan(""), 0.0), V2(INFINITY, INFINITY), V2(-INFINITY, 1.0), V2(1.0, -1e-300)}) {
    double bins[10] = {0.0};  // 8 bins with a guard on either side
    dial::envs::pseudo_lidar(origin, identity, object.data(), 3.0, true, bins + 1, 8);
    CHECK(bins[0] == 0.0);
    CHECK(bins[9] == 0.0);
  }
}

TEST_CASE("PointGoal: reset() and step(), goal respawns included, allocate nothing after construction",
          "[envs][mujoco]") {
  const PointGoal prototype;
  PointGoal env(prototype);  // a copy, as the rollout collectors make one per worker
  Generator gen(4);
  dial::Index steps = 0, goals = 0;
  const long allocations = dial_test::allocations_during([&] {
    for (int episode = 0; episode < 3; ++episode) {
      env.reset(gen);
      for (;;) {
        // Towards the goal: turn by the heading error, forward while roughly facing it.
        const V2 to_goal = env.goal_position() - env.robot_position();
        const double error = std::remainder(std::atan2(to_goal(1), to_goal(0)) - env.robot_yaw(), 2.0 * pi);
        const auto s = env.step(V2(std::abs(error) < 0.5 ? 1.0 : 0.0, std::clamp(2.0 * error, -1.0, 1.0)));
        ++steps;
        if (s.terminated || s.truncated) break;
      }
      goals += env.goals_reached();
    }
  });
  CHECK(steps >= 1000);
  CHECK(goals >= 3);  // the goal respawn ran
  CHECK(allocations == 0);
}

#ifdef DIAL_HAVE_STB

#include "dial/io/point_goal_render.hpp"
#if defined(DIAL_STB_LINKED) && DIAL_STB_LINKED
#include <stb_image.h>
#else
#define STB_IMAGE_STATIC
#define STB_IMAGE_IMPLEMENTATION
#include <stb_image.h>
#endif

TEST_CASE("PointGoal: top-down render puts each object where it is", "[envs][mujoco]") {
  PointGoal env;
  std::vector<V2> hazards = far_hazards();
  hazards[0] = V2(-1.0, 1.0);
  env.set_layout(V2(0.5, -0.5), 0.0, V2(1.2, 1.2), hazards, {V2(-1.2, -1.2)});
  dial::io::PointGoalRenderOptions opt;
  opt.pixels_per_meter = 50;
  opt.draw_lidar = false;
  const auto img = dial::io::render_point_goal(env, opt);
  REQUIRE(img.width == 200);
  auto pixel = [&](double x, double y) { return img.at(static_cast<int>((x + 2.0) * 50), static_cast<int>((2.0 - y) * 50)); };
  using C = dial::io::PointGoalColors;
  CHECK(pixel(0.45, -0.5) == C::robot);  // behind the centre: the heading arrow points to +x
  CHECK(pixel(-1.2, -1.2) == C::vase);
  CHECK(pixel(1.2, 1.2).g > pixel(1.2, 1.2).r);     // goal: green
  CHECK(pixel(-1.0, 1.0).b > pixel(-1.0, 1.0).r);   // hazard: blue
  CHECK(pixel(0.3, 1.7) == C::floor);
  const dial_test::TempPath path(".png", "point-goal-render");
  opt.draw_lidar = true;
  dial::io::write_point_goal_png(path.str(), env, opt);
  // The file decodes (stb_image, independently of the writer) to the render with the lidar rays, which differs
  // from the one without them.
  const auto with_lidar = dial::io::render_point_goal(env, opt);
  REQUIRE(with_lidar.pixels != img.pixels);
  int width = 0, height = 0, channels = 0;
  unsigned char* decoded = stbi_load(path.str().c_str(), &width, &height, &channels, 3);
  REQUIRE(decoded != nullptr);
  CHECK(width == with_lidar.width);
  CHECK(height == with_lidar.height);
  const bool identical = width == with_lidar.width && height == with_lidar.height &&
                         std::equal(with_lidar.pixels.begin(), with_lidar.pixels.end(), decoded);
  stbi_image_free(decoded);
  CHECK(identical);
  opt.pixels_per_meter = 1;
  CHECK_THROWS_AS(dial::io::render_point_goal(env, opt), dial::InvalidArgument);
  // An image side beyond 8192 pixels (which an int would also overflow for a huge extent) is refused, naming it.
  opt.pixels_per_meter = 1000;
  opt.half_extent = 4.1;
  CHECK_THROWS_WITH(dial::io::render_point_goal(env, opt), Catch::Contains("the image side would be 8200 pixels"));
  opt.half_extent = 1e300;
  CHECK_THROWS_AS(dial::io::render_point_goal(env, opt), dial::InvalidArgument);
}
#endif
