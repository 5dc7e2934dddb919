// Top-down RGB raster of an Intersection frame: asphalt lanes, the ego's route, vehicles as rotated rectangles.
// Reference: the scene of HighwayEnv 1.8.2's intersection renderer (road/graphics.py), drawn here without pygame.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/envs/intersection/intersection.hpp"

namespace dial::envs::intersection {

/// An 8-bit RGB image, rows top to bottom (screen y points down, as the simulator's y).
struct Image {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgb;  ///< width * height * 3 bytes

  void set(int x, int y, const std::array<std::uint8_t, 3>& c) noexcept {
    if (x < 0 || y < 0 || x >= width || y >= height) return;
    const auto o = 3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x));
    rgb[o] = c[0];
    rgb[o + 1] = c[1];
    rgb[o + 2] = c[2];
  }
  [[nodiscard]] std::array<std::uint8_t, 3> at(int x, int y) const {
    require(x >= 0 && y >= 0 && x < width && y < height, "Image::at (", x, ", ", y, ") outside ", width, " x ",
            height);
    const auto o = 3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x));
    return {rgb[o], rgb[o + 1], rgb[o + 2]};
  }
};

/// What to draw and at which scale.
struct RenderOptions {
  double pixels_per_meter = 3.0;
  double half_extent = 115.0;  ///< the view is [-half_extent, half_extent]^2 metres around the centre
  double center_x = 0.0;
  double center_y = 0.0;
  bool draw_route = true;  ///< the ego's remaining route as a yellow centre line
  std::array<std::uint8_t, 3> grass{96, 150, 88};
  std::array<std::uint8_t, 3> asphalt{100, 100, 100};
  std::array<std::uint8_t, 3> marking{235, 235, 235};
  std::array<std::uint8_t, 3> route{240, 200, 40};
  std::array<std::uint8_t, 3> ego{220, 40, 40};
  std::array<std::uint8_t, 3> other{60, 110, 220};
  std::array<std::uint8_t, 3> yielding{130, 200, 250};
  std::array<std::uint8_t, 3> crashed{40, 40, 40};

  void validate() const {
    require_positive("RenderOptions::pixels_per_meter", pixels_per_meter);
    require_positive("RenderOptions::half_extent", half_extent);
    require_finite("RenderOptions::center_x", center_x);
    require_finite("RenderOptions::center_y", center_y);
    const double side = 2.0 * half_extent * pixels_per_meter;
    require(side >= 1.0 && side <= 8192.0, "RenderOptions: the image side would be ", side,
            " pixels, expected [1, 8192]");
  }
};

/// Rasterises the current scene of `env` (call after reset or step).
[[nodiscard]] inline Image render(const Intersection& env, const RenderOptions& options = {}) {
  options.validate();
  Image img;
  img.width = img.height = static_cast<int>(std::lround(2.0 * options.half_extent * options.pixels_per_meter));
  img.rgb.resize(static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.height) * 3);
  const double ppm = options.pixels_per_meter;
  const double x0 = options.center_x - options.half_extent, y0 = options.center_y - options.half_extent;
  const auto world = [&](int px, int py) { return Vec2(x0 + (px + 0.5) / ppm, y0 + (py + 0.5) / ppm); };
  const Road& road = env.road();
  const double marking_width = std::max(0.15, 0.5 / ppm);
  for (int py = 0; py < img.height; ++py) {
    for (int px = 0; px < img.width; ++px) {
      const Vec2 p = world(px, py);
      bool on_road = false, interior = false, edge = false;
      for (const Lane& l : road.lanes()) {
        const auto c = l.local_coordinates(p);
        if (c.longitudinal < 0 || c.longitudinal > l.length || std::abs(c.lateral) > 0.5 * l.width) continue;
        on_road = true;
        if (std::abs(c.lateral) <= 0.5 * l.width - marking_width) {
          interior = true;
        } else if (l.kind == Lane::Kind::straight) {
          edge = true;
        }
      }
      // markings on the borders of straight lanes, except where another lane covers them (inside the junction)
      const auto colour = !on_road ? options.grass : (edge && !interior) ? options.marking : options.asphalt;
      img.set(px, py, colour);
    }
  }
  // Clamped before the int conversion: a vehicle far off the view (load_scene allows any finite position) must not
  // overflow it; every pixel outside [0, side) is skipped anyway.
  const auto to_pixel = [&](const Vec2& p, int& px, int& py) {
    constexpr double limit = 1 << 20;
    px = static_cast<int>(std::clamp(std::floor((p.x() - x0) * ppm), -limit, limit));
    py = static_cast<int>(std::clamp(std::floor((p.y() - y0) * ppm), -limit, limit));
  };
  const auto& vehicles = env.vehicles();
  const Vehicle* ego = nullptr;
  for (const Vehicle& v : vehicles) {
    if (v.ego) ego = &v;
  }
  if (options.draw_route && ego != nullptr) {
    const int radius = std::max(0, static_cast<int>(0.25 * ppm));
    for (int r = std::max(ego->route_begin, 0); r < ego->route_end; ++r) {
      const Lane& l = road.lane(ego->route[static_cast<std::size_t>(r)]);
      const double ds = 0.5 / ppm;
      for (double s = 0; s <= l.length; s += ds) {
        int px = 0, py = 0;
        to_pixel(l.position(s, 0.0), px, py);
        for (int dy = -radius; dy <= radius; ++dy) {
          for (int dx = -radius; dx <= radius; ++dx) img.set(px + dx, py + dy, options.route);
        }
      }
    }
  }
  for (const Vehicle& v : vehicles) {
    const auto colour = v.crashed ? options.crashed : v.ego ? options.ego : v.is_yielding ? options.yielding : options.other;
    const double half_diag = 0.5 * std::hypot(Vehicle::length, Vehicle::width);
    int pxa = 0, pya = 0, pxb = 0, pyb = 0;
    to_pixel(v.position - Vec2(half_diag, half_diag), pxa, pya);
    to_pixel(v.position + Vec2(half_diag, half_diag), pxb, pyb);
    const Vec2 dir = v.direction();
    for (int py = std::max(pya, 0); py <= std::min(pyb, img.height - 1); ++py) {
      for (int px = std::max(pxa, 0); px <= std::min(pxb, img.width - 1); ++px) {
        const Vec2 d = world(px, py) - v.position;
        const double along = d.dot(dir), across = d.x() * -dir.y() + d.y() * dir.x();
        if (std::abs(along) > 0.5 * Vehicle::length || std::abs(across) > 0.5 * Vehicle::width) continue;
        // a lighter front quarter shows the heading
        auto c = colour;
        if (along > 0.25 * Vehicle::length) {
          for (auto& ch : c) ch = static_cast<std::uint8_t>(std::min(255, ch + 70));
        }
        img.set(px, py, c);
      }
    }
  }
  return img;
}

}  // namespace dial::envs::intersection
