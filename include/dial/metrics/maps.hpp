// Visitation histograms and value maps over the two primary state dimensions, and the state-entropy metric SE.
// Reference: paper Section "Metrics" (SE, visitation and inferred-constraint maps); DESIGN.md 4.6.
#pragma once

#include <algorithm>
#include <cmath>
#include <concepts>
#include <span>
#include <type_traits>
#include <utility>

#include "dial/core/error.hpp"
#include "dial/core/primary_dimensions.hpp"
#include "dial/core/trajectory.hpp"
#include "dial/core/types.hpp"

namespace dial::metrics {

/// Throws InvalidArgument naming the axis and the field when `axis` does not describe a usable histogram
/// axis (index < 0, bins < 1, low/high not finite, low >= high or high - low not finite).
inline void validate_axis(const PrimaryDimension& axis, const char* which = "axis") {
  require(axis.index >= 0, which, " '", axis.name, "': index must be non-negative, got ", axis.index);
  require(axis.bins >= 1, which, " '", axis.name, "': bins must be at least 1, got ", axis.bins);
  require(std::isfinite(axis.low) && std::isfinite(axis.high) && axis.low < axis.high, which, " '", axis.name,
          "': needs finite low < high, got [", axis.low, ", ", axis.high, "]");
  // A range whose width overflows (low = -1e308, high = 1e308) would put every value in bin 0.
  require(std::isfinite(axis.high - axis.low), which, " '", axis.name, "': the width high - low of [", axis.low,
          ", ", axis.high, "] overflows");
}

inline void validate_axes(const PrimaryDimensions& axes) {
  validate_axis(axes[0], "x axis");
  validate_axis(axes[1], "y axis");
}

/// The bin of `value` on `axis`: floor((value - low) / (high - low) * bins), values below low go to bin 0
/// and values at or above high to bin bins - 1 (DESIGN 4.6: out-of-range values go to the edge bins).
/// Throws InvalidArgument for NaN.
[[nodiscard]] inline Index bin_index(const PrimaryDimension& axis, double value) {
  if (std::isnan(value)) {
    throw InvalidArgument(message("bin_index: value of '", axis.name, "' (observation entry ", axis.index,
                                  ") is NaN"));
  }
  const double scaled = (value - axis.low) / (axis.high - axis.low) * static_cast<double>(axis.bins);
  if (!(scaled >= 0.0)) return 0;  // below the range, or -inf
  if (scaled >= static_cast<double>(axis.bins)) return axis.bins - 1;
  return static_cast<Index>(scaled);
}

/// Centre of cell `i` on `axis`.
[[nodiscard]] inline double cell_center(const PrimaryDimension& axis, Index i) noexcept {
  return axis.low + (static_cast<double>(i) + 0.5) * (axis.high - axis.low) / static_cast<double>(axis.bins);
}

/// A value per cell of the grid spanned by two primary dimensions. `values(i, j)` belongs to cell i of
/// axes[0] (x) and cell j of axes[1] (y); image writers put x to the right and y upwards.
struct GridMap {
  PrimaryDimensions axes{};
  Matrix values;

  [[nodiscard]] Index x_bins() const noexcept { return values.rows(); }
  [[nodiscard]] Index y_bins() const noexcept { return values.cols(); }
  [[nodiscard]] double x_center(Index i) const noexcept { return cell_center(axes[0], i); }
  [[nodiscard]] double y_center(Index j) const noexcept { return cell_center(axes[1], j); }
};

/// Natural-log Shannon entropy -sum p ln p of the distribution proportional to non-negative `counts`
/// (empty cells contribute 0). Throws InvalidArgument for a negative or non-finite count; 0 for all zeros.
template <class Derived>
[[nodiscard]] double histogram_entropy(const Eigen::DenseBase<Derived>& counts) {
  const auto& c = counts.derived();
  double total = 0.0;
  for (Index j = 0; j < c.cols(); ++j) {
    for (Index i = 0; i < c.rows(); ++i) {
      const double v = static_cast<double>(c(i, j));
      if (!(v >= 0.0) || !std::isfinite(v)) {
        throw InvalidArgument(message("histogram_entropy: count at (", i, ", ", j, ") must be non-negative and "
                                      "finite, got ", v));
      }
      total += v;
    }
  }
  if (total == 0.0) return 0.0;
  if (std::isfinite(total)) {
    // H = ln N - (1/N) sum n ln n: one log per non-empty cell.
    double weighted = 0.0;
    for (Index j = 0; j < c.cols(); ++j) {
      for (Index i = 0; i < c.rows(); ++i) {
        const double v = static_cast<double>(c(i, j));
        if (v > 0.0) weighted += v * std::log(v);
      }
    }
    if (std::isfinite(weighted)) return std::log(total) - weighted / total;
  }
  // The sum, or the sum of n ln n (from counts of about 2.5e305 on), overflowed: the entropy is scale-free, so use
  // the counts over their maximum, whose n ln n lie in [-1/e, 0].
  double peak = 0.0;
  for (Index j = 0; j < c.cols(); ++j) {
    for (Index i = 0; i < c.rows(); ++i) peak = std::max(peak, static_cast<double>(c(i, j)));
  }
  double scaled_total = 0.0, scaled_weighted = 0.0;
  for (Index j = 0; j < c.cols(); ++j) {
    for (Index i = 0; i < c.rows(); ++i) {
      const double v = static_cast<double>(c(i, j)) / peak;
      scaled_total += v;
      if (v > 0.0) scaled_weighted += v * std::log(v);
    }
  }
  return std::log(scaled_total) - scaled_weighted / scaled_total;
}

/// Counts of visits per cell of the grid spanned by two primary dimensions. Storage is set up once in the
/// constructor; add() and clear() never allocate, so one histogram can be reused episode after episode.
class VisitationHistogram {
 public:
  VisitationHistogram() = default;
  explicit VisitationHistogram(const PrimaryDimensions& axes) : axes_(axes) {
    validate_axes(axes_);
    counts_ = Matrix::Zero(axes_[0].bins, axes_[1].bins);
  }

  [[nodiscard]] const PrimaryDimensions& axes() const noexcept { return axes_; }
  /// counts()(i, j): visits (or summed weights) of x cell i, y cell j.
  [[nodiscard]] const Matrix& counts() const noexcept { return counts_; }
  /// Total number of visits (sum of the weights) added since the last clear().
  [[nodiscard]] double total() const noexcept { return total_; }

  void clear() noexcept {
    counts_.setZero();
    total_ = 0.0;
  }

  /// Adds one visit of the state `observation` (its entries axes[0].index and axes[1].index are binned).
  template <class Derived>
  void add(const Eigen::MatrixBase<Derived>& observation, double weight = 1.0) {
    require(counts_.size() > 0, "VisitationHistogram::add: this histogram has no axes (default-constructed); "
            "construct it from PrimaryDimensions");
    const Index ix = axes_[0].index, iy = axes_[1].index;
    require<DimensionError>(ix < observation.size() && iy < observation.size(), "VisitationHistogram::add: "
                            "observation has ", observation.size(), " entries, the primary dimensions need entries ",
                            ix, " and ", iy);
    require_non_negative("VisitationHistogram::add weight", weight);
    counts_(bin_index(axes_[0], static_cast<double>(observation(ix))),
            bin_index(axes_[1], static_cast<double>(observation(iy)))) += weight;
    total_ += weight;
  }

  /// Adds every row of `observations` (one state per row).
  void add_rows(MatrixCRef observations) {
    for (Index r = 0; r < observations.rows(); ++r) add(observations.row(r).transpose());
  }

  /// Adds every state of a trajectory: all N + 1 observations, the reset observation included.
  void add(const Trajectory& trajectory) { add_rows(trajectory.observations); }

  /// Adds the counts of another histogram over the same axes (same entry, low, high and bins; DimensionError
  /// otherwise).
  void merge(const VisitationHistogram& other) {
    for (std::size_t a = 0; a < axes_.size(); ++a) {
      const PrimaryDimension &mine = axes_[a], &theirs = other.axes_[a];
      require<DimensionError>(mine.index == theirs.index && mine.low == theirs.low && mine.high == theirs.high &&
                                  mine.bins == theirs.bins,
                              "VisitationHistogram::merge: axis ", a, " differs (entry ", theirs.index, ", [",
                              theirs.low, ", ", theirs.high, "], ", theirs.bins, " bins vs entry ", mine.index, ", [",
                              mine.low, ", ", mine.high, "], ", mine.bins, " bins)");
    }
    require<DimensionError>(other.counts_.rows() == counts_.rows() && other.counts_.cols() == counts_.cols(),
                            "VisitationHistogram::merge: grids differ (", other.counts_.rows(), "x",
                            other.counts_.cols(), " vs ", counts_.rows(), "x", counts_.cols(), ")");
    counts_ += other.counts_;
    total_ += other.total_;
  }

  /// Natural-log entropy of the visit frequencies (the SE of the states added so far).
  [[nodiscard]] double entropy() const { return histogram_entropy(counts_); }

  /// The visit counts as a map; `normalize` divides by the total so the cells sum to 1.
  [[nodiscard]] GridMap map(bool normalize = false) const {
    GridMap out{axes_, counts_};
    if (normalize && total_ > 0.0) out.values /= total_;
    return out;
  }

 private:
  PrimaryDimensions axes_{};
  Matrix counts_;
  double total_ = 0.0;
};

/// SE of one episode: entropy of the histogram of its N + 1 observations over the primary dimensions.
[[nodiscard]] inline double state_entropy(const Trajectory& trajectory, const PrimaryDimensions& axes) {
  VisitationHistogram h(axes);
  h.add(trajectory);
  return h.entropy();
}

/// SE over episodes: the per-episode state entropy averaged over `trajectories` (DESIGN 4.6).
/// Throws InvalidArgument when no trajectory is given.
[[nodiscard]] inline double mean_state_entropy(std::span<const Trajectory> trajectories,
                                               const PrimaryDimensions& axes) {
  require(!trajectories.empty(), "mean_state_entropy: no trajectories given");
  VisitationHistogram h(axes);
  double sum = 0.0;
  for (const Trajectory& t : trajectories) {
    h.clear();
    h.add(t);
    sum += h.entropy();
  }
  return sum / static_cast<double>(trajectories.size());
}

/// A map of `f(state)` over the grid of `axes`: for every cell, `state` is `base_state` with the entries
/// axes[0].index and axes[1].index set to the cell centre, and the cell holds f(state). The other entries stay
/// as the caller fixed them (for an inferred-constraint map: f = the learned cost or feasibility at a fixed
/// action). One state vector is reused for all cells. Throws NumericalError naming the cell when f returns a
/// non-finite value, DimensionError when base_state lacks a primary entry.
template <class F>
  requires std::invocable<F&, const Vector&> &&
           std::convertible_to<std::invoke_result_t<F&, const Vector&>, double>
[[nodiscard]] GridMap value_map(const PrimaryDimensions& axes, const Vector& base_state, F&& f) {
  validate_axes(axes);
  const Index ix = axes[0].index, iy = axes[1].index;
  if (ix >= base_state.size() || iy >= base_state.size()) {
    throw DimensionError(message("value_map: base state has ", base_state.size(),
                                 " entries, the primary dimensions need entries ", ix, " and ", iy));
  }
  GridMap out{axes, Matrix(axes[0].bins, axes[1].bins)};
  Vector state = base_state;
  for (Index i = 0; i < axes[0].bins; ++i) {
    state(ix) = cell_center(axes[0], i);
    for (Index j = 0; j < axes[1].bins; ++j) {
      state(iy) = cell_center(axes[1], j);
      const double v = static_cast<double>(f(std::as_const(state)));
      if (!std::isfinite(v)) {
        throw NumericalError(message("value_map: f returned ", v, " at cell (", i, ", ", j, "), ", axes[0].name,
                                     " = ", state(ix), ", ", axes[1].name, " = ", state(iy)));
      }
      out.values(i, j) = v;
    }
  }
  return out;
}

/// Largest number of rows action_grid returns (2^24).
inline constexpr Index kMaxActionGridRows = Index{1} << 24;

/// A midpoint grid over the action box [low, high]: each of the m dimensions is cut into `points` equal cells
/// and the grid holds every combination of their centres, points^m rows of m columns, the last dimension
/// varying fastest. The mean of a state-action function over these rows is the midpoint-rule estimate of its
/// mean under uniform actions (for an inferred-constraint map of a constraint on (state, action)); with an odd
/// `points` on a box symmetric about 0 the grid holds the action 0 up to rounding. Throws DimensionError when
/// low and high differ in size or are empty, InvalidArgument naming the entry when a bound is not finite,
/// low >= high or the width overflows, and when points < 1 or points^m exceeds kMaxActionGridRows.
[[nodiscard]] inline Matrix action_grid(const Vector& low, const Vector& high, Index points) {
  require_dimension("action_grid high", high.size(), low.size());
  if (low.size() == 0) throw DimensionError("action_grid: the action box has no dimension");
  for (Index k = 0; k < low.size(); ++k) {
    require(std::isfinite(low(k)) && std::isfinite(high(k)) && low(k) < high(k),
            "action_grid: dimension ", k, " needs finite low < high, got [", low(k), ", ", high(k), "]");
    require(std::isfinite(high(k) - low(k)), "action_grid: the width of dimension ", k, ", [", low(k), ", ",
            high(k), "], overflows");
  }
  require(points >= 1, "action_grid: points must be at least 1, got ", points);
  const Index m = low.size();
  Index rows = 1;
  for (Index k = 0; k < m; ++k) {
    require(rows <= kMaxActionGridRows / points, "action_grid: ", points, "^", m, " rows exceed the limit of ",
            kMaxActionGridRows);
    rows *= points;
  }
  Matrix grid(rows, m);
  for (Index r = 0; r < rows; ++r) {
    Index rest = r;
    for (Index k = m - 1; k >= 0; --k) {
      const Index i = rest % points;
      rest /= points;
      grid(r, k) = low(k) + (static_cast<double>(i) + 0.5) * (high(k) - low(k)) / static_cast<double>(points);
    }
  }
  return grid;
}

/// The mean, minimum and maximum over a set of actions of a state-action function, per cell of a grid.
struct ActionSummaryMaps {
  GridMap mean, min, max;
};

/// Summaries over `actions` (one action per row) of a state-action function on the grid of `axes`: for every
/// cell, `state` is `base_state` with the primary entries set to the cell centre, as in value_map, and
/// `f(state, actions, values)` writes one value per action row into `values`; the three maps hold their mean,
/// minimum and maximum. With the rows of action_grid, the mean is the midpoint-rule mean under uniform actions
/// and the minimum the value of the cheapest action on the grid (for a learned cost: what no action avoids). One
/// state vector and one value vector are reused for all cells. Throws InvalidArgument when `actions` has no row
/// or no column or a non-finite entry, DimensionError when base_state lacks a primary entry, NumericalError naming
/// the cell and the action row when f writes a non-finite value.
template <class F>
  requires std::invocable<F&, const Vector&, MatrixCRef, VectorRef>
[[nodiscard]] ActionSummaryMaps action_summary_maps(const PrimaryDimensions& axes, const Vector& base_state,
                                                    const Matrix& actions, F&& f) {
  validate_axes(axes);
  const Index ix = axes[0].index, iy = axes[1].index;
  if (ix >= base_state.size() || iy >= base_state.size()) {
    throw DimensionError(message("action_summary_maps: base state has ", base_state.size(),
                                 " entries, the primary dimensions need entries ", ix, " and ", iy));
  }
  require(actions.rows() >= 1 && actions.cols() >= 1, "action_summary_maps: needs at least one action of at least ",
          "one dimension, got ", actions.rows(), " x ", actions.cols());
  require_all_finite("action_summary_maps actions", actions);
  ActionSummaryMaps out{{axes, Matrix(axes[0].bins, axes[1].bins)}, {axes, Matrix(axes[0].bins, axes[1].bins)},
                        {axes, Matrix(axes[0].bins, axes[1].bins)}};
  Vector state = base_state;
  Vector values(actions.rows());
  for (Index i = 0; i < axes[0].bins; ++i) {
    state(ix) = cell_center(axes[0], i);
    for (Index j = 0; j < axes[1].bins; ++j) {
      state(iy) = cell_center(axes[1], j);
      f(std::as_const(state), MatrixCRef(actions), VectorRef(values));
      for (Index r = 0; r < values.size(); ++r) {
        if (!std::isfinite(values(r))) {
          throw NumericalError(message("action_summary_maps: f returned ", values(r), " for action ", r,
                                       " at cell (", i, ", ", j, "), ", axes[0].name, " = ", state(ix), ", ",
                                       axes[1].name, " = ", state(iy)));
        }
      }
      out.mean.values(i, j) = values.mean();
      out.min.values(i, j) = values.minCoeff();
      out.max.values(i, j) = values.maxCoeff();
    }
  }
  return out;
}

}  // namespace dial::metrics
