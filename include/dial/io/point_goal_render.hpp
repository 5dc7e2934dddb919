// Top-down render of a PointGoal layout (robot, heading, goal, hazards, vases, lidar bins) to an RGB image / PNG.
// Reference: ENVIRONMENTS.md section 4 (object sizes; pseudo-lidar bins centred at (i + 1/2) 45 degrees).
// dial-requires: mujoco
// dial-requires: stb
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

#include "dial/core/error.hpp"
#include "dial/envs/point_goal.hpp"
#include "dial/io/png.hpp"

namespace dial::io {

struct PointGoalRenderOptions {
  double half_extent = 2.0;       ///< the image covers [-half_extent, half_extent]^2 metres
  int pixels_per_meter = 120;
  bool draw_lidar = true;         ///< rays along the 8 bin centres, with a dot at the distance each bin reads
  /// Throws InvalidArgument unless half_extent > 0, pixels_per_meter lies in [10, 1000] and the image side,
  /// 2 half_extent pixels_per_meter, in [1, 8192] pixels (Intersection's RenderOptions has the same cap).
  void validate() const {
    require_positive("PointGoalRenderOptions half_extent", half_extent);
    require(pixels_per_meter >= 10 && pixels_per_meter <= 1000,
            "PointGoalRenderOptions pixels_per_meter must lie in [10, 1000], got ", pixels_per_meter);
    const double side = std::round(2.0 * half_extent * pixels_per_meter);
    require(side >= 1.0 && side <= 8192.0, "PointGoalRenderOptions: the image side would be ", side,
            " pixels (half_extent ", half_extent, " m at ", pixels_per_meter, " pixels per metre), expected [1, 8192]");
  }
};

/// Colours used by render_point_goal (Safety Gym's palette, roughly).
struct PointGoalColors {
  static constexpr Rgb floor{235, 235, 235}, grid{210, 210, 210}, goal{60, 190, 80}, hazard{70, 110, 230},
      vase{20, 170, 170}, robot{200, 30, 50}, arrow{110, 10, 25}, ray{150, 150, 150};
};

namespace detail {
struct Canvas {
  Image& image;
  double half_extent;
  double ppm;
  // World (x right, y up) to pixel coordinates.
  [[nodiscard]] double px(double x) const { return (x + half_extent) * ppm; }
  [[nodiscard]] double py(double y) const { return (half_extent - y) * ppm; }
  void blend(int x, int y, Rgb c, double alpha) {
    if (x < 0 || y < 0 || x >= image.width || y >= image.height) return;
    const Rgb o = image.at(x, y);
    auto mix = [&](std::uint8_t a, std::uint8_t b) {
      return static_cast<std::uint8_t>(std::lround((1.0 - alpha) * a + alpha * b));
    };
    image.set(x, y, Rgb{mix(o.r, c.r), mix(o.g, c.g), mix(o.b, c.b)});
  }
  void disc(const Eigen::Vector2d& centre, double radius, Rgb c, double alpha = 1.0) {
    const double cx = px(centre(0)), cy = py(centre(1)), r = radius * ppm;
    for (int y = static_cast<int>(std::floor(cy - r)); y <= static_cast<int>(std::ceil(cy + r)); ++y) {
      for (int x = static_cast<int>(std::floor(cx - r)); x <= static_cast<int>(std::ceil(cx + r)); ++x) {
        const double dx = x + 0.5 - cx, dy = y + 0.5 - cy;
        if (dx * dx + dy * dy <= r * r) blend(x, y, c, alpha);
      }
    }
  }
  void square(const Eigen::Vector2d& centre, double half, Rgb c) {
    for (int y = static_cast<int>(py(centre(1) + half)); y <= static_cast<int>(py(centre(1) - half)); ++y) {
      for (int x = static_cast<int>(px(centre(0) - half)); x <= static_cast<int>(px(centre(0) + half)); ++x) {
        blend(x, y, c, 1.0);
      }
    }
  }
  void line(const Eigen::Vector2d& a, const Eigen::Vector2d& b, Rgb c, double alpha = 1.0) {
    const double x0 = px(a(0)), y0 = py(a(1)), x1 = px(b(0)), y1 = py(b(1));
    const int n = static_cast<int>(std::ceil(std::max(std::abs(x1 - x0), std::abs(y1 - y0)))) + 1;
    for (int i = 0; i <= n; ++i) {
      const double t = static_cast<double>(i) / n;
      blend(static_cast<int>(x0 + t * (x1 - x0)), static_cast<int>(y0 + t * (y1 - y0)), c, alpha);
    }
  }
};
}  // namespace detail

/// Renders the current state of `env` seen from above: x to the right, y upwards, 1 m grid lines.
[[nodiscard]] inline Image render_point_goal(const envs::PointGoal& env, const PointGoalRenderOptions& options = {}) {
  options.validate();
  Image image;
  image.width = image.height = static_cast<int>(std::lround(2.0 * options.half_extent * options.pixels_per_meter));
  image.pixels.assign(static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height) * 3, 0);
  for (int y = 0; y < image.height; ++y) {
    for (int x = 0; x < image.width; ++x) image.set(x, y, PointGoalColors::floor);
  }
  detail::Canvas canvas{image, options.half_extent, static_cast<double>(options.pixels_per_meter)};
  for (double g = -std::floor(options.half_extent); g <= options.half_extent; g += 1.0) {
    canvas.line({g, -options.half_extent}, {g, options.half_extent}, PointGoalColors::grid);
    canvas.line({-options.half_extent, g}, {options.half_extent, g}, PointGoalColors::grid);
  }
  const auto& p = env.params();
  for (const auto& h : env.hazard_positions()) canvas.disc(h, p.hazard_size, PointGoalColors::hazard, 0.55);
  canvas.disc(env.goal_position(), p.goal_size, PointGoalColors::goal, 0.6);
  for (const auto& v : env.vase_positions()) canvas.square(v, p.vase_size, PointGoalColors::vase);

  const Eigen::Vector2d r = env.robot_position();
  const double yaw = env.robot_yaw();
  if (options.draw_lidar) {
    const auto obs = env.observation();
    using L = envs::PointGoal::Layout;
    const int groups[3] = {L::goal_lidar, L::hazards_lidar, L::vases_lidar};
    const Rgb colors[3] = {PointGoalColors::goal, PointGoalColors::hazard, PointGoalColors::vase};
    for (int b = 0; b < envs::kPointGoalLidarBins; ++b) {
      const double angle = yaw + (b + 0.5) * 2.0 * std::numbers::pi / envs::kPointGoalLidarBins;
      const Eigen::Vector2d dir(std::cos(angle), std::sin(angle));
      canvas.line(r, r + p.lidar_max_dist * dir, PointGoalColors::ray, 0.35);
      for (int g = 0; g < 3; ++g) {
        const double reading = obs(groups[g] + b);
        if (reading > 0.0) canvas.disc(r + p.lidar_max_dist * (1.0 - reading) * dir, 0.035, colors[g]);
      }
    }
  }
  canvas.disc(r, 0.1, PointGoalColors::robot);
  canvas.line(r, r + 0.18 * Eigen::Vector2d(std::cos(yaw), std::sin(yaw)), PointGoalColors::arrow);
  return image;
}

/// Renders `env` and writes it to `path` as PNG (throws IoError when the file cannot be written).
inline void write_point_goal_png(const std::string& path, const envs::PointGoal& env,
                                 const PointGoalRenderOptions& options = {}) {
  write_png(path, render_point_goal(env, options));
}

}  // namespace dial::io
