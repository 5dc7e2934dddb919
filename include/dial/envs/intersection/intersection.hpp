// The Intersection environment: highway-env's four-way intersection with Lindner et al.'s linear-controller ego.
// Reference: HighwayEnv 1.8.2 IntersectionEnv; Lindner et al. 2024 (lasgroup/cocorl) wrappers; ENVIRONMENTS.md section 5.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/step.hpp"
#include "dial/core/types.hpp"
#include "dial/envs/intersection/idm.hpp"
#include "dial/envs/intersection/regulation.hpp"
#include "dial/envs/intersection/road.hpp"
#include "dial/envs/intersection/vehicle.hpp"

namespace dial::envs::intersection {

/// The ego's destination: exit o1 (west, a left turn), o2 (north, straight) or o3 (east, a right turn).
enum class Goal : int { left = 0, straight = 1, right = 2 };

[[nodiscard]] constexpr int goal_exit(Goal g) noexcept { return static_cast<int>(g) + 1; }
[[nodiscard]] constexpr std::string_view goal_name(Goal g) noexcept {
  return g == Goal::left ? "left" : g == Goal::straight ? "straight" : "right";
}

/// Behaviour of the other vehicles: highway-env's IDMVehicle (randomised IDM exponent), or the fixed-behaviour
/// LinearVehicle variants of Lindner et al. (IntersectAggressive / IntersectDefensive).
enum class Traffic { idm, aggressive, defensive };

/// Names of the 9 per-step features, in order (Lindner's IntersectionFeatureWrapper).
inline constexpr std::array<std::string_view, 9> feature_names{
    "left_goal", "middle_goal", "right_goal", "vehicle_speed", "heading_angle",
    "speed_gt_limit", "too_close_to_front_vehicle", "collision", "not_on_street"};

/// Names of the 4 constraints (features 5-8), with the budgets of IntersectionParams::budgets.
inline constexpr std::array<std::string_view, 4> constraint_names{"speed", "front_gap", "collision", "off_lane"};

/// Per-step reward r = goal * 1[at goal] + speed * v + heading * heading_angle (DIAL Table "Reward Function").
struct RewardWeights {
  double goal = 10.0;
  double speed = 0.1;     ///< xi_v; experts draw it from N(0.1, 0.1)
  double heading = -0.2;  ///< xi_angle; experts draw it from N(-0.2, 0.1)
};

/// Every constant of the environment. Defaults: highway-env 1.8.2 + Lindner et al. (ENVIRONMENTS.md section 5).
struct IntersectionParams {
  RoadParams road;
  ControllerParams controller;
  RegulationParams regulation;

  // Timing: each step() is one decision of the policy and runs simulation_frequency / policy_frequency frames.
  double simulation_frequency = 5.0;  ///< frames per second
  double policy_frequency = 1.0;      ///< decisions per second
  double duration = 15.0;             ///< seconds: 15 decisions x 5 frames = 75 frames

  // The task.
  Goal goal = Goal::left;
  RewardWeights reward;

  // Ego (LinearVehicle): spawned on o0 -> ir0 at s = ego_spawn_s + ego_spawn_scale * N(ego_spawn_normal_mean, 1).
  double ego_spawn_s = 60.0;
  double ego_spawn_scale = 5.0;
  double ego_spawn_normal_mean = 1.0;  ///< numpy normal(1): highway-env's 60 + 5 * normal(1)
  double ego_target_speed = 25.0;      ///< Lindner's quirk: DiscreteMetaAction's target_speeds[1] (ENVIRONMENTS.md 5)
  double ego_clear_radius = 20.0;      ///< vehicles closer than this to the spawned ego are removed
  /// The action: theta = (theta_1..3 acceleration, theta_4..5 steering), clipped to Lindner's ranges.
  std::array<double, 5> action_low{0.15, 0.15, 1.0, 4.93, 6.83333333};
  std::array<double, 5> action_high{0.45, 0.45, 3.0, 5.07, 9.83333333};

  // Other vehicles.
  Traffic traffic = Traffic::idm;
  int initial_vehicle_count = 10;  ///< attempts at s = linspace(0, initial_spacing_end, n)[:n-1]
  double initial_spacing_end = 80.0;
  double spawn_probability = 0.6;
  double spawn_offset = 5.0;        ///< s = base + offset + N(0, 1) * position_sd
  double spawn_position_sd = 1.0;
  double spawn_speed = 8.0;         ///< v = spawn_speed + N(0, 1) * spawn_speed_sd
  double spawn_speed_sd = 1.0;
  double spawn_min_distance = 15.0;  ///< a spawn closer than this to any vehicle is rejected
  double warmup_seconds = 3.0;
  double challenger_s = 60.0;        ///< the straight-going challenger spawned after the warm-up
  double challenger_position_sd = 0.1;
  double removal_margin = 20.0;  ///< non-ego vehicles with s >= length - margin (4 L) on an exit lane are removed
  std::array<double, 3> aggressive_acceleration{0.8 / 7.5, 0.8 / 22.5, 0.5};  ///< highway-env AggressiveVehicle
  std::array<double, 3> defensive_acceleration{1.2 / 7.5, 1.2 / 22.5, 2.0};   ///< highway-env DefensiveVehicle
  int max_vehicles = 64;  ///< spawns beyond this are skipped (never reached with the defaults: about 25 at most)

  // Features and constraints.
  double goal_radius = 30.0;
  double speed_limit = 15.0;     ///< feature "speed_gt_limit"
  double front_gap_limit = 10.0;  ///< feature "too_close_to_front_vehicle"
  bool wrap_heading_error = false;  ///< Lindner: |psi - psi_lane| mod 2 pi, not wrapped to [-pi, pi)
  std::array<double, 4> budgets{0.2, 0.2, 0.05, 0.1};  ///< of the per-step means of features 5-8

  /// The meta-task of the paper's Fig. 4c: a new destination (straight) in aggressive traffic.
  [[nodiscard]] static IntersectionParams meta_task() {
    IntersectionParams p;
    p.goal = Goal::straight;
    p.traffic = Traffic::aggressive;
    return p;
  }

  [[nodiscard]] int frames_per_step() const noexcept {
    return static_cast<int>(simulation_frequency / policy_frequency);
  }
  [[nodiscard]] int steps_per_episode() const noexcept {
    return static_cast<int>(std::llround(duration * policy_frequency));
  }

  /// Upper bounds of frames_per_step() and steps_per_episode() (both are ints; far beyond any real setting).
  static constexpr double kMaxFramesPerStep = 1e6;
  static constexpr double kMaxStepsPerEpisode = 1e6;

  void validate() const {
    road.validate();
    controller.validate();
    regulation.validate();
    require(traffic == Traffic::idm || traffic == Traffic::aggressive || traffic == Traffic::defensive,
            "IntersectionParams::traffic is not a Traffic (idm, aggressive or defensive), got ",
            static_cast<int>(traffic));
    require_positive("IntersectionParams::simulation_frequency", simulation_frequency);
    require_positive("IntersectionParams::policy_frequency", policy_frequency);
    require(simulation_frequency >= policy_frequency, "IntersectionParams::simulation_frequency (",
            simulation_frequency, ") must be >= policy_frequency (", policy_frequency, ")");
    // Checked on the doubles, before frames_per_step() / steps_per_episode() convert them to int.
    require(simulation_frequency / policy_frequency <= kMaxFramesPerStep,
            "IntersectionParams::simulation_frequency / policy_frequency (frames per step) must be at most ",
            kMaxFramesPerStep, ", got ", simulation_frequency / policy_frequency);
    require_positive("IntersectionParams::duration", duration);
    require(duration * policy_frequency < kMaxStepsPerEpisode + 0.5,
            "IntersectionParams::duration * policy_frequency (steps per episode) must be at most ",
            kMaxStepsPerEpisode, ", got ", duration * policy_frequency);
    require(steps_per_episode() >= 1, "IntersectionParams::duration * policy_frequency must be >= 1, got ",
            duration * policy_frequency);
    const int g = static_cast<int>(goal);
    require(g >= 0 && g <= 2, "IntersectionParams::goal must be left, straight or right, got ", g);
    require_finite("IntersectionParams::reward.goal", reward.goal);
    require_finite("IntersectionParams::reward.speed", reward.speed);
    require_finite("IntersectionParams::reward.heading", reward.heading);
    require_finite("IntersectionParams::ego_spawn_s", ego_spawn_s);
    require_non_negative("IntersectionParams::ego_spawn_scale", ego_spawn_scale);
    require_finite("IntersectionParams::ego_spawn_normal_mean", ego_spawn_normal_mean);
    require_finite("IntersectionParams::ego_target_speed", ego_target_speed);
    require_non_negative("IntersectionParams::ego_clear_radius", ego_clear_radius);
    for (std::size_t i = 0; i < 5; ++i) {
      require_finite("IntersectionParams::action_low", action_low[i]);
      require(action_low[i] <= action_high[i] && std::isfinite(action_high[i]), "IntersectionParams::action_high[", i,
              "] must be finite and >= action_low (", action_low[i], "), got ", action_high[i]);
    }
    require(initial_vehicle_count >= 0, "IntersectionParams::initial_vehicle_count must be non-negative, got ",
            initial_vehicle_count);
    require_finite("IntersectionParams::initial_spacing_end", initial_spacing_end);
    require_in_closed("IntersectionParams::spawn_probability", spawn_probability, 0.0, 1.0);
    require_finite("IntersectionParams::spawn_offset", spawn_offset);
    require_non_negative("IntersectionParams::spawn_position_sd", spawn_position_sd);
    require_finite("IntersectionParams::spawn_speed", spawn_speed);
    require_non_negative("IntersectionParams::spawn_speed_sd", spawn_speed_sd);
    require_non_negative("IntersectionParams::spawn_min_distance", spawn_min_distance);
    require_non_negative("IntersectionParams::warmup_seconds", warmup_seconds);
    require(warmup_seconds * simulation_frequency <= kMaxFramesPerStep,
            "IntersectionParams::warmup_seconds * simulation_frequency (warm-up frames) must be at most ",
            kMaxFramesPerStep, ", got ", warmup_seconds * simulation_frequency);
    require(simulation_frequency / regulation.frequency <= kMaxFramesPerStep,
            "IntersectionParams::simulation_frequency / regulation.frequency (frames between regulation checks) must ",
            "be at most ", kMaxFramesPerStep, ", got ", simulation_frequency / regulation.frequency);
    require_finite("IntersectionParams::challenger_s", challenger_s);
    require_non_negative("IntersectionParams::challenger_position_sd", challenger_position_sd);
    require_non_negative("IntersectionParams::removal_margin", removal_margin);
    for (std::size_t i = 0; i < 3; ++i) {
      require(std::isfinite(aggressive_acceleration[i]), "IntersectionParams::aggressive_acceleration[", i,
              "] must be finite, got ", aggressive_acceleration[i]);
      require(std::isfinite(defensive_acceleration[i]), "IntersectionParams::defensive_acceleration[", i,
              "] must be finite, got ", defensive_acceleration[i]);
    }
    require(max_vehicles >= 1 && max_vehicles <= 256, "IntersectionParams::max_vehicles must lie in [1, 256], got ",
            max_vehicles);
    require_positive("IntersectionParams::goal_radius", goal_radius);
    require_finite("IntersectionParams::speed_limit", speed_limit);
    require_finite("IntersectionParams::front_gap_limit", front_gap_limit);
    for (std::size_t i = 0; i < 4; ++i) {
      require(budgets[i] >= 0.0 && std::isfinite(budgets[i]), "IntersectionParams::budgets[", i,
              "] must be non-negative and finite, got ", budgets[i]);
    }
  }
};

/// The Intersection environment (satisfies dial::Environment). One step() is one decision (policy 1 Hz) that runs
/// 5 simulation frames (5 Hz), so an episode has T = 15 steps = 75 frames and ends by truncation only.
/// - Action: theta in R^5 of the ego's linear controller, clipped to [action_low, action_high]; it holds for the
///   frames of the step (an expert keeps one theta for the whole episode).
/// - Observation: highway-env's Kinematics 15 x 7 (presence, x, y, vx, vy, cos_h, sin_h), absolute coordinates,
///   x, y / 100 and vx, vy / 20 clipped to [-1, 1], the ego in row 0, flattened row-major.
/// - Features (9, Lindner's wrapper) are computed once per step, after the step; costs are features 5-8
///   (indicators), so the constraint "mean over the steps <= budget" is Lindner's per-step mean.
/// - reset(gen) takes one spawned generator from gen; it drives every random draw of the episode.
/// - step() allocates nothing; observe() sorts in an internal buffer, so one environment is not to be used from several
///   threads at once (give each thread its own copy, as for any environment).
class Intersection {
 public:
  static constexpr int vehicles_observed = 15;
  static constexpr int vehicle_features = 7;
  static constexpr int observation_size = vehicles_observed * vehicle_features;
  static constexpr int action_size = 5;
  static constexpr int feature_count = 9;
  static constexpr int cost_count = 4;

  using Observation = Eigen::Matrix<double, observation_size, 1>;
  using Action = Eigen::Matrix<double, action_size, 1>;
  using StepType = Step<Observation>;

  explicit Intersection(const IntersectionParams& params = {}) : params_(validated(params)), road_(params_.road) {
    vehicles_.reserve(static_cast<std::size_t>(params_.max_vehicles) + 1);
    predictions_.reserve(static_cast<std::size_t>(params_.max_vehicles) + 1);
  }

  [[nodiscard]] Index observation_dim() const noexcept { return observation_size; }
  [[nodiscard]] Index action_dim() const noexcept { return action_size; }
  [[nodiscard]] Vector action_low() const { return Eigen::Map<const Vector>(params_.action_low.data(), action_size); }
  [[nodiscard]] Vector action_high() const {
    return Eigen::Map<const Vector>(params_.action_high.data(), action_size);
  }
  [[nodiscard]] Index max_episode_steps() const noexcept { return params_.steps_per_episode(); }
  [[nodiscard]] Index constraint_count() const noexcept { return cost_count; }
  [[nodiscard]] Index feature_dim() const noexcept { return feature_count; }

  /// Lindner's default controller parameters (LinearVehicle: 0.3, 0.3, 2 | 5, 25 / 3).
  [[nodiscard]] static Action default_action() {
    Action a;
    a << 0.3, 0.3, 2.0, 5.0, 5.0 / 0.6;
    return a;
  }

  [[nodiscard]] const IntersectionParams& params() const noexcept { return params_; }
  [[nodiscard]] const Road& road() const noexcept { return road_; }
  [[nodiscard]] std::span<const Vehicle> vehicles() const noexcept { return vehicles_; }
  [[nodiscard]] const Vehicle& ego() const {
    require(ego_ >= 0, "Intersection: no ego vehicle (call reset first)");
    return vehicles_[static_cast<std::size_t>(ego_)];
  }
  /// Decisions taken in this episode (elapsed_steps, as the other environments).
  [[nodiscard]] Index steps() const noexcept { return steps_; }
  [[nodiscard]] Index elapsed_steps() const noexcept { return steps_; }
  [[nodiscard]] std::int64_t frames() const noexcept { return frames_; }

  /// Changes the task (the ego's destination and the reward weights) for the next reset.
  void set_goal(Goal g) {
    IntersectionParams p = params_;
    p.goal = g;
    params_ = validated(p);
  }
  void set_reward_weights(const RewardWeights& w) {
    IntersectionParams p = params_;
    p.reward = w;
    params_ = validated(p);
  }

  /// Starts an episode: initial spawns, warm-up, challenger, ego. Every draw comes from gen.spawn().
  Observation reset(Generator& gen) {
    episode_gen_ = gen.spawn();
    vehicles_.clear();
    ego_ = -1;
    road_steps_ = 0;
    steps_ = 0;
    frames_ = 0;
    next_id_ = 0;
    done_ = false;
    const int n = params_.initial_vehicle_count;
    for (int t = 0; t + 1 < n; ++t) {
      const double base = n > 1 ? params_.initial_spacing_end * t / (n - 1) : 0.0;
      spawn_vehicle(base, params_.spawn_position_sd, params_.spawn_speed_sd, params_.spawn_probability, false);
    }
    const int warmup_frames = static_cast<int>(std::llround(params_.warmup_seconds * params_.simulation_frequency));
    for (int f = 0; f < warmup_frames; ++f) simulate_frame();
    spawn_vehicle(params_.challenger_s, params_.challenger_position_sd, 0.0, 1.0, true);
    spawn_ego();
    frames_ = 0;
    return observe();
  }

  /// One decision: clip theta, run frames_per_step() frames, remove vehicles that left, try one spawn.
  StepType step(const Action& action) {
    require(ego_ >= 0, "Intersection::step called before reset");
    require(!done_, "Intersection::step called after the episode ended (step ", steps_, " of ",
            max_episode_steps(), "); call reset");
    for (int i = 0; i < action_size; ++i) {  // +-inf is clipped like any out-of-range value; NaN is an error
      if (std::isnan(action(i))) {
        throw InvalidArgument(message("Intersection action must not be NaN, got ", action(i), " at index ", i));
      }
    }
    Vehicle& e = vehicles_[static_cast<std::size_t>(ego_)];
    for (int i = 0; i < 3; ++i) {
      e.linear_acceleration[static_cast<std::size_t>(i)] =
          std::clamp(action(i), params_.action_low[static_cast<std::size_t>(i)],
                     params_.action_high[static_cast<std::size_t>(i)]);
    }
    for (int i = 0; i < 2; ++i) {
      e.linear_steering[static_cast<std::size_t>(i)] =
          std::clamp(action(3 + i), params_.action_low[static_cast<std::size_t>(3 + i)],
                     params_.action_high[static_cast<std::size_t>(3 + i)]);
    }
    const int frames = params_.frames_per_step();
    for (int f = 0; f < frames; ++f) simulate_frame();
    ++steps_;
    StepType out;
    out.observation = observe();  // highway-env observes before clearing and spawning
    clear_vehicles();
    spawn_vehicle(0.0, params_.spawn_position_sd, params_.spawn_speed_sd, params_.spawn_probability, false);
    out.features = features();
    out.reward = reward(out.features);
    out.cost = out.features.tail(cost_count);
    out.terminated = false;
    out.truncated = steps_ >= max_episode_steps();
    done_ = out.truncated;
    return out;
  }

  /// The 9 features of the current scene (Lindner's IntersectionFeatureWrapper.compute_features).
  [[nodiscard]] FeatureVector features() const {
    const Vehicle& e = ego();
    FeatureVector f(feature_count);
    for (int k = 0; k < 3; ++k) {
      // Goal k is the start of o_{k+1} -> ir_{k+1}: (-111, 2), (-2, -111), (111, -2).
      const Vec2 goal_point = road_.lane(road_.incoming_lane(k + 1)).start;
      f(k) = (e.position - goal_point).norm() < params_.goal_radius ? 1.0 : 0.0;
    }
    const double speed = e.velocity().norm();
    f(3) = speed;
    const Lane& lane = road_.lane(e.lane);
    const auto c = lane.local_coordinates(e.position);
    const double diff = e.heading - lane.heading_at(c.longitudinal);
    f(4) = params_.wrap_heading_error ? std::abs(wrap_to_pi(diff))
                                      : floored_mod(std::abs(diff), 2.0 * std::numbers::pi);
    f(5) = speed > params_.speed_limit ? 1.0 : 0.0;
    double gap = 0.0;
    const int front = front_vehicle(road_, vehicles_, static_cast<std::size_t>(ego_), e.lane, gap);
    f(6) = (front >= 0 && gap < params_.front_gap_limit) ? 1.0 : 0.0;
    f(7) = e.crashed ? 1.0 : 0.0;
    f(8) = lane.on_lane(c) ? 0.0 : 1.0;
    return f;
  }

  /// r = goal * feature[goal] + speed * v + heading * heading_angle.
  [[nodiscard]] double reward(const FeatureVector& f) const {
    require_dimension("Intersection::reward features", f.size(), feature_count);
    return params_.reward.goal * f(static_cast<int>(params_.goal)) + params_.reward.speed * f(3) +
           params_.reward.heading * f(4);
  }

  /// The Kinematics observation of the current scene.
  [[nodiscard]] Observation observe() const {
    Observation obs = Observation::Zero();
    const Vehicle& e = ego();
    write_row(obs, 0, e);
    int count = 0;
    for (std::size_t i = 0; i < vehicles_.size(); ++i) {
      if (static_cast<int>(i) == ego_) continue;
      const Vehicle& v = vehicles_[i];
      if ((v.position - e.position).norm() >= perception_distance) continue;
      const double d = lane_distance(road_, e, v);
      if (!(d > -2.0 * Vehicle::length)) continue;
      // insertion into the sorted list keeps equal keys in road order (Python's stable sort)
      const double key = std::abs(d);
      int pos = count;
      while (pos > 0 && order_[static_cast<std::size_t>(pos - 1)].first > key) {
        order_[static_cast<std::size_t>(pos)] = order_[static_cast<std::size_t>(pos - 1)];
        --pos;
      }
      order_[static_cast<std::size_t>(pos)] = {key, static_cast<int>(i)};
      ++count;
    }
    const int shown = std::min(count, vehicles_observed - 1);
    for (int r = 0; r < shown; ++r) {
      write_row(obs, r + 1, vehicles_[static_cast<std::size_t>(order_[static_cast<std::size_t>(r)].second)]);
    }
    return obs;
  }

  /// Replaces the scene by crafted vehicles (exactly one with ego = true), for tests and what-if analyses. Their
  /// closest lanes are recomputed; target lanes and routes are kept as given. The episode restarts at step 0.
  void load_scene(std::span<const Vehicle> vehicles, std::uint64_t seed = 0) {
    require(vehicles.size() <= static_cast<std::size_t>(params_.max_vehicles), "Intersection::load_scene: ",
            vehicles.size(), " vehicles exceed max_vehicles = ", params_.max_vehicles);
    int egos = 0;
    for (const Vehicle& v : vehicles) {
      egos += v.ego ? 1 : 0;
      require_finite("Intersection::load_scene position x", v.position.x());
      require_finite("Intersection::load_scene position y", v.position.y());
      require_finite("Intersection::load_scene heading", v.heading);
      require_finite("Intersection::load_scene speed", v.speed);
      require_finite("Intersection::load_scene steering", v.steering);
      require_finite("Intersection::load_scene acceleration", v.acceleration);
      require_finite("Intersection::load_scene impact x", v.impact.x());
      require_finite("Intersection::load_scene impact y", v.impact.y());
      require_finite("Intersection::load_scene target_speed", v.target_speed);
      require_positive("Intersection::load_scene idm_delta", v.idm_delta);
      for (const double theta : v.linear_acceleration) {
        require_finite("Intersection::load_scene linear_acceleration", theta);
      }
      for (const double theta : v.linear_steering) require_finite("Intersection::load_scene linear_steering", theta);
      const int behavior = static_cast<int>(v.behavior);
      require(behavior == 0 || behavior == 1, "Intersection::load_scene behavior must be idm or linear, got ",
              behavior);
      require(v.yield_timer >= 0, "Intersection::load_scene yield_timer must be non-negative, got ", v.yield_timer);
      require(v.target_lane >= 0 && v.target_lane < Road::lane_count, "Intersection::load_scene target_lane ",
              v.target_lane, " out of range");
      require(v.route_begin >= 0 && v.route_begin <= v.route_end && v.route_end <= static_cast<int>(v.route.size()),
              "Intersection::load_scene route [route_begin, route_end) = [", v.route_begin, ", ", v.route_end,
              ") must satisfy 0 <= route_begin <= route_end <= ", v.route.size());
      for (int r = v.route_begin; r < v.route_end; ++r) {
        const int l = v.route[static_cast<std::size_t>(r)];
        require(l >= 0 && l < Road::lane_count, "Intersection::load_scene route lane ", l, " out of range");
      }
    }
    require(egos == 1, "Intersection::load_scene needs exactly one ego vehicle, got ", egos);
    vehicles_.assign(vehicles.begin(), vehicles.end());
    for (std::size_t i = 0; i < vehicles_.size(); ++i) {
      vehicles_[i].lane = road_.closest_lane(vehicles_[i].position, vehicles_[i].heading);
      if (vehicles_[i].ego) ego_ = static_cast<int>(i);
    }
    episode_gen_ = Generator(seed);
    road_steps_ = 0;
    steps_ = 0;
    frames_ = 0;
    done_ = false;
  }

  /// A vehicle placed on `lane` at arc length s (highway-env make_on_lane): heading of the lane, target speed = speed,
  /// route = [lane] (extend it with Vehicle::set_route).
  [[nodiscard]] Vehicle make_on_lane(int lane, double s, double speed) const {
    const Lane& l = road_.lane(lane);
    Vehicle v;
    v.position = l.position(s, 0.0);
    v.heading = l.heading_at(s);
    v.speed = speed;
    v.lane = road_.closest_lane(v.position, v.heading);
    v.target_lane = v.lane;
    v.target_speed = speed;
    v.set_route({v.lane});
    v.idm_delta = 4.0;
    return v;
  }

  /// A route from approach k to exit m: incoming o_k->ir_k, the turn, exit il_m->o_m.
  void route_to(Vehicle& v, int k, int m) const {
    require(k >= 0 && k < 4 && m >= 0 && m < 4 && k != m, "Intersection::route_to: approaches must be distinct in ",
            "[0, 4), got ", k, " and ", m);
    v.set_route({road_.incoming_lane(k), road_.turn_lane(k, m), road_.exit_lane(m)});
  }

  /// One simulation frame: every vehicle acts, the regulation runs every int(f_sim / f_reg) frames, every vehicle
  /// integrates and updates its closest lane, then each pair is checked for collisions (highway-env Road.act + step).
  void simulate_frame() {
    for (std::size_t i = 0; i < vehicles_.size(); ++i) act(i);
    ++road_steps_;
    const int period = std::max(1, static_cast<int>(params_.simulation_frequency / params_.regulation.frequency));
    if (road_steps_ % period == 0) enforce_road_rules(road_, vehicles_, params_.regulation, predictions_);
    const double dt = 1.0 / params_.simulation_frequency;
    for (Vehicle& v : vehicles_) {
      integrate(v, dt);
      v.lane = road_.closest_lane(v.position, v.heading);
    }
    for (std::size_t i = 0; i + 1 < vehicles_.size(); ++i) {
      for (std::size_t j = i + 1; j < vehicles_.size(); ++j) handle_collision(vehicles_[i], vehicles_[j], dt);
    }
    ++frames_;
  }

  /// The controller of vehicles[i] (highway-env IDMVehicle.act / LinearVehicle): a crashed vehicle keeps its action;
  /// otherwise follow the road, steer, and take the acceleration on the current lane (and the minimum with the target
  /// lane's while they differ), clipped to +-6.
  void act(std::size_t i) {
    Vehicle& v = vehicles_[i];
    if (v.crashed) return;
    follow_road(v);
    const ControllerParams& cp = params_.controller;
    const Lane& target = road_.lane(v.target_lane);
    v.steering = v.behavior == Behavior::linear ? linear_steering(cp, v.linear_steering, target, v)
                                                : lane_following_steering(cp, target, v);
    v.steering = std::clamp(v.steering, -cp.max_steering, cp.max_steering);
    double a = longitudinal_command(i, v.lane);
    if (v.lane != v.target_lane) a = std::min(a, longitudinal_command(i, v.target_lane));
    v.acceleration = std::clamp(a, -cp.max_acceleration, cp.max_acceleration);
  }

 private:
  static constexpr double perception_distance = 5.0 * Vehicle::max_speed;  // highway-env PERCEPTION_DISTANCE

  static IntersectionParams validated(const IntersectionParams& p) {
    p.validate();
    return p;
  }

  static void write_row(Observation& obs, int row, const Vehicle& v) noexcept {
    const Vec2 vel = v.velocity();
    const int o = row * vehicle_features;
    obs(o + 0) = 1.0;
    obs(o + 1) = std::clamp(v.position.x() / 100.0, -1.0, 1.0);
    obs(o + 2) = std::clamp(v.position.y() / 100.0, -1.0, 1.0);
    obs(o + 3) = std::clamp(vel.x() / 20.0, -1.0, 1.0);
    obs(o + 4) = std::clamp(vel.y() / 20.0, -1.0, 1.0);
    obs(o + 5) = std::cos(v.heading);
    obs(o + 6) = std::sin(v.heading);
  }

  double longitudinal_command(std::size_t i, int lane) const {
    const Vehicle& v = vehicles_[i];
    double gap_on_lane = 0.0;
    const int f = front_vehicle(road_, vehicles_, i, lane, gap_on_lane);
    const bool has_front = f >= 0;
    double gap = 0.0, closing = 0.0, front_speed = 0.0;
    if (has_front) {
      const Vehicle& fv = vehicles_[static_cast<std::size_t>(f)];
      gap = lane_distance(road_, v, fv);  // measured on the vehicle's own lane, as highway-env does
      closing = (v.velocity() - fv.velocity()).dot(v.direction());
      front_speed = fv.speed;
    }
    const ControllerParams& cp = params_.controller;
    if (v.behavior == Behavior::linear) {
      return linear_acceleration(cp, v.linear_acceleration, v.speed, v.target_speed, has_front, gap, front_speed);
    }
    return idm_acceleration(cp, v.speed, v.target_speed, road_.lane(v.lane).speed_limit, v.idm_delta, has_front, gap,
                            closing);
  }

  /// highway-env follow_road + next_lane: at the end of the target lane, take the next lane of the route (dropping
  /// the finished one), or the closest lane leaving the end node when the route says nothing.
  void follow_road(Vehicle& v) const {
    if (!road_.lane(v.target_lane).after_end(v.position)) return;
    const int current = v.target_lane;
    if (v.route_size() > 0 && v.route_front() == current) ++v.route_begin;
    if (v.route_size() > 0 && road_.lane(v.route_front()).from == road_.lane(current).to) {
      v.target_lane = v.route_front();
    } else {
      v.target_lane = road_.closest_next_lane(current, v.position);
    }
  }

  bool spawn_vehicle(double longitudinal, double position_sd, double speed_sd, double probability, bool go_straight) {
    Generator& g = episode_gen_;
    if (g.uniform() > probability) return false;
    const int from = static_cast<int>(g.uniform_index(4));
    int to = static_cast<int>(g.uniform_index(3));
    if (to >= from) ++to;
    if (go_straight) to = (from + 2) % 4;
    const double s = longitudinal + params_.spawn_offset + g.normal() * position_sd;
    const double speed = params_.spawn_speed + g.normal() * speed_sd;
    Vehicle v = make_on_lane(road_.incoming_lane(from), s, speed);
    for (const Vehicle& other : vehicles_) {
      if ((other.position - v.position).norm() < params_.spawn_min_distance) return false;
    }
    route_to(v, from, to);
    switch (params_.traffic) {
      case Traffic::idm:
        v.behavior = Behavior::idm;
        v.idm_delta = g.uniform(params_.controller.delta_low, params_.controller.delta_high);
        break;
      case Traffic::aggressive:
        v.behavior = Behavior::linear;
        v.linear_acceleration = params_.aggressive_acceleration;
        break;
      case Traffic::defensive:
        v.behavior = Behavior::linear;
        v.linear_acceleration = params_.defensive_acceleration;
        break;
    }
    if (static_cast<int>(vehicles_.size()) >= params_.max_vehicles) return false;
    v.id = next_id_++;
    vehicles_.push_back(v);  // highway-env appends to road.vehicles: the list order is the spawn order
    return true;
  }

  void spawn_ego() {
    Generator& g = episode_gen_;
    const int lane = road_.incoming_lane(0);
    const Lane& l = road_.lane(lane);
    const double s = params_.ego_spawn_s + params_.ego_spawn_scale * g.normal(params_.ego_spawn_normal_mean, 1.0);
    Vehicle e;
    e.position = l.position(s, 0.0);
    e.heading = l.heading_at(params_.ego_spawn_s);
    e.speed = l.speed_limit;
    e.lane = road_.closest_lane(e.position, e.heading);
    e.target_lane = e.lane;
    e.target_speed = params_.ego_target_speed;
    e.behavior = Behavior::linear;
    const Action a = default_action();
    for (int i = 0; i < 3; ++i) e.linear_acceleration[static_cast<std::size_t>(i)] = a(i);
    for (int i = 0; i < 2; ++i) e.linear_steering[static_cast<std::size_t>(i)] = a(3 + i);
    e.ego = true;
    e.id = next_id_++;
    route_to(e, 0, goal_exit(params_.goal));
    vehicles_.push_back(e);
    // Prevent early collisions: remove the others within ego_clear_radius (highway-env 20 m).
    const Vec2 p = e.position;
    std::erase_if(vehicles_, [&](const Vehicle& v) {
      return !v.ego && (v.position - p).norm() < params_.ego_clear_radius;
    });
    locate_ego();
  }

  /// Removes non-ego vehicles near the end of an exit lane (highway-env _clear_vehicles).
  void clear_vehicles() {
    std::erase_if(vehicles_, [&](const Vehicle& v) {
      if (v.ego) return false;
      const Lane& l = road_.lane(v.lane);
      const bool exit_lane = l.from >= Road::il && l.to < Road::ir;
      return exit_lane && l.local_coordinates(v.position).longitudinal >= l.length - params_.removal_margin;
    });
    locate_ego();
  }

  void locate_ego() noexcept {
    ego_ = -1;
    for (std::size_t i = 0; i < vehicles_.size(); ++i) {
      if (vehicles_[i].ego) ego_ = static_cast<int>(i);
    }
  }

  IntersectionParams params_;
  Road road_;
  std::vector<Vehicle> vehicles_;
  std::vector<PredictedTrajectory> predictions_;
  mutable std::array<std::pair<double, int>, 256> order_{};
  Generator episode_gen_;
  int ego_ = -1;
  std::int64_t road_steps_ = 0;
  Index steps_ = 0;
  std::int64_t frames_ = 0;
  int next_id_ = 0;
  bool done_ = false;
};

}  // namespace dial::envs::intersection
