// Line charts as SVG text: learning curves of several runs in a grid of panels, with reference lines (a budget,
// a target) and a legend. No dependency beyond the standard library; the same input gives the same bytes.
// Reference: SVG 1.1 (W3C, 2011), sections 9.6 (polyline), 10 (text) and 14.3 (clipping paths); the ticks are
// the 1-2-5 series of Heckbert, "Nice numbers for graph labels", Graphics Gems (1990).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "dial/core/error.hpp"

namespace dial::io {

enum class LineStyle { solid, dashed, dotted };

/// One curve: y against x, point by point. Every member has a default, so `{label, x, y}` is a whole series.
/// A point whose x or y is not finite (or, on a logarithmic axis, whose y is not positive) is a gap: the line
/// stops before it and starts again after it, and a point with gaps on both sides is drawn as a dot.
struct PlotSeries {
  std::string label{};  ///< legend text; empty: the series is not in the legend
  std::vector<double> x{};
  std::vector<double> y{};
  std::string color{};  ///< "#rrggbb"; empty: the panel palette's colour of the series' position among those without
  LineStyle style = LineStyle::solid;
};

/// A horizontal line across the panel at y (a budget, a target), labelled at its right end.
struct ReferenceLine {
  double y = 0.0;
  std::string label{};
  std::string color = "#555555";
};

struct PlotPanel {
  std::string title{};
  std::string x_label{};
  std::string y_label{};
  std::vector<PlotSeries> series{};
  std::vector<ReferenceLine> references{};
  bool log_y = false;  ///< decades on the y axis; non-positive values are gaps
  /// Fixed y range; NaN (the default): from the data and the reference lines. Points outside are clipped.
  double y_min = std::numeric_limits<double>::quiet_NaN();
  double y_max = std::numeric_limits<double>::quiet_NaN();
};

struct PlotOptions {
  static constexpr int kMinPanelWidth = 160;   ///< smallest panel_width svg_plot accepts
  static constexpr int kMinPanelHeight = 120;  ///< smallest panel_height svg_plot accepts
  std::string title{};      ///< above the whole figure; empty: none
  int columns = 2;          ///< panels per row, at least 1
  int panel_width = 440;    ///< pixels, at least kMinPanelWidth
  int panel_height = 300;   ///< pixels (without the legend), at least kMinPanelHeight
};

/// An axis range widened to tick values: lo <= ticks.front(), ticks.back() <= hi, ticks evenly spaced by `step`
/// (linear) or at powers of ten (logarithmic; then lo, hi and the ticks are the values, not their logs).
struct AxisTicks {
  double lo = 0.0;
  double hi = 1.0;
  double step = 1.0;  ///< linear: the tick spacing; logarithmic: decades between ticks
  std::vector<double> ticks;
};

/// The 1-2-5 series value nearest to `value` from above (value > 0): 1, 2, 5, 10, 20, ...
[[nodiscard]] inline double nice_step(double value) {
  require(std::isfinite(value) && value > 0.0, "nice_step: value must be positive and finite, got ", value);
  const double decade = std::pow(10.0, std::floor(std::log10(value)));
  const double f = value / decade;
  const double nice = f <= 1.0 + 1e-9 ? 1.0 : (f <= 2.0 + 1e-9 ? 2.0 : (f <= 5.0 + 1e-9 ? 5.0 : 10.0));
  return nice * decade;
}

/// The most ticks linear_ticks gives an axis.
inline constexpr double kMaxTicks = 10000.0;

/// Linear ticks for [lo, hi] with about `target` intervals: with `widen`, the range grows to the ticks around
/// it (lo and hi become ticks); without, it stays and only the ticks inside it are kept. A zero-width range is
/// widened around its value either way. Throws InvalidArgument for non-finite bounds, lo > hi, target < 1, or
/// ticks that would number more than kMaxTicks or not be distinct (a range narrower than about 1e-15 of its
/// magnitude, in many intervals).
[[nodiscard]] inline AxisTicks linear_ticks(double lo, double hi, int target = 5, bool widen = true) {
  require(std::isfinite(lo) && std::isfinite(hi), "linear_ticks: bounds must be finite, got ", lo, " and ", hi);
  require(lo <= hi, "linear_ticks: lo must not exceed hi, got ", lo, " > ", hi);
  require(target >= 1, "linear_ticks: target must be at least 1, got ", target);
  if (hi - lo <= 1e-12 * std::max(1.0, std::abs(lo))) {
    const double pad = lo == 0.0 ? 1.0 : 0.1 * std::abs(lo);
    lo -= pad;
    hi += pad;
  }
  AxisTicks axis;
  axis.step = nice_step((hi - lo) / target);
  const double first = std::floor(lo / axis.step + 1e-9);
  const double last = std::ceil(hi / axis.step - 1e-9);
  // Tick k is k * step for whole k: beyond 2^52 consecutive k are no longer distinct doubles (a range far
  // narrower than its magnitude, asked for many ticks), and a count beyond kMaxTicks is no axis.
  constexpr double kWholeLimit = 0x1.0p52;
  require(std::abs(first) <= kWholeLimit && std::abs(last) <= kWholeLimit && last - first <= kMaxTicks,
          "linear_ticks: [", lo, ", ", hi, "] in about ", target, " intervals needs ticks k * ", axis.step,
          " for k in [", first, ", ", last, "]: more than ", kMaxTicks,
          " ticks, or too narrow a range for its magnitude");
  axis.lo = widen ? first * axis.step : lo;
  axis.hi = widen ? last * axis.step : hi;
  const double tol = 1e-9 * axis.step;
  for (double k = first; k <= last + 0.5; k += 1.0) {
    const double t = k * axis.step;
    if (t < axis.lo - tol || t > axis.hi + tol) continue;
    axis.ticks.push_back(std::abs(t) < 1e-12 * axis.step ? 0.0 : t);
  }
  return axis;
}

/// Decade ticks covering [lo, hi] (both positive); at most about eight labelled decades, all within
/// [1e-307, 1e308] (values beyond, subnormal ones included, lie outside the axis and are clipped).
[[nodiscard]] inline AxisTicks log_ticks(double lo, double hi) {
  require(std::isfinite(lo) && std::isfinite(hi) && lo > 0.0 && hi > 0.0,
          "log_ticks: bounds must be positive and finite, got ", lo, " and ", hi);
  require(lo <= hi, "log_ticks: lo must not exceed hi, got ", lo, " > ", hi);
  // Decades stay within the normal doubles: 10^-308 and below round to subnormals or 0 (log10 = -inf), 10^309
  // overflows; data beyond the clamped axis are clipped like points outside a fixed range.
  constexpr double kMinDecade = -307.0, kMaxDecade = 308.0;
  double first = std::max(std::floor(std::log10(lo) + 1e-9), kMinDecade);
  double last = std::min(std::ceil(std::log10(hi) - 1e-9), kMaxDecade);
  if (last <= first) {
    if (first < kMaxDecade) {
      last = first + 1.0;
    } else {
      first = last - 1.0;
    }
  }
  AxisTicks axis;
  axis.step = std::max(1.0, std::ceil((last - first) / 8.0));
  first = std::floor(first / axis.step) * axis.step;
  last = std::ceil(last / axis.step) * axis.step;
  axis.lo = std::pow(10.0, std::max(first, kMinDecade));  // the axis ends at the clamp, the ticks within it
  axis.hi = std::pow(10.0, std::min(last, kMaxDecade));
  if (first < kMinDecade) first += axis.step;
  if (last > kMaxDecade) last -= axis.step;
  for (double e = first; e <= last + 0.5; e += axis.step) axis.ticks.push_back(std::pow(10.0, e));
  return axis;
}

/// A tick label: `value` with as many decimals as `step` needs, "k" / "M" for multiples of 10^3 / 10^6 when the
/// axis reaches 10^4 (10^7 for "M"; zero stays "0"), and powers of ten as "1e-5" outside [1e-3, 1e4] on a
/// logarithmic axis. Throws InvalidArgument for a step that is not positive and finite (linear axis) or a
/// value that is not (logarithmic axis).
[[nodiscard]] inline std::string tick_label(double value, double step, double axis_max_abs, bool logarithmic = false) {
  char buffer[64];
  if (logarithmic) {
    require(std::isfinite(value) && value > 0.0, "tick_label: a logarithmic tick must be positive and finite, got ",
            value);
    const double e = std::round(std::log10(value));
    if (e < -3.0 || e > 4.0) {
      std::snprintf(buffer, sizeof buffer, "1e%d", static_cast<int>(e));
    } else {
      std::snprintf(buffer, sizeof buffer, "%.*f", e < 0.0 ? static_cast<int>(-e) : 0, value);
    }
    return buffer;
  }
  require(std::isfinite(step) && step > 0.0, "tick_label: step must be positive and finite, got ", step);
  double scale = 1.0;
  const char* suffix = "";
  if (axis_max_abs >= 1e7 && step >= 1e5) {
    scale = 1e6;
    suffix = "M";
  } else if (axis_max_abs >= 1e4 && step >= 100.0) {
    scale = 1e3;
    suffix = "k";
  }
  const double scaled_step = step / scale;
  const int decimals = std::clamp(static_cast<int>(std::ceil(-std::log10(scaled_step) - 1e-9)), 0, 12);
  double v = value / scale;
  if (std::abs(v) < 0.5 * std::pow(10.0, -decimals)) v = 0.0;  // no "-0.0" for a rounding residue
  if (v == 0.0 && *suffix != '\0') return "0";                    // "0", not "0k"
  std::snprintf(buffer, sizeof buffer, "%.*f%s", decimals, v, suffix);
  return buffer;
}

namespace detail {

/// Offset of the first byte of `text` that is not valid UTF-8 or starts a character XML 1.0 forbids (C0
/// controls other than tab, LF and CR; U+FFFE, U+FFFF); npos when the whole text may go into an XML document.
[[nodiscard]] inline std::size_t invalid_xml_text_at(std::string_view text) noexcept {
  std::size_t i = 0;
  while (i < text.size()) {
    const auto b = static_cast<unsigned char>(text[i]);
    if (b < 0x80) {
      if (b < 0x20 && b != '\t' && b != '\n' && b != '\r') return i;
      ++i;
      continue;
    }
    std::size_t length = 0;
    std::uint32_t code = 0, minimum = 0;
    if (b >= 0xC2 && b <= 0xDF) {
      length = 2, code = b & 0x1Fu, minimum = 0x80;
    } else if (b >= 0xE0 && b <= 0xEF) {
      length = 3, code = b & 0x0Fu, minimum = 0x800;
    } else if (b >= 0xF0 && b <= 0xF4) {
      length = 4, code = b & 0x07u, minimum = 0x10000;
    } else {
      return i;  // a continuation byte, an overlong lead (0xC0, 0xC1) or beyond U+10FFFF
    }
    if (text.size() - i < length) return i;
    for (std::size_t k = 1; k < length; ++k) {
      const auto c = static_cast<unsigned char>(text[i + k]);
      if ((c & 0xC0u) != 0x80u) return i;
      code = (code << 6) | (c & 0x3Fu);
    }
    if (code < minimum || code > 0x10FFFF || (code >= 0xD800 && code <= 0xDFFF) || code == 0xFFFE || code == 0xFFFF) {
      return i;
    }
    i += length;
  }
  return std::string_view::npos;
}

/// `text` with every byte outside printable ASCII written as \xNN (for error messages).
inline std::string printable(std::string_view text) {
  std::string out;
  for (const char c : text) {
    const auto b = static_cast<unsigned char>(c);
    if (b >= 0x20 && b < 0x7F && c != '\\') {
      out += c;
    } else {
      constexpr const char* kHex = "0123456789abcdef";
      out += "\\x";
      out += kHex[b >> 4];
      out += kHex[b & 0x0Fu];
    }
  }
  return out;
}

/// Appends `text` XML-escaped. Throws InvalidArgument naming the text when it is not valid UTF-8 or holds a
/// character that XML 1.0 does not allow (a control character such as \x01): no escape makes it a valid SVG.
inline void append_xml_escaped(std::string& out, std::string_view text) {
  const std::size_t bad = invalid_xml_text_at(text);
  if (bad != std::string_view::npos) {
    throw InvalidArgument(message("svg_plot: text '", printable(text), "' holds invalid UTF-8 or a character XML ",
                                  "does not allow at byte ", bad));
  }
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += c;
    }
  }
}

inline void append_coordinate(std::string& out, double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.2f", v);
  out += buffer;
}

inline bool valid_color(std::string_view c) {
  if (c.size() != 7 || c[0] != '#') return false;
  return std::all_of(c.begin() + 1, c.end(), [](char h) {
    return (h >= '0' && h <= '9') || (h >= 'a' && h <= 'f') || (h >= 'A' && h <= 'F');
  });
}

/// matplotlib's "tab10" colours, in order.
inline constexpr const char* kPalette[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
                                           "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};

/// Approximate advance of `text` in pixels at `size` px of a sans-serif font (for layout only).
inline double text_width(std::string_view text, double size) { return 0.56 * size * static_cast<double>(text.size()); }

struct Legend {
  struct Entry {
    std::string label;
    std::string color;
    LineStyle style;
  };
  std::vector<Entry> entries;
  std::vector<std::pair<double, int>> placed;  // x offset, row, per entry
};

inline const char* dash_array(LineStyle style) {
  switch (style) {
    case LineStyle::dashed: return " stroke-dasharray=\"6 4\"";
    case LineStyle::dotted: return " stroke-dasharray=\"1.5 3\"";
    case LineStyle::solid: break;
  }
  return "";
}

inline bool usable(double x, double y, bool log_y) {
  return std::isfinite(x) && std::isfinite(y) && (!log_y || y > 0.0);
}

struct Coordinate {
  const char* name;
  double value;
};

/// Appends the start tag `<tag name="value" ...` of numeric attributes, then `attributes` (with a leading
/// space); the caller closes it.
inline void open_element(std::string& svg, std::string_view tag, std::initializer_list<Coordinate> coordinates,
                         std::string_view attributes) {
  svg += '<';
  svg += tag;
  for (const Coordinate& c : coordinates) {
    svg += ' ';
    svg += c.name;
    svg += "=\"";
    append_coordinate(svg, c.value);
    svg += '"';
  }
  svg += attributes;
}

/// Appends an empty element, `<tag .../>`.
inline void append_element(std::string& svg, std::string_view tag, std::initializer_list<Coordinate> coordinates,
                           std::string_view attributes) {
  open_element(svg, tag, coordinates, attributes);
  svg += "/>\n";
}

inline void append_line(std::string& svg, double x1, double y1, double x2, double y2, std::string_view attributes) {
  append_element(svg, "line", {{"x1", x1}, {"y1", y1}, {"x2", x2}, {"y2", y2}}, attributes);
}

/// Appends `<text x y ...>text</text>`, the text XML-escaped.
inline void append_text(std::string& svg, double x, double y, std::string_view attributes, std::string_view text) {
  open_element(svg, "text", {{"x", x}, {"y", y}}, attributes);
  svg += '>';
  append_xml_escaped(svg, text);
  svg += "</text>\n";
}

}  // namespace detail

/// Colour i of the palette that series without a colour take in turn (matplotlib's "tab10", repeating).
[[nodiscard]] inline const char* palette_color(std::size_t i) noexcept {
  return detail::kPalette[i % std::size(detail::kPalette)];
}

/// The panels as one SVG document (panels left to right, then top to bottom). Throws InvalidArgument for no
/// panel, a layout value out of range, a malformed colour, a non-finite reference line (non-positive on a log
/// axis), a fixed range that is empty or reversed, a panel without a single point or line to draw, data or a
/// range too wide for a finite linear axis (values near +-1e308; the message names the series holding the
/// extremes), or a title or label that is not valid UTF-8 or holds a control character other than tab, LF and CR, and
/// DimensionError when a series' x and y differ in length; each message names the panel and the series.
[[nodiscard]] inline std::string svg_plot(std::span<const PlotPanel> panels, const PlotOptions& options = {}) {
  require(!panels.empty(), "svg_plot: at least one panel is needed");
  require(options.columns >= 1, "svg_plot: columns must be at least 1, got ", options.columns);
  require(options.panel_width >= PlotOptions::kMinPanelWidth, "svg_plot: panel_width must be at least ",
          PlotOptions::kMinPanelWidth, " pixels, got ", options.panel_width);
  require(options.panel_height >= PlotOptions::kMinPanelHeight, "svg_plot: panel_height must be at least ",
          PlotOptions::kMinPanelHeight, " pixels, got ", options.panel_height);
  constexpr double kFont = 12.0;
  constexpr double kLeft = 62.0, kRight = 16.0, kTop = 30.0, kBottom = 44.0, kLegendRow = 18.0;
  const double width = options.panel_width;

  // Validation, data ranges and legends first: a panel's height depends on its legend's rows.
  struct Layout {
    AxisTicks x, y;
    detail::Legend legend;
    std::vector<std::string> colors;
  };
  std::vector<Layout> layouts(panels.size());
  int legend_rows = 0;
  for (std::size_t p = 0; p < panels.size(); ++p) {
    const PlotPanel& panel = panels[p];
    const std::string name = panel.title.empty() ? "panel " + std::to_string(p) : "panel '" + panel.title + "'";
    double x_lo = std::numeric_limits<double>::infinity(), x_hi = -x_lo, y_lo = x_lo, y_hi = -x_lo;
    // Where each extreme comes from (a series index, or one of the k* sources), for the messages below.
    constexpr std::size_t kReference = std::numeric_limits<std::size_t>::max(), kYMin = kReference - 1,
                          kYMax = kReference - 2;
    std::size_t x_lo_from = 0, x_hi_from = 0, y_lo_from = 0, y_hi_from = 0;
    const auto source = [&](std::size_t from) {
      if (from == kReference) return std::string("a reference line");
      if (from == kYMin) return std::string("y_min");
      if (from == kYMax) return std::string("y_max");
      if (from >= panel.series.size()) return std::string("no series");
      return message("series ", from, " ('", panel.series[from].label, "')");
    };
    std::size_t automatic = 0;
    Layout& layout = layouts[p];
    for (std::size_t s = 0; s < panel.series.size(); ++s) {
      const PlotSeries& series = panel.series[s];
      if (series.x.size() != series.y.size()) {
        throw DimensionError(message("svg_plot: ", name, ", series ", s, " ('", series.label, "') has ",
                                     series.x.size(), " x values and ", series.y.size(), " y values"));
      }
      if (!series.color.empty()) {
        require(detail::valid_color(series.color), "svg_plot: ", name, ", series ", s, " ('", series.label,
                "'): colour '", series.color, "' is not of the form #rrggbb");
      }
      layout.colors.push_back(series.color.empty() ? std::string(palette_color(automatic++)) : series.color);
      for (std::size_t i = 0; i < series.x.size(); ++i) {
        if (!detail::usable(series.x[i], series.y[i], panel.log_y)) continue;
        if (series.x[i] < x_lo) x_lo_from = s;
        if (series.x[i] > x_hi) x_hi_from = s;
        if (series.y[i] < y_lo) y_lo_from = s;
        if (series.y[i] > y_hi) y_hi_from = s;
        x_lo = std::min(x_lo, series.x[i]);
        x_hi = std::max(x_hi, series.x[i]);
        y_lo = std::min(y_lo, series.y[i]);
        y_hi = std::max(y_hi, series.y[i]);
      }
      if (!series.label.empty()) layout.legend.entries.push_back({series.label, layout.colors.back(), series.style});
    }
    for (const ReferenceLine& line : panel.references) {
      require(std::isfinite(line.y) && (!panel.log_y || line.y > 0.0), "svg_plot: ", name, ", reference line '",
              line.label, "' must be at a finite", panel.log_y ? ", positive" : "", " y, got ", line.y);
      require(detail::valid_color(line.color), "svg_plot: ", name, ", reference line '", line.label, "': colour '",
              line.color, "' is not of the form #rrggbb");
      if (line.y < y_lo) y_lo_from = kReference;
      if (line.y > y_hi) y_hi_from = kReference;
      y_lo = std::min(y_lo, line.y);
      y_hi = std::max(y_hi, line.y);
    }
    require(y_lo <= y_hi, "svg_plot: ", name, " has no finite point", panel.log_y ? " with a positive y" : "",
            " and no reference line to draw");
    if (!(x_lo <= x_hi)) x_lo = x_hi = 0.0;  // reference lines only
    const bool fixed_lo = !std::isnan(panel.y_min), fixed_hi = !std::isnan(panel.y_max);
    if (fixed_lo) {
      require(std::isfinite(panel.y_min) && (!panel.log_y || panel.y_min > 0.0), "svg_plot: ", name,
              ": y_min must be finite", panel.log_y ? " and positive" : "", ", got ", panel.y_min);
      y_lo = panel.y_min;
      y_lo_from = kYMin;
    }
    if (fixed_hi) {
      require(std::isfinite(panel.y_max), "svg_plot: ", name, ": y_max must be finite, got ", panel.y_max);
      y_hi = panel.y_max;
      y_hi_from = kYMax;
    }
    if (fixed_lo || fixed_hi) {
      require(y_lo < y_hi, "svg_plot: ", name, ": the y range [", y_lo, ", ", y_hi, "] is empty or reversed");
    }
    // A linear axis needs a finite width, also once widened around a single value or to round ticks on y: data
    // near +-1e308 have none (linear_ticks refuses an infinite width; a widened end may overflow).
    const auto too_wide = [&](char axis, double lo, double hi, std::size_t lo_from, std::size_t hi_from) {
      return InvalidArgument(message("svg_plot: ", name, ": the ", axis, " values span [", lo, ", ", hi,
                                     "] (lowest in ", source(lo_from), ", highest in ", source(hi_from),
                                     "), too wide for a finite axis"));
    };
    try {
      layout.x = linear_ticks(x_lo, x_hi, 5, /*widen=*/false);  // x spans the data, y widens to round ticks
    } catch (const InvalidArgument&) {
      throw too_wide('x', x_lo, x_hi, x_lo_from, x_hi_from);
    }
    try {
      layout.y = panel.log_y ? log_ticks(y_lo, y_hi) : linear_ticks(y_lo, y_hi, 5);
    } catch (const InvalidArgument&) {
      throw too_wide('y', y_lo, y_hi, y_lo_from, y_hi_from);
    }
    if (fixed_lo) layout.y.lo = y_lo;
    if (fixed_hi) layout.y.hi = y_hi;
    if (!std::isfinite(layout.x.hi - layout.x.lo)) throw too_wide('x', x_lo, x_hi, x_lo_from, x_hi_from);
    if (!std::isfinite(layout.y.hi - layout.y.lo)) throw too_wide('y', y_lo, y_hi, y_lo_from, y_hi_from);
    std::erase_if(layout.y.ticks, [&](double t) {
      const double tol = 1e-9 * std::max(std::abs(layout.y.lo), std::abs(layout.y.hi));
      return t < layout.y.lo - tol || t > layout.y.hi + tol;
    });
    // Legend entries flow left to right under the x label, wrapping at the panel's width.
    double cursor = 0.0;
    int row = layout.legend.entries.empty() ? 0 : 1;
    for (const auto& entry : layout.legend.entries) {
      const double w = 30.0 + detail::text_width(entry.label, kFont - 1.0) + 14.0;
      if (cursor > 0.0 && cursor + w > width - kLeft - kRight) {
        cursor = 0.0;
        ++row;
      }
      layout.legend.placed.emplace_back(cursor, row - 1);
      cursor += w;
    }
    legend_rows = std::max(legend_rows, row);
  }

  const int columns = std::min<int>(options.columns, static_cast<int>(panels.size()));
  const int rows = static_cast<int>((panels.size() + columns - 1) / columns);
  const double cell_height = options.panel_height + legend_rows * kLegendRow;
  const double title_height = options.title.empty() ? 0.0 : 30.0;
  const double total_width = columns * width;
  const double total_height = title_height + rows * cell_height;

  std::string svg;
  svg.reserve(4096 + panels.size() * 8192);
  using detail::append_element, detail::append_line, detail::append_text;
  auto num = [&svg](double v) { detail::append_coordinate(svg, v); };
  svg += "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"";
  num(total_width);
  svg += "\" height=\"";
  num(total_height);
  svg += "\" viewBox=\"0 0 ";
  num(total_width);
  svg += ' ';
  num(total_height);
  svg += "\" font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\" font-size=\"12\">\n";
  svg += "<rect width=\"100%\" height=\"100%\" fill=\"#ffffff\"/>\n";
  if (!options.title.empty()) {
    append_text(svg, total_width / 2.0, 20.0, " text-anchor=\"middle\" font-size=\"15\" font-weight=\"bold\"",
                options.title);
  }

  for (std::size_t p = 0; p < panels.size(); ++p) {
    const PlotPanel& panel = panels[p];
    const Layout& layout = layouts[p];
    const double ox = static_cast<double>(p % columns) * width;
    const double oy = title_height + static_cast<double>(p / columns) * cell_height;
    const double left = ox + kLeft, right = ox + width - kRight;
    const double top = oy + kTop, bottom = oy + options.panel_height - kBottom;
    const double xr = layout.x.hi - layout.x.lo;
    auto px = [&](double x) { return left + (x - layout.x.lo) / xr * (right - left); };
    const double ylo = panel.log_y ? std::log10(layout.y.lo) : layout.y.lo;
    const double yhi = panel.log_y ? std::log10(layout.y.hi) : layout.y.hi;
    auto py = [&](double y) {
      const double v = panel.log_y ? std::log10(y) : y;
      return bottom - (v - ylo) / (yhi - ylo) * (bottom - top);
    };
    const std::string clip = "dial-clip-" + std::to_string(p);
    svg += "<g>\n<clipPath id=\"" + clip + "\">";
    const auto area = {detail::Coordinate{"x", left}, {"y", top}, {"width", right - left}, {"height", bottom - top}};
    append_element(svg, "rect", area, "");
    svg += "</clipPath>\n";
    if (!panel.title.empty()) {
      append_text(svg, (left + right) / 2.0, oy + 18.0, " text-anchor=\"middle\" font-size=\"13\" font-weight=\"bold\"",
                  panel.title);
    }
    // Grid lines and tick labels.
    const double x_abs = std::max(std::abs(layout.x.lo), std::abs(layout.x.hi));
    for (double t : layout.x.ticks) {
      append_line(svg, px(t), top, px(t), bottom, " stroke=\"#e5e5e5\"");
      append_text(svg, px(t), bottom + 15.0, " text-anchor=\"middle\"", tick_label(t, layout.x.step, x_abs));
    }
    const double y_abs = std::max(std::abs(layout.y.lo), std::abs(layout.y.hi));
    for (double t : layout.y.ticks) {
      append_line(svg, left, py(t), right, py(t), " stroke=\"#e5e5e5\"");
      append_text(svg, left - 5.0, py(t) + 4.0, " text-anchor=\"end\"",
                  tick_label(t, layout.y.step, y_abs, panel.log_y));
    }
    append_element(svg, "rect", area, " fill=\"none\" stroke=\"#333333\"");
    if (!panel.x_label.empty()) {
      append_text(svg, (left + right) / 2.0, bottom + 32.0, " text-anchor=\"middle\"", panel.x_label);
    }
    if (!panel.y_label.empty()) {
      svg += "<text transform=\"translate(";
      num(ox + 14.0);
      svg += ' ';
      num((top + bottom) / 2.0);
      svg += ") rotate(-90)\" text-anchor=\"middle\">";
      detail::append_xml_escaped(svg, panel.y_label);
      svg += "</text>\n";
    }
    // Reference lines, the series, then the reference labels over them, clipped to the plot area.
    svg += "<g clip-path=\"url(#" + clip + ")\">\n";
    for (const ReferenceLine& line : panel.references) {
      append_line(svg, left, py(line.y), right, py(line.y),
                  " stroke=\"" + line.color + "\" stroke-width=\"1.5\" stroke-dasharray=\"8 3 2 3\"");
    }
    for (std::size_t s = 0; s < panel.series.size(); ++s) {
      const PlotSeries& series = panel.series[s];
      const std::string& color = layout.colors[s];
      const std::size_t n = series.x.size();
      std::size_t i = 0;
      while (i < n) {
        while (i < n && !detail::usable(series.x[i], series.y[i], panel.log_y)) ++i;
        const std::size_t start = i;
        while (i < n && detail::usable(series.x[i], series.y[i], panel.log_y)) ++i;
        if (start == i) break;
        if (i - start == 1) {
          append_element(svg, "circle", {{"cx", px(series.x[start])}, {"cy", py(series.y[start])}, {"r", 2.0}},
                         " fill=\"" + color + "\"");
          continue;
        }
        svg += "<polyline fill=\"none\" stroke=\"" + color + "\" stroke-width=\"1.5\" stroke-linejoin=\"round\"";
        svg += detail::dash_array(series.style);
        svg += " points=\"";
        for (std::size_t k = start; k < i; ++k) {
          if (k > start) svg += ' ';
          num(px(series.x[k]));
          svg += ',';
          num(py(series.y[k]));
        }
        svg += "\"/>\n";
      }
    }
    for (const ReferenceLine& line : panel.references) {  // on a white box, readable over the curves
      if (line.label.empty()) continue;
      const double w = detail::text_width(line.label, 11.0) + 6.0;
      append_element(svg, "rect", {{"x", right - 1.0 - w}, {"y", py(line.y) - 15.0}, {"width", w}, {"height", 14.0}},
                     " fill=\"#ffffff\" fill-opacity=\"0.85\"");
      append_text(svg, right - 4.0, py(line.y) - 4.0,
                  " text-anchor=\"end\" font-size=\"11\" fill=\"" + line.color + "\"", line.label);
    }
    svg += "</g>\n";
    // Legend under the x label.
    for (std::size_t e = 0; e < layout.legend.entries.size(); ++e) {
      const auto& entry = layout.legend.entries[e];
      const double ex = left + layout.legend.placed[e].first;
      const double ey = oy + options.panel_height + layout.legend.placed[e].second * kLegendRow + 4.0;
      append_line(svg, ex, ey, ex + 24.0, ey,
                  " stroke=\"" + entry.color + "\" stroke-width=\"2\"" + detail::dash_array(entry.style));
      append_text(svg, ex + 30.0, ey + 4.0, " font-size=\"11\"", entry.label);
    }
    svg += "</g>\n";
  }
  svg += "</svg>\n";
  return svg;
}

/// svg_plot written to `path` (created or truncated). Throws as svg_plot, and IoError when the file cannot be
/// written.
inline void write_svg_plot(const std::string& path, std::span<const PlotPanel> panels,
                           const PlotOptions& options = {}) {
  const std::string svg = svg_plot(panels, options);
  std::ofstream out(path, std::ios::out | std::ios::trunc | std::ios::binary);
  if (!out) throw IoError(message("write_svg_plot: cannot create '", path, "'"));
  out.write(svg.data(), static_cast<std::streamsize>(svg.size()));
  out.close();
  if (!out) throw IoError(message("write_svg_plot: writing '", path, "' failed"));
}

}  // namespace dial::io
