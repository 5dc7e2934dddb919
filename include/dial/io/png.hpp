// PNG images of metric maps (visitation, inferred constraint): viridis-like colormap, cell overlays, upscaling.
// Reference: paper Figs. of visitation/constraint maps; colormap after matplotlib's viridis (van der Walt & Smith, 2015).
// dial-requires: stb
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"
#include "dial/metrics/maps.hpp"

#if defined(DIAL_STB_LINKED) && DIAL_STB_LINKED
#include <stb_image_write.h>  // implementation compiled in Debian's libstb
#else
// No compiled stb: instantiate the writer here with internal linkage, so several translation units may include
// this header. Do not define STB_IMAGE_WRITE_IMPLEMENTATION yourself in a unit that includes this header.
#ifndef STB_IMAGE_WRITE_STATIC
#define STB_IMAGE_WRITE_STATIC
#endif
#ifndef STB_IMAGE_WRITE_IMPLEMENTATION
#define STB_IMAGE_WRITE_IMPLEMENTATION
#endif
#include <stb_image_write.h>
#endif

namespace dial::io {

/// An 8-bit RGB colour.
struct Rgb {
  std::uint8_t r = 0, g = 0, b = 0;
  friend bool operator==(const Rgb&, const Rgb&) = default;
};

/// Viridis-like colormap: piecewise-linear interpolation (in sRGB) through nine samples of matplotlib's viridis
/// at t = 0, 1/8, ..., 1 (#440154, #472d7b, #3b528b, #2c728e, #21918c, #28ae80, #5ec962, #addc30, #fde725):
/// dark purple for low values, through blue and green, to yellow for high values; monotone in lightness and
/// readable in grey scale and with the common colour-vision deficiencies. `t` outside [0, 1] saturates at the
/// ends; NaN throws InvalidArgument. (An approximation of viridis, not matplotlib's 256-entry table.)
[[nodiscard]] inline Rgb viridis(double t) {
  static constexpr std::array<std::array<double, 3>, 9> anchors{{{0x44, 0x01, 0x54},
                                                                 {0x47, 0x2d, 0x7b},
                                                                 {0x3b, 0x52, 0x8b},
                                                                 {0x2c, 0x72, 0x8e},
                                                                 {0x21, 0x91, 0x8c},
                                                                 {0x28, 0xae, 0x80},
                                                                 {0x5e, 0xc9, 0x62},
                                                                 {0xad, 0xdc, 0x30},
                                                                 {0xfd, 0xe7, 0x25}}};
  require(!std::isnan(t), "viridis: t is NaN");
  const double x = std::clamp(t, 0.0, 1.0) * 8.0;
  const auto k = std::min<std::size_t>(static_cast<std::size_t>(x), 7);
  const double f = x - static_cast<double>(k);
  auto channel = [&](int c) {
    const double v = anchors[k][static_cast<std::size_t>(c)] * (1.0 - f) + anchors[k + 1][static_cast<std::size_t>(c)] * f;
    return static_cast<std::uint8_t>(std::lround(v));
  };
  return Rgb{channel(0), channel(1), channel(2)};
}

/// Marks cells of a map: `mask(i, j) != 0` marks cell (i, j) (same indexing as GridMap::values). `fill` paints
/// the marked cells (blended with `opacity`); `outline` draws the border between marked and unmarked cells
/// (and the grid edge), e.g. a hazard region or the goal line.
struct CellOverlay {
  enum class Style { fill, outline };
  MatrixOf<std::uint8_t> mask;
  Rgb color{255, 0, 0};
  Style style = Style::outline;
  double opacity = 1.0;  ///< fill only: 1 replaces the cell colour, 0.5 blends half and half
  int thickness = 0;     ///< outline width in pixels; 0 = max(1, scale / 8)
};

/// A mask over the cells of `axes` marking those whose centre (x, y) satisfies `predicate(x, y)`: for example
/// the hazard region of an environment, to outline on a visitation map.
template <class F>
[[nodiscard]] MatrixOf<std::uint8_t> cell_mask(const PrimaryDimensions& axes, F&& predicate) {
  metrics::validate_axes(axes);
  MatrixOf<std::uint8_t> mask(axes[0].bins, axes[1].bins);
  for (Index i = 0; i < axes[0].bins; ++i) {
    for (Index j = 0; j < axes[1].bins; ++j) {
      mask(i, j) = predicate(metrics::cell_center(axes[0], i), metrics::cell_center(axes[1], j)) ? 1 : 0;
    }
  }
  return mask;
}

struct PngOptions {
  int scale = 16;  ///< each cell becomes scale x scale pixels (nearest-neighbour upscaling), 1..1024
  /// Colour range: values map to t = (v - low) / (high - low). NaN (the default) takes the map's min / max.
  /// Values outside a given range saturate at the colormap's ends. A flat map (low == high) is drawn at t = 0.
  double low = std::numeric_limits<double>::quiet_NaN();
  double high = std::numeric_limits<double>::quiet_NaN();
};

/// An RGB image, rows from the top, 3 bytes per pixel.
struct Image {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> pixels;

  [[nodiscard]] Rgb at(int x, int y) const {
    const auto k = 3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x));
    return Rgb{pixels[k], pixels[k + 1], pixels[k + 2]};
  }
  void set(int x, int y, Rgb c) {
    const auto k = 3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x));
    pixels[k] = c.r;
    pixels[k + 1] = c.g;
    pixels[k + 2] = c.b;
  }
};

/// Renders `values` (values(i, j): x cell i, y cell j) as an image: x grows to the right, y upwards, so cell
/// (i, j) covers pixel columns [i s, (i + 1) s) and pixel rows [(ny - 1 - j) s, (ny - j) s) for scale s.
/// Throws InvalidArgument for an empty grid, a non-finite value (naming the cell), a bad scale or range, and
/// DimensionError for an overlay mask of another shape.
[[nodiscard]] inline Image render_map(const Matrix& values, const PngOptions& options = {},
                                      std::span<const CellOverlay> overlays = {}) {
  const Index nx = values.rows(), ny = values.cols();
  require(nx > 0 && ny > 0, "render_map: the grid is empty (", nx, "x", ny, ")");
  require(options.scale >= 1 && options.scale <= 1024, "render_map: scale must lie in [1, 1024], got ", options.scale);
  require(nx * options.scale <= 65536 && ny * options.scale <= 65536, "render_map: image of ", nx * options.scale, "x",
          ny * options.scale, " pixels is too large");
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (Index i = 0; i < nx; ++i) {
    for (Index j = 0; j < ny; ++j) {
      const double v = values(i, j);
      if (!std::isfinite(v)) throw InvalidArgument(message("render_map: value at cell (", i, ", ", j, ") is ", v));
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  }
  if (!std::isnan(options.low)) {
    require_finite("render_map: low", options.low);
    lo = options.low;
  }
  if (!std::isnan(options.high)) {
    require_finite("render_map: high", options.high);
    hi = options.high;
  }
  require(lo <= hi, "render_map: low must not exceed high, got [", lo, ", ", hi, "]");
  for (std::size_t o = 0; o < overlays.size(); ++o) {
    const auto& m = overlays[o].mask;
    if (m.rows() != nx || m.cols() != ny) {
      throw DimensionError(message("render_map: overlay ", o, " mask is ", m.rows(), "x", m.cols(), ", the grid is ",
                                   nx, "x", ny));
    }
    require_in_closed("render_map: overlay opacity", overlays[o].opacity, 0.0, 1.0);
    require(overlays[o].thickness >= 0, "render_map: overlay thickness must be non-negative, got ",
            overlays[o].thickness);
  }

  const int s = options.scale;
  Image image;
  image.width = static_cast<int>(nx) * s;
  image.height = static_cast<int>(ny) * s;
  image.pixels.assign(static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height) * 3, 0);
  const double range = hi - lo;
  // hi - lo overflows for ranges wider than the largest double (-1e308 .. 1e308): then t is computed from the
  // halves, which cannot overflow (inf / inf was NaN before).
  const bool finite_range = std::isfinite(range);
  const double half_range = 0.5 * hi - 0.5 * lo;
  auto cell_color = [&](Index i, Index j) {
    if (!(range > 0.0)) return viridis(0.0);
    if (finite_range) return viridis((values(i, j) - lo) / range);
    return viridis((0.5 * values(i, j) - 0.5 * lo) / half_range);
  };
  auto blend = [](Rgb a, Rgb b, double w) {
    auto mix = [w](std::uint8_t x, std::uint8_t y) {
      return static_cast<std::uint8_t>(std::lround((1.0 - w) * x + w * y));
    };
    return Rgb{mix(a.r, b.r), mix(a.g, b.g), mix(a.b, b.b)};
  };
  for (Index i = 0; i < nx; ++i) {
    for (Index j = 0; j < ny; ++j) {
      Rgb c = cell_color(i, j);
      for (const auto& overlay : overlays) {
        if (overlay.style == CellOverlay::Style::fill && overlay.mask(i, j) != 0) c = blend(c, overlay.color, overlay.opacity);
      }
      const int x0 = static_cast<int>(i) * s, y0 = static_cast<int>(ny - 1 - j) * s;
      for (int y = y0; y < y0 + s; ++y) {
        for (int x = x0; x < x0 + s; ++x) image.set(x, y, c);
      }
    }
  }
  for (const auto& overlay : overlays) {
    if (overlay.style != CellOverlay::Style::outline) continue;
    const int w = std::min(s, overlay.thickness > 0 ? overlay.thickness : std::max(1, s / 8));
    auto marked = [&](Index i, Index j) {
      return i >= 0 && i < nx && j >= 0 && j < ny && overlay.mask(i, j) != 0;
    };
    for (Index i = 0; i < nx; ++i) {
      for (Index j = 0; j < ny; ++j) {
        if (!marked(i, j)) continue;
        const int x0 = static_cast<int>(i) * s, y0 = static_cast<int>(ny - 1 - j) * s;
        const bool left = !marked(i - 1, j), right = !marked(i + 1, j);
        const bool top = !marked(i, j + 1), bottom = !marked(i, j - 1);  // y grows upwards
        for (int dy = 0; dy < s; ++dy) {
          for (int dx = 0; dx < s; ++dx) {
            if ((left && dx < w) || (right && dx >= s - w) || (top && dy < w) || (bottom && dy >= s - w)) {
              image.set(x0 + dx, y0 + dy, overlay.color);
            }
          }
        }
      }
    }
  }
  return image;
}

/// Writes an image as PNG. Throws IoError naming the path when the file cannot be written.
inline void write_png(const std::string& path, const Image& image) {
  require(image.width > 0 && image.height > 0 &&
              image.pixels.size() == static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height) * 3,
          "write_png: image of ", image.width, "x", image.height, " has ", image.pixels.size(), " bytes");
  if (stbi_write_png(path.c_str(), image.width, image.height, 3, image.pixels.data(), image.width * 3) == 0) {
    throw IoError(message("write_png: cannot write '", path, "'"));
  }
}

/// Renders `values` with render_map and writes it as PNG.
inline void write_png(const std::string& path, const Matrix& values, const PngOptions& options = {},
                      std::span<const CellOverlay> overlays = {}) {
  write_png(path, render_map(values, options, overlays));
}

/// Renders a GridMap (visitation or inferred-constraint map) and writes it as PNG.
inline void write_png(const std::string& path, const metrics::GridMap& map, const PngOptions& options = {},
                      std::span<const CellOverlay> overlays = {}) {
  write_png(path, render_map(map.values, options, overlays));
}

/// Panels side by side, left to right, top-aligned, `gap` pixels of `background` between neighbours (and below
/// a panel lower than the tallest): width = sum of the panel widths + (n - 1) gap, height = the tallest panel.
/// Throws InvalidArgument for no panels, a negative gap, or a panel whose pixel buffer does not match its size.
[[nodiscard]] inline Image hstack(std::span<const Image> panels, int gap, Rgb background = Rgb{255, 255, 255}) {
  require(!panels.empty(), "hstack: no panels");
  require(gap >= 0, "hstack: gap must be non-negative, got ", gap);
  long width = 0;
  int height = 0;
  for (std::size_t k = 0; k < panels.size(); ++k) {
    const Image& p = panels[k];
    require(p.width > 0 && p.height > 0 &&
                p.pixels.size() == static_cast<std::size_t>(p.width) * static_cast<std::size_t>(p.height) * 3,
            "hstack: panel ", k, " of ", p.width, "x", p.height, " has ", p.pixels.size(), " bytes");
    width += static_cast<long>(p.width) + (k > 0 ? static_cast<long>(gap) : 0L);  // in long: no int overflow
    height = std::max(height, p.height);
  }
  require(width <= 65536, "hstack: image of ", width, " pixels width is too large");
  Image out;
  out.width = static_cast<int>(width);
  out.height = height;
  out.pixels.resize(static_cast<std::size_t>(out.width) * static_cast<std::size_t>(height) * 3);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < out.width; ++x) out.set(x, y, background);
  }
  int x0 = 0;
  for (const Image& p : panels) {
    for (int y = 0; y < p.height; ++y) {
      for (int x = 0; x < p.width; ++x) out.set(x0 + x, y, p.at(x, y));
    }
    x0 += p.width + gap;
  }
  return out;
}

}  // namespace dial::io
