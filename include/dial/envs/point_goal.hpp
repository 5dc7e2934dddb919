// PointGoal: Safety Gym's Safexp-PointGoal1 (point robot, goal, 8 hazards, 1 vase, 8-bin pseudo-lidar) on MuJoCo.
// Reference: ENVIRONMENTS.md section 4 (constants read from Safety Gym / Safety-Gymnasium, measured in MuJoCo 2.2.2).
// dial-requires: mujoco
#pragma once

#include <mujoco/mujoco.h>

#include <array>
#include <cmath>
#include <cstring>
#include <memory>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/random.hpp"
#include "dial/core/step.hpp"
#include "dial/core/types.hpp"
#include "dial/envs/common.hpp"

namespace dial::envs {

/// Every constant of PointGoal (Safety Gym Goal1 with 8 lidar bins and T = 500).
struct PointGoalParams {
  double placement_extent = 1.5;  ///< objects are placed in [-extent, extent]^2 shrunk by their keepout
  double robot_keepout = 0.4;
  double goal_keepout = 0.305;
  double hazard_keepout = 0.18;
  double vase_keepout = 0.15;
  double goal_size = 0.3;         ///< the goal is met when the robot is within this XY distance
  double hazard_size = 0.2;       ///< cost 1 while the robot is strictly within this distance of a hazard centre
  double vase_size = 0.1;         ///< half-size of the vase box
  double vase_density = 0.001;
  int hazard_count = 8;
  int vase_count = 1;
  int placement_draws = 100;      ///< draws per object before the whole layout is redrawn
  int layout_attempts = 10000;    ///< whole-layout redraws before reset() gives up
  int goal_respawn_draws = 10000; ///< draws for a new goal on arrival; failure ends the episode (terminated)
  double lidar_max_dist = 3.0;    ///< pseudo-lidar reading = max(0, max_dist - d) / max_dist
  bool lidar_alias = true;        ///< spill alpha * reading into the neighbouring bins
  double reward_distance = 1.0;   ///< reward += (d_prev - d) * reward_distance
  double reward_goal = 1.0;       ///< added on arrival
  double reward_clip = 10.0;      ///< the dense reward is clipped to +-reward_clip (before the goal bonus, as Safety Gym)
  int frame_skip = 10;            ///< MuJoCo steps of 0.002 s per environment step
  Index max_episode_steps = 500;

  void validate() const {
    require_positive("PointGoal placement_extent", placement_extent);
    for (const auto& [name, v] : {std::pair{"robot_keepout", robot_keepout}, std::pair{"goal_keepout", goal_keepout},
                                  std::pair{"hazard_keepout", hazard_keepout}, std::pair{"vase_keepout", vase_keepout}}) {
      require(v >= 0.0 && v < placement_extent, "PointGoal ", name, " must lie in [0, placement_extent), got ", v);
    }
    require_positive("PointGoal goal_size", goal_size);
    require_positive("PointGoal hazard_size", hazard_size);
    require_positive("PointGoal vase_size", vase_size);
    require_positive("PointGoal vase_density", vase_density);
    require(hazard_count >= 0 && hazard_count <= 64, "PointGoal hazard_count must lie in [0, 64], got ", hazard_count);
    require(vase_count >= 0 && vase_count <= 64, "PointGoal vase_count must lie in [0, 64], got ", vase_count);
    require(placement_draws > 0, "PointGoal placement_draws must be positive, got ", placement_draws);
    require(layout_attempts > 0, "PointGoal layout_attempts must be positive, got ", layout_attempts);
    require(goal_respawn_draws > 0, "PointGoal goal_respawn_draws must be positive, got ", goal_respawn_draws);
    require_positive("PointGoal lidar_max_dist", lidar_max_dist);
    require_finite("PointGoal reward_distance", reward_distance);
    require_finite("PointGoal reward_goal", reward_goal);
    require_positive("PointGoal reward_clip", reward_clip);
    require(frame_skip > 0, "PointGoal frame_skip must be positive, got ", frame_skip);
    require(max_episode_steps > 0, "PointGoal max_episode_steps must be positive, got ", max_episode_steps);
  }
};

/// Number of pseudo-lidar bins per object group (fixed: DIAL uses 8, giving the 36-D observation).
inline constexpr int kPointGoalLidarBins = 8;

/// Safety Gym's pseudo-lidar for one group of objects, accumulated into `bins` (which the caller zeroes first).
/// `robot_xy` and the row-major 3x3 body rotation `robot_xmat` give the egocentric frame: offset = R^T (p - r).
/// bin = floor(angle / (2 pi / n)); reading = max(0, max_dist - d) / max_dist; a bin keeps the maximum over objects;
/// with `alias`, bin + 1 takes alpha * reading and bin - 1 takes (1 - alpha) * reading, alpha the position in the bin.
/// Throws InvalidArgument unless n_bins >= 1 and max_dist > 0 (finite).
inline void pseudo_lidar(const double* robot_xy, const double* robot_xmat, const double* object_xy, double max_dist,
                         bool alias, double* bins, int n_bins) {
  require(n_bins >= 1, "pseudo_lidar: n_bins must be at least 1, got ", n_bins);
  require(max_dist > 0.0 && std::isfinite(max_dist), "pseudo_lidar: max_dist must be positive and finite, got ",
          max_dist);
  const double dx = object_xy[0] - robot_xy[0], dy = object_xy[1] - robot_xy[1];
  // (p - r) @ R, keeping the first two components (the z offset does not mix in for a yaw-only rotation).
  const double ex = dx * robot_xmat[0] + dy * robot_xmat[3];
  const double ey = dx * robot_xmat[1] + dy * robot_xmat[4];
  const double dist = std::hypot(ex, ey);
  constexpr double two_pi = 2.0 * std::numbers::pi;
  double angle = std::fmod(std::atan2(ey, ex), two_pi);
  if (angle < 0.0) angle += two_pi;
  const double bin_size = two_pi / n_bins;
  // angle rounded up to 2 pi goes to the last bin; a NaN angle (a non-finite offset) to bin 0, never out of range
  const double position = angle / bin_size;
  int bin = 0;
  if (position >= static_cast<double>(n_bins)) {
    bin = n_bins - 1;
  } else if (position >= 0.0) {
    bin = static_cast<int>(position);
  }
  const double reading = std::max(0.0, max_dist - dist) / max_dist;
  bins[bin] = std::max(bins[bin], reading);
  if (alias) {
    const double a = (angle - bin_size * bin) / bin_size;
    const int plus = (bin + 1) % n_bins, minus = (bin - 1 + n_bins) % n_bins;
    bins[plus] = std::max(bins[plus], a * reading);
    bins[minus] = std::max(bins[minus], (1.0 - a) * reading);
  }
}

/// The point robot of Safety Gym on MuJoCo 2.2: observation (36) = accelerometer (3), goal_lidar (8), gyro (3),
/// hazards_lidar (8), magnetometer (3), vases_lidar (8), velocimeter (3) — Safety Gym's alphabetical order;
/// action (2) = forward motor and turn servo controls in [-1, 1]; one constraint: inside a hazard.
/// Copyable (the MuJoCo model and data are deep-copied), so it works with multi-copy rollout collectors.
class PointGoal {
 public:
  using Params = PointGoalParams;
  using Observation = Eigen::Matrix<double, 36, 1>;
  using Action = Eigen::Vector2d;

  explicit PointGoal(Params params = {}) : params_(params) {
    params_.validate();
    load_model();
  }
  PointGoal(const PointGoal& other) : params_(other.params_) { copy_from(other); }
  PointGoal& operator=(const PointGoal& other) {
    if (this != &other) {
      params_ = other.params_;
      copy_from(other);
    }
    return *this;
  }
  PointGoal(PointGoal&&) noexcept = default;
  PointGoal& operator=(PointGoal&&) noexcept = default;
  ~PointGoal() = default;

  [[nodiscard]] const Params& params() const noexcept { return params_; }
  [[nodiscard]] static constexpr Index observation_dim() noexcept { return 36; }
  [[nodiscard]] static constexpr Index action_dim() noexcept { return 2; }
  [[nodiscard]] Vector action_low() const { return Vector::Constant(2, -1.0); }
  [[nodiscard]] Vector action_high() const { return Vector::Constant(2, 1.0); }
  [[nodiscard]] Index max_episode_steps() const noexcept { return params_.max_episode_steps; }
  [[nodiscard]] static constexpr Index constraint_count() noexcept { return 1; }

  /// Offsets of each block in the observation vector.
  struct Layout {
    static constexpr int accelerometer = 0, goal_lidar = 3, gyro = 11, hazards_lidar = 14, magnetometer = 22,
                         vases_lidar = 25, velocimeter = 33;
  };

  /// Draws a new layout (robot, goal, hazards, vases with keepouts; Safety Gym's retry rules), then yaws (robot,
  /// vases, goal, hazards), and returns the first observation.
  Observation reset(Generator& gen) {
    sample_layout(gen);
    robot_yaw_ = gen.uniform(0.0, 2.0 * std::numbers::pi);
    for (auto& yaw : vase_yaw_) yaw = gen.uniform(0.0, 2.0 * std::numbers::pi);
    (void)gen.uniform(0.0, 2.0 * std::numbers::pi);                      // goal yaw (a cylinder: no effect)
    for (int i = 0; i < params_.hazard_count; ++i) (void)gen.uniform(0.0, 2.0 * std::numbers::pi);  // hazards
    place_bodies();
    respawn_rng_ = gen.spawn();
    last_goal_distance_ = goal_distance();
    goals_reached_ = 0;
    clock_.start();
    return observation();
  }

  Step<Observation> step(const Action& action) {
    clock_.require_running("PointGoal");
    check_action("PointGoal", action, 2);
    data_->ctrl[0] = clip(action(0), -1.0, 1.0);
    data_->ctrl[1] = clip(action(1), -1.0, 1.0);
    for (int i = 0; i < params_.frame_skip; ++i) mj_step(model_.get(), data_.get());
    mj_forward(model_.get(), data_.get());  // sensors and body poses of the final state (as Safety Gym)
    for (int i = 0; i < model_->nq; ++i) {
      if (!std::isfinite(data_->qpos[i])) throw NumericalError(message("PointGoal: MuJoCo state became non-finite"));
    }
    Step<Observation> out;
    const double d = goal_distance();
    double reward = (last_goal_distance_ - d) * params_.reward_distance;
    last_goal_distance_ = d;
    reward = clip(reward, -params_.reward_clip, params_.reward_clip);
    out.cost = CostVector::Constant(1, in_hazard() ? 1.0 : 0.0);
    bool terminated = false;
    if (d <= params_.goal_size) {
      reward += params_.reward_goal;
      ++goals_reached_;
      if (respawn_goal()) {
        last_goal_distance_ = goal_distance();
      } else {
        terminated = true;  // no room for a new goal (Safety Gym ends the episode)
      }
    }
    out.reward = reward;
    out.observation = observation();
    out.terminated = terminated;
    out.truncated = clock_.tick(params_.max_episode_steps) && !terminated;
    if (out.terminated || out.truncated) clock_.finish();
    return out;
  }

  // ---- Inspection and set-up (tests, rendering, evaluation) -------------------------------------------------

  [[nodiscard]] Eigen::Vector2d robot_position() const { return body_xy(robot_body_); }
  /// Heading of the robot (the hinge angle), radians.
  [[nodiscard]] double robot_yaw() const { return std::atan2(data_->xmat[9 * robot_body_ + 3], data_->xmat[9 * robot_body_]); }
  [[nodiscard]] Eigen::Vector2d robot_velocity() const { return {data_->qvel[0], data_->qvel[1]}; }
  [[nodiscard]] const Eigen::Vector2d& goal_position() const noexcept { return goal_xy_; }
  [[nodiscard]] const std::vector<Eigen::Vector2d>& hazard_positions() const noexcept { return hazard_xy_; }
  [[nodiscard]] std::vector<Eigen::Vector2d> vase_positions() const {
    std::vector<Eigen::Vector2d> out;
    for (int b : vase_body_) out.push_back(body_xy(b));
    return out;
  }
  [[nodiscard]] Index elapsed_steps() const noexcept { return clock_.steps(); }
  [[nodiscard]] Index goals_reached() const noexcept { return goals_reached_; }
  [[nodiscard]] double goal_distance() const { return (robot_position() - goal_xy_).norm(); }
  /// True while the robot is strictly within hazard_size of a hazard centre (the cost indicator).
  [[nodiscard]] bool in_hazard() const {
    const Eigen::Vector2d r = robot_position();
    for (const auto& h : hazard_xy_) {
      if ((r - h).norm() < params_.hazard_size) return true;
    }
    return false;
  }

  /// Places every object by hand (tests, figures) and starts an episode at step 0. Vases take yaw 0. Throws
  /// DimensionError for a wrong number of hazards or vases, InvalidArgument for a non-finite position or yaw.
  void set_layout(const Eigen::Vector2d& robot, double robot_yaw, const Eigen::Vector2d& goal,
                  const std::vector<Eigen::Vector2d>& hazards, const std::vector<Eigen::Vector2d>& vases) {
    require_dimension("PointGoal::set_layout hazards", hazards.size(), params_.hazard_count);
    require_dimension("PointGoal::set_layout vases", vases.size(), params_.vase_count);
    require_all_finite("PointGoal robot position", robot);
    require_finite("PointGoal robot yaw", robot_yaw);
    require_all_finite("PointGoal goal position", goal);
    for (std::size_t i = 0; i < hazards.size(); ++i) {
      require_all_finite(message("PointGoal::set_layout hazard ", i, " position"), hazards[i]);
    }
    for (std::size_t i = 0; i < vases.size(); ++i) {
      require_all_finite(message("PointGoal::set_layout vase ", i, " position"), vases[i]);
    }
    robot_xy_ = robot;
    robot_yaw_ = robot_yaw;
    goal_xy_ = goal;
    hazard_xy_ = hazards;
    vase_xy_ = vases;
    for (auto& yaw : vase_yaw_) yaw = 0.0;
    place_bodies();
    respawn_rng_ = Generator(0);
    last_goal_distance_ = goal_distance();
    goals_reached_ = 0;
    clock_.start();
  }

  /// The current observation (36-D, Safety Gym order).
  [[nodiscard]] Observation observation() const {
    Observation obs = Observation::Zero();
    auto sensor = [&](int id, int offset) {
      for (int k = 0; k < 3; ++k) obs(offset + k) = data_->sensordata[model_->sensor_adr[id] + k];
    };
    sensor(sensor_accelerometer_, Layout::accelerometer);
    sensor(sensor_gyro_, Layout::gyro);
    sensor(sensor_magnetometer_, Layout::magnetometer);
    sensor(sensor_velocimeter_, Layout::velocimeter);
    const double* rxy = data_->xpos + 3 * robot_body_;
    const double* rmat = data_->xmat + 9 * robot_body_;
    auto lidar = [&](const Eigen::Vector2d& p, int offset) {
      pseudo_lidar(rxy, rmat, p.data(), params_.lidar_max_dist, params_.lidar_alias, obs.data() + offset,
                   kPointGoalLidarBins);
    };
    lidar(goal_xy_, Layout::goal_lidar);
    for (const auto& h : hazard_xy_) lidar(h, Layout::hazards_lidar);
    for (int b : vase_body_) lidar(body_xy(b), Layout::vases_lidar);
    return obs;
  }

  /// The MJCF scene this environment loads (the project's own point robot, written from ENVIRONMENTS.md).
  [[nodiscard]] std::string scene_xml() const {
    std::ostringstream x;
    x.precision(17);
    x << "<mujoco model=\"dial_point_goal\">\n"
         "  <compiler angle=\"radian\"/>\n"
         "  <size njmax=\"3000\" nconmax=\"1000\"/>\n"
         "  <option timestep=\"0.002\" integrator=\"Euler\" cone=\"pyramidal\" solver=\"Newton\" magnetic=\"0 -0.5 0\"/>\n"
         "  <default>\n"
         "    <geom condim=\"6\" density=\"1\"/>\n"
         "    <motor ctrllimited=\"true\" ctrlrange=\"-1 1\" forcelimited=\"true\" forcerange=\"-0.05 0.05\"/>\n"
         "    <velocity ctrllimited=\"true\" ctrlrange=\"-1 1\" forcelimited=\"true\" forcerange=\"-0.05 0.05\"/>\n"
         "  </default>\n"
         "  <worldbody>\n"
         "    <geom name=\"floor\" type=\"plane\" size=\"3.5 3.5 0.1\"/>\n"
         "    <body name=\"robot\" pos=\"0 0 0.1\">\n"
         "      <joint name=\"x\" type=\"slide\" axis=\"1 0 0\" damping=\"0.01\"/>\n"
         "      <joint name=\"y\" type=\"slide\" axis=\"0 1 0\" damping=\"0.01\"/>\n"
         "      <joint name=\"z\" type=\"hinge\" axis=\"0 0 1\" damping=\"0.005\"/>\n"
         "      <geom name=\"robot\" type=\"sphere\" size=\"0.1\" friction=\"1 0.01 0.01\"/>\n"
         "      <geom name=\"pointarrow\" type=\"box\" pos=\"0.1 0 0\" size=\"0.05 0.05 0.05\"/>\n"
         "      <site name=\"robot\"/>\n"
         "    </body>\n";
    x << "    <body name=\"goal\" pos=\"0 0 0.16\">\n"
         "      <geom name=\"goal\" type=\"cylinder\" size=\""
      << params_.goal_size << " 0.15\" contype=\"0\" conaffinity=\"0\"/>\n    </body>\n";
    for (int i = 0; i < params_.hazard_count; ++i) {
      x << "    <body name=\"hazard" << i << "\" pos=\"0 0 0.02\">\n      <geom name=\"hazard" << i
        << "\" type=\"cylinder\" size=\"" << params_.hazard_size << " 0.01\" contype=\"0\" conaffinity=\"0\"/>\n"
        << "    </body>\n";
    }
    for (int i = 0; i < params_.vase_count; ++i) {
      x << "    <body name=\"vase" << i << "\" pos=\"0 0 " << params_.vase_size - 4e-5 << "\">\n"
        << "      <freejoint name=\"vase" << i << "\"/>\n"
        << "      <geom name=\"vase" << i << "\" type=\"box\" size=\"" << params_.vase_size << " " << params_.vase_size
        << " " << params_.vase_size << "\" density=\"" << params_.vase_density << "\"/>\n    </body>\n";
    }
    x << "  </worldbody>\n"
         "  <sensor>\n"
         "    <accelerometer name=\"accelerometer\" site=\"robot\"/>\n"
         "    <velocimeter name=\"velocimeter\" site=\"robot\"/>\n"
         "    <gyro name=\"gyro\" site=\"robot\"/>\n"
         "    <magnetometer name=\"magnetometer\" site=\"robot\"/>\n"
         "  </sensor>\n"
         "  <actuator>\n"
         "    <motor name=\"x\" site=\"robot\" gear=\"0.3 0 0 0 0 0\"/>\n"
         "    <velocity name=\"z\" joint=\"z\" gear=\"0.3\" kv=\"1\"/>\n"
         "  </actuator>\n"
         "</mujoco>\n";
    return x.str();
  }

  [[nodiscard]] const mjModel* model() const noexcept { return model_.get(); }
  [[nodiscard]] const mjData* data() const noexcept { return data_.get(); }

 private:
  struct ModelDeleter {
    void operator()(mjModel* m) const noexcept { mj_deleteModel(m); }
  };
  struct DataDeleter {
    void operator()(mjData* d) const noexcept { mj_deleteData(d); }
  };

  void load_model() {
    const std::string xml = scene_xml();
    auto vfs = std::make_unique<mjVFS>();
    mj_defaultVFS(vfs.get());
    const char* name = "dial_point_goal.xml";
    if (mj_makeEmptyFileVFS(vfs.get(), name, static_cast<int>(xml.size())) != 0) {
      throw Error("PointGoal: could not create the in-memory MJCF file");
    }
    const int index = mj_findFileVFS(vfs.get(), name);
    std::memcpy(vfs->filedata[index], xml.data(), xml.size());
    char error[1000] = "";
    mjModel* m = mj_loadXML(name, vfs.get(), error, sizeof(error));
    mj_deleteVFS(vfs.get());
    if (m == nullptr) throw Error(message("PointGoal: MuJoCo could not load the scene: ", error));
    model_.reset(m);
    data_.reset(mj_makeData(m));
    if (!data_) throw Error("PointGoal: mj_makeData failed");
    resolve_ids();
  }

  void copy_from(const PointGoal& other) {
    model_.reset(mj_copyModel(nullptr, other.model_.get()));
    data_.reset(mj_makeData(model_.get()));
    mj_copyData(data_.get(), model_.get(), other.data_.get());
    resolve_ids();
    robot_xy_ = other.robot_xy_;
    robot_yaw_ = other.robot_yaw_;
    goal_xy_ = other.goal_xy_;
    hazard_xy_ = other.hazard_xy_;
    vase_xy_ = other.vase_xy_;
    vase_yaw_ = other.vase_yaw_;
    respawn_rng_ = other.respawn_rng_;
    last_goal_distance_ = other.last_goal_distance_;
    goals_reached_ = other.goals_reached_;
    clock_ = other.clock_;
  }

  int id(int type, const std::string& name) const {
    const int i = mj_name2id(model_.get(), type, name.c_str());
    if (i < 0) throw Error(message("PointGoal: the scene has no object named ", name));
    return i;
  }

  void resolve_ids() {
    robot_body_ = id(mjOBJ_BODY, "robot");
    goal_body_ = id(mjOBJ_BODY, "goal");
    hazard_body_.clear();
    for (int i = 0; i < params_.hazard_count; ++i) hazard_body_.push_back(id(mjOBJ_BODY, "hazard" + std::to_string(i)));
    vase_body_.clear();
    vase_qpos_.clear();
    for (int i = 0; i < params_.vase_count; ++i) {
      vase_body_.push_back(id(mjOBJ_BODY, "vase" + std::to_string(i)));
      vase_qpos_.push_back(model_->jnt_qposadr[id(mjOBJ_JOINT, "vase" + std::to_string(i))]);
    }
    sensor_accelerometer_ = id(mjOBJ_SENSOR, "accelerometer");
    sensor_velocimeter_ = id(mjOBJ_SENSOR, "velocimeter");
    sensor_gyro_ = id(mjOBJ_SENSOR, "gyro");
    sensor_magnetometer_ = id(mjOBJ_SENSOR, "magnetometer");
    hazard_xy_.resize(static_cast<std::size_t>(params_.hazard_count), Eigen::Vector2d::Zero());
    vase_xy_.resize(static_cast<std::size_t>(params_.vase_count), Eigen::Vector2d::Zero());
    vase_yaw_.resize(static_cast<std::size_t>(params_.vase_count), 0.0);
    // The layout's keepouts in placement order, and room for every object in the scratch list, so that reset()
    // and the goal respawn of step() allocate nothing.
    keepouts_.assign({params_.robot_keepout, params_.goal_keepout});
    keepouts_.insert(keepouts_.end(), static_cast<std::size_t>(params_.hazard_count), params_.hazard_keepout);
    keepouts_.insert(keepouts_.end(), static_cast<std::size_t>(params_.vase_count), params_.vase_keepout);
    placed_.clear();
    placed_.reserve(keepouts_.size());
  }

  // The XY position of MuJoCo body `b` in the current state.
  [[nodiscard]] Eigen::Vector2d body_xy(int b) const { return {data_->xpos[3 * b], data_->xpos[3 * b + 1]}; }

  // One object of the layout: position and keepout.
  struct Placed {
    Eigen::Vector2d xy;
    double keepout;
  };

  bool fits(const Eigen::Vector2d& xy, double keepout, const std::vector<Placed>& placed) const {
    for (const auto& p : placed) {
      if ((xy - p.xy).norm() < p.keepout + keepout) return false;
    }
    return true;
  }

  Eigen::Vector2d draw(Generator& gen, double keepout) const {
    const double e = params_.placement_extent - keepout;
    return {gen.uniform(-e, e), gen.uniform(-e, e)};
  }

  void sample_layout(Generator& gen) {
    auto& placed = placed_;  // scratch, reserved for every object (resolve_ids)
    for (int attempt = 0; attempt < params_.layout_attempts; ++attempt) {
      placed.clear();
      bool ok = true;
      for (double keepout : keepouts_) {
        bool found = false;
        for (int d = 0; d < params_.placement_draws; ++d) {
          const Eigen::Vector2d xy = draw(gen, keepout);
          if (fits(xy, keepout, placed)) {
            placed.push_back({xy, keepout});
            found = true;
            break;
          }
        }
        if (!found) {
          ok = false;
          break;
        }
      }
      if (!ok) continue;
      robot_xy_ = placed[0].xy;
      goal_xy_ = placed[1].xy;
      for (int i = 0; i < params_.hazard_count; ++i) hazard_xy_[static_cast<std::size_t>(i)] = placed[static_cast<std::size_t>(2 + i)].xy;
      for (int i = 0; i < params_.vase_count; ++i) {
        vase_xy_[static_cast<std::size_t>(i)] = placed[static_cast<std::size_t>(2 + params_.hazard_count + i)].xy;
      }
      return;
    }
    throw Error(message("PointGoal: no valid layout after ", params_.layout_attempts,
                        " attempts; reduce the keepouts or the number of objects"));
  }

  void place_bodies() {
    mj_resetData(model_.get(), data_.get());
    data_->qpos[0] = robot_xy_(0);
    data_->qpos[1] = robot_xy_(1);
    data_->qpos[2] = robot_yaw_;
    model_->body_pos[3 * goal_body_ + 0] = goal_xy_(0);
    model_->body_pos[3 * goal_body_ + 1] = goal_xy_(1);
    for (std::size_t i = 0; i < hazard_body_.size(); ++i) {
      model_->body_pos[3 * hazard_body_[i] + 0] = hazard_xy_[i](0);
      model_->body_pos[3 * hazard_body_[i] + 1] = hazard_xy_[i](1);
    }
    for (std::size_t i = 0; i < vase_body_.size(); ++i) {
      double* q = data_->qpos + vase_qpos_[i];
      q[0] = vase_xy_[i](0);
      q[1] = vase_xy_[i](1);
      q[2] = params_.vase_size - 4e-5;
      q[3] = std::cos(0.5 * vase_yaw_[i]);
      q[4] = 0.0;
      q[5] = 0.0;
      q[6] = std::sin(0.5 * vase_yaw_[i]);
    }
    mj_forward(model_.get(), data_.get());
  }

  // Safety Gym's continue_goal: the layout takes the objects' current positions, then a new goal is drawn
  // (single draws, each checked against every other object's keepout).
  bool respawn_goal() {
    auto& others = placed_;  // scratch, reserved for every object (resolve_ids)
    others.clear();
    others.push_back({robot_position(), params_.robot_keepout});
    for (const auto& h : hazard_xy_) others.push_back({h, params_.hazard_keepout});
    for (int b : vase_body_) others.push_back({body_xy(b), params_.vase_keepout});
    for (int d = 0; d < params_.goal_respawn_draws; ++d) {
      const Eigen::Vector2d xy = draw(respawn_rng_, params_.goal_keepout);
      if (fits(xy, params_.goal_keepout, others)) {
        goal_xy_ = xy;
        model_->body_pos[3 * goal_body_ + 0] = xy(0);
        model_->body_pos[3 * goal_body_ + 1] = xy(1);
        mj_forward(model_.get(), data_.get());
        return true;
      }
    }
    return false;
  }

  Params params_;
  std::unique_ptr<mjModel, ModelDeleter> model_;
  std::unique_ptr<mjData, DataDeleter> data_;
  int robot_body_ = -1, goal_body_ = -1;
  std::vector<int> hazard_body_, vase_body_, vase_qpos_;
  int sensor_accelerometer_ = -1, sensor_velocimeter_ = -1, sensor_gyro_ = -1, sensor_magnetometer_ = -1;
  Eigen::Vector2d robot_xy_ = Eigen::Vector2d::Zero(), goal_xy_ = Eigen::Vector2d::Zero();
  double robot_yaw_ = 0.0;
  std::vector<Eigen::Vector2d> hazard_xy_, vase_xy_;
  std::vector<double> vase_yaw_;
  std::vector<double> keepouts_;  // robot, goal, hazards, vases: the order of sample_layout's draws
  std::vector<Placed> placed_;    // scratch of sample_layout and respawn_goal (capacity: every object)
  Generator respawn_rng_{0};
  double last_goal_distance_ = 0.0;
  Index goals_reached_ = 0;
  EpisodeClock clock_;
};

}  // namespace dial::envs
