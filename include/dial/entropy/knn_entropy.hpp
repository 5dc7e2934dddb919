// k-NN state entropy (Eq. 9), its importance-weighted form (Eq. 10), the KL trust-region estimator and dH/dlog w.
// Reference: paper Eq. 9-10 (Ajgl & Simandl 2011; Mutti et al. 2021 MEPOL), DESIGN.md section 4.3.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <numbers>
#include <string_view>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"
#include "dial/entropy/brute_force_backend.hpp"
#include "dial/entropy/importance_weights.hpp"
#include "dial/entropy/kd_tree_backend.hpp"
#include "dial/entropy/neighbours.hpp"

namespace dial::entropy {

/// Settings of the k-NN entropy estimator; every field has the paper's or a measured default.
struct KnnEntropyConfig {
  int k = 4;  ///< neighbours (paper appendix, unified hyperparameters: k = 4)
  KnnBackend backend = KnnBackend::automatic;
  /// With `automatic`, dimensions >= this use the brute force, lower ones the KD-tree unless k > kKdTreeMaxK (63),
  /// which also takes the brute force (docs/entropy.md).
  Index brute_force_min_dimension = 10;
  /// Radii below this are raised to it (repeated states would give ln 0). 0 selects 1e-10 times the largest
  /// coordinate extent of the batch (or the smallest normal double when all points coincide).
  double radius_floor = 0.0;
  /// |sum w - 1| allowed for the weights of entropy(w), kl(w), gradient(w).
  double weight_sum_tolerance = 1e-8;
  std::size_t kd_tree_leaf_size = 16;
  BruteForceConfig brute_force{};
};

/// digamma(k) for a positive integer: -gamma + sum_{n=1}^{k-1} 1/n.
[[nodiscard]] inline double digamma_of_integer(int k) {
  require(k >= 1, "digamma_of_integer: k must be at least 1, got ", k);
  double s = -std::numbers::egamma;
  for (int n = 1; n < k; ++n) s += 1.0 / n;
  return s;
}

/// ln of the volume of the d-dimensional unit ball, pi^{d/2} / Gamma(d/2 + 1).
[[nodiscard]] inline double log_unit_ball_volume(Index d) {
  require(d >= 1, "log_unit_ball_volume: dimension must be positive, got ", d);
  const double half = 0.5 * static_cast<double>(d);
#if defined(__GLIBC__)
  // std::lgamma writes the global signgam, a data race when two threads prepare estimators at once; glibc's
  // lgamma_r is the same computation with the sign returned instead (same bits).
  int sign = 0;
  return half * std::log(std::numbers::pi) - ::lgamma_r(half + 1.0, &sign);
#else
  return half * std::log(std::numbers::pi) - std::lgamma(half + 1.0);
#endif
}

/// The k-NN entropy estimator of DIAL's task-agnostic exploration; satisfies dial::EntropyEstimator.
///
/// `prepare(points)` (rows = particles) runs the neighbour search once per batch and stores, per particle i,
/// the indices of itself and its k-1 nearest others (the set N_i whose weights make W_i) and
/// ln V_i = ln(unit ball) + d ln R_i with R_i the distance to the k-th other particle (logs: d = 36 would
/// overflow V_i). Afterwards, with weights w (non-negative, summing to one, one per particle):
///   entropy()    Eq. 9:  H = -(1/M) sum_i ln(k / (M V_i)) + ln k - psi(k)
///   entropy(w)   Eq. 10: H = -sum_i (W_i/k) ln(W_i / V_i) + ln k - psi(k),  W_i = sum_{j in N_i} w_j
///   kl(w)        KL = (1/M) sum_i ln(k / (M W_i)), clamped at 0 (+inf when some W_i = 0)
///   gradient(w)  dH/dlog w_j = w_j sum_{i: j in N_i} -(ln(W_i / V_i) + 1) / k   (w_j free, not normalised;
///                `log_prob_coefficients` applies the normalisation and maps it to the policy's steps)
/// These re-evaluations allocate nothing and cost O(M k).
class KnnEntropy {
 public:
  explicit KnnEntropy(KnnEntropyConfig config = {}) : config_(config) {
    require(config_.k >= 1, "KnnEntropy: k must be at least 1, got ", config_.k);
    require(config_.brute_force_min_dimension >= 1, "KnnEntropy: brute_force_min_dimension must be positive, got ",
            config_.brute_force_min_dimension);
    require_non_negative("KnnEntropy radius_floor", config_.radius_floor);
    require_positive("KnnEntropy weight_sum_tolerance", config_.weight_sum_tolerance);
    require(config_.kd_tree_leaf_size >= 1, "KnnEntropy: kd_tree_leaf_size must be positive, got ",
            config_.kd_tree_leaf_size);
    require(config_.backend == KnnBackend::automatic || config_.backend == KnnBackend::kd_tree ||
                config_.backend == KnnBackend::brute_force,
            "KnnEntropy: backend must be automatic, kd_tree or brute_force, got the value ",
            static_cast<int>(config_.backend));
    // Checked here too (not only when the brute force runs), so a bad configuration fails at construction.
    require(config_.brute_force.row_block >= 1 && config_.brute_force.column_block >= 1,
            "KnnEntropy: brute_force block sizes must be positive, got ", config_.brute_force.row_block, " x ",
            config_.brute_force.column_block);
    require(config_.brute_force.extra_candidates >= 0,
            "KnnEntropy: brute_force.extra_candidates must be non-negative, got ", config_.brute_force.extra_candidates);
    bias_ = std::log(static_cast<double>(config_.k)) - digamma_of_integer(config_.k);
  }

  /// The backend `automatic` picks for points of dimension d.
  [[nodiscard]] KnnBackend choose_backend(Index d) const noexcept {
    if (config_.backend != KnnBackend::automatic) return config_.backend;
    if (d >= config_.brute_force_min_dimension || config_.k > kKdTreeMaxK) return KnnBackend::brute_force;
    return KnnBackend::kd_tree;
  }

  /// Neighbour search over the particles (one per row). Throws InvalidArgument for M <= k or non-finite points.
  void prepare(MatrixCRef points) {
    detail::validate_neighbour_query(points, config_.k, "KnnEntropy::prepare");
    prepared_ = false;
    const Index m = points.rows();
    const Index d = points.cols();
    backend_used_ = choose_backend(d);
    fallback_rows_ = 0;
    if (backend_used_ == KnnBackend::kd_tree) {
      kd_tree_neighbours(points, config_.k, table_, config_.kd_tree_leaf_size);
    } else {
      fallback_rows_ = brute_force_neighbours(points, config_.k, table_, workspace_, config_.brute_force)
                           .exact_fallback_rows;
    }

    double floor = config_.radius_floor;
    if (floor == 0.0) {
      const double extent = (points.colwise().maxCoeff() - points.colwise().minCoeff()).maxCoeff();
      require<NumericalError>(std::isfinite(extent), "KnnEntropy::prepare: the coordinate extent of the batch ",
                              "overflows (got ", extent, "); rescale the points");
      floor = extent > 0.0 ? 1e-10 * extent : std::numeric_limits<double>::min();
    }
    radius_floor_ = floor;
    const double log_floor = std::log(floor);
    const double log_ball = log_unit_ball_volume(d);
    const double dd = static_cast<double>(d);
    log_volume_.resize(m);
    zero_radius_count_ = 0;
    double sum = 0.0;
    // A squared distance below 2^-1048 (a denormal with fewer than 26 significant bits, or 0) has underflowed:
    // it can be trusted only where the floor replaces it anyway or where the two points coincide.
    constexpr double kUnderflow = 0x1.0p-1048;
    const bool underflow_matters = floor < 0x1.0p-524;
    for (Index i = 0; i < m; ++i) {
      const double d2 = table_.squared_distances(i, config_.k);
      require<NumericalError>(std::isfinite(d2), "KnnEntropy::prepare: squared distance of point ", i,
                              " to its k-th neighbour overflows (got ", d2, "); rescale the points");
      if (underflow_matters && d2 < kUnderflow) {
        const Index j = table_.indices(i, config_.k);
        require<NumericalError>((points.row(i).array() == points.row(j).array()).all(),
                                "KnnEntropy::prepare: squared distance between the distinct points ", i, " and ", j,
                                " underflows (got ", d2, ", radius floor ", floor, "); rescale the points");
      }
      double log_radius = 0.5 * std::log(d2);  // -inf for R = 0
      if (!(log_radius >= log_floor)) {
        log_radius = log_floor;
        ++zero_radius_count_;
      }
      log_volume_(i) = log_ball + dd * log_radius;
      sum += log_volume_(i);
    }
    // Eq. 9 with ln(k/(M V_i)) expanded: ln M - psi(k) + mean ln V_i.
    unweighted_entropy_ = std::log(static_cast<double>(m)) - std::log(static_cast<double>(config_.k)) + sum / m + bias_;
    dimension_ = d;
    prepared_ = true;
  }

  /// Number of particles of the last prepare (0 before).
  [[nodiscard]] Index size() const noexcept { return prepared_ ? table_.points() : 0; }
  [[nodiscard]] Index dimension() const noexcept { return dimension_; }
  [[nodiscard]] int k() const noexcept { return config_.k; }
  [[nodiscard]] const KnnEntropyConfig& config() const noexcept { return config_; }
  /// The backend the last prepare ran (never `automatic`).
  [[nodiscard]] KnnBackend backend_used() const noexcept { return backend_used_; }
  /// Radii the last prepare raised to the floor (repeated states); 0 for distinct particles.
  [[nodiscard]] Index zero_radius_count() const noexcept { return zero_radius_count_; }
  [[nodiscard]] double radius_floor() const noexcept { return radius_floor_; }
  /// Rows the brute force had to search exactly in double (near-ties); 0 for the KD-tree.
  [[nodiscard]] Index exact_fallback_rows() const noexcept { return fallback_rows_; }
  /// Self first, then the k nearest others, with exact squared distances.
  [[nodiscard]] const NeighbourTable& neighbours() const {
    require_prepared("neighbours");
    return table_;
  }
  /// ln V_i per particle (R_i floored).
  [[nodiscard]] const Vector& log_volumes() const {
    require_prepared("log_volumes");
    return log_volume_;
  }
  /// ln k - psi(k), the bias correction of Eq. 9-10.
  [[nodiscard]] double bias_correction() const noexcept { return bias_; }

  /// Eq. 9, the unweighted k-NN entropy of the prepared particles (nats).
  [[nodiscard]] double entropy() const {
    require_prepared("entropy");
    return unweighted_entropy_;
  }

  /// Eq. 10, the importance-weighted k-NN entropy (nats). Weights: one per particle, >= 0, summing to one.
  [[nodiscard]] double entropy(VectorCRef weights) const {
    check_weights(weights, "entropy");
    const Index m = table_.points();
    const int k = config_.k;
    const NeighbourIndex* idx = table_.indices.data();
    const double* w = weights.data();
    double s = 0.0;
    for (Index i = 0; i < m; ++i) {
      const double big_w = group_weight(idx + i * (k + 1), w, k);
      if (big_w > 0.0) s += big_w * (std::log(big_w) - log_volume_(i));
    }
    return -s / k + bias_;
  }

  /// KL estimate between the reweighted and the sampling state distributions (trust region, DESIGN 4.3):
  /// (1/M) sum_i ln(k / (M W_i)), clamped at 0; 0 for uniform weights; +inf when some W_i is 0.
  [[nodiscard]] double kl(VectorCRef weights) const {
    check_weights(weights, "kl");
    const Index m = table_.points();
    const int k = config_.k;
    const NeighbourIndex* idx = table_.indices.data();
    const double* w = weights.data();
    double s = 0.0;
    for (Index i = 0; i < m; ++i) s += std::log(group_weight(idx + i * (k + 1), w, k));
    const double value = std::log(static_cast<double>(k) / static_cast<double>(m)) - s / m;
    return std::isnan(value) ? value : std::max(value, 0.0);
  }

  /// dH/dlog w_j of Eq. 10 for every particle j, with the w_j as independent variables (see the class note).
  void gradient(VectorCRef weights, VectorRef out) const { (void)entropy_and_gradient(weights, out); }

  /// Eq. 10 and its gradient in one pass over the neighbour table; returns H.
  double entropy_and_gradient(VectorCRef weights, VectorRef out) const {
    check_weights(weights, "gradient");
    const Index m = table_.points();
    require_dimension("KnnEntropy::gradient output", out.size(), m);
    const int k = config_.k;
    const NeighbourIndex* idx = table_.indices.data();
    const double* w = weights.data();
    out.setZero();
    double* g = out.data();
    double s = 0.0;
    for (Index i = 0; i < m; ++i) {
      const NeighbourIndex* row = idx + i * (k + 1);
      const double big_w = group_weight(row, w, k);
      if (!(big_w > 0.0)) continue;  // every w_j of the group is 0: w_j * dH/dw_j -> 0
      const double log_ratio = std::log(big_w) - log_volume_(i);
      s += big_w * log_ratio;
      const double a = -(log_ratio + 1.0) / k;  // dH/dW_i
      for (int c = 0; c < k; ++c) g[row[c]] += a;
    }
    for (Index j = 0; j < m; ++j) g[j] *= w[j];
    return -s / k + bias_;
  }

 private:
  // W_i sums the point itself and its k-1 nearest others: columns 0..k-1 of the table (DESIGN 4.3).
  static double group_weight(const NeighbourIndex* row, const double* w, int k) noexcept {
    double s = 0.0;
    for (int c = 0; c < k; ++c) s += w[row[c]];
    return s;
  }

  void require_prepared(std::string_view what) const {
    require(prepared_, "KnnEntropy::", what, " called before prepare()");
  }

  void check_weights(VectorCRef weights, std::string_view what) const {
    require_prepared(what);
    const Index m = table_.points();
    require_dimension("KnnEntropy weights", weights.size(), m);
    double sum = 0.0;
    for (Index j = 0; j < m; ++j) {
      const double v = weights(j);
      if (!(v >= 0.0) || !std::isfinite(v)) {
        throw InvalidArgument(message("KnnEntropy::", what, ": weights must be finite and non-negative, got ", v,
                                      " at index ", j));
      }
      sum += v;
    }
    if (!(std::abs(sum - 1.0) <= config_.weight_sum_tolerance)) {
      throw InvalidArgument(message("KnnEntropy::", what, ": weights must sum to one (tolerance ",
                                    config_.weight_sum_tolerance, "), got sum ", sum));
    }
  }

  KnnEntropyConfig config_;
  NeighbourTable table_;
  BruteForceWorkspace workspace_;
  Vector log_volume_;
  double bias_ = 0.0;
  double unweighted_entropy_ = 0.0;
  double radius_floor_ = 0.0;
  Index dimension_ = 0;
  Index zero_radius_count_ = 0;
  Index fallback_rows_ = 0;
  KnnBackend backend_used_ = KnnBackend::automatic;
  bool prepared_ = false;
};

}  // namespace dial::entropy
