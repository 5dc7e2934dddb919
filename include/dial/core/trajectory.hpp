// Trajectory (owning, one episode) and RolloutBuffer (flat storage of many transitions with per-trajectory views).
// Reference: DESIGN.md sections 3 and 4.5 (Minari episode layout: N+1 observations, N actions/rewards/costs).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/step.hpp"
#include "dial/core/types.hpp"

namespace dial {

/// One episode, stored as in Minari: `observations` has length()+1 rows (the reset observation first),
/// `actions`, `rewards`, `costs` (K columns), `terminations`, `truncations` and `features` one row per step.
struct Trajectory {
  Matrix observations;
  Matrix actions;
  Vector rewards;
  Matrix costs;
  std::vector<std::uint8_t> terminations;
  std::vector<std::uint8_t> truncations;
  Matrix features;

  [[nodiscard]] Index length() const noexcept { return actions.rows(); }

  /// Throws dial::Error when the arrays do not describe one consistent episode.
  void validate() const {
    const Index n = length();
    require<DimensionError>(observations.rows() == n + 1, "trajectory has ", observations.rows(),
                            " observation rows for ", n, " steps, expected ", n + 1);
    require_dimension("trajectory rewards", rewards.size(), n);
    require_dimension("trajectory cost rows", costs.rows(), n);
    require_dimension("trajectory terminations", terminations.size(), n);
    require_dimension("trajectory truncations", truncations.size(), n);
    // No features is a 0 x 0 matrix (or n x 0); a 0 x F one for n > 0 steps is a shape error, not "no features".
    require<DimensionError>(features.rows() == n || (features.rows() == 0 && features.cols() == 0),
                            "trajectory has ", features.rows(), " x ", features.cols(), " features for ", n,
                            " steps");
    require_all_finite("trajectory observations", observations);
    require_all_finite("trajectory actions", actions);
    require_all_finite("trajectory rewards", rewards);
    require_all_finite("trajectory costs", costs);
    if (features.size() > 0) require_all_finite("trajectory features", features);
  }
};

/// Flat storage of transitions from many episodes, one row per step, with the trajectory boundaries.
/// Row t holds (observation_t, action_t, reward_t, cost_t, terminated_t, truncated_t, next_observation_t).
/// Capacity is fixed by `reserve`; pushing past it grows the storage (an allocation; see grown_capacity), so
/// reserve at set-up.
class RolloutBuffer {
 public:
  /// A trajectory inside the buffer: rows [begin, begin + length).
  struct View {
    Index begin = 0;
    Index length = 0;
    bool complete = false;  ///< the last step was terminated or truncated (not cut by the rollout)
  };

  /// Most bytes the storage may take (2^40 = 1 TiB; RolloutCollector::kMaxCollectBytes is the same cap): a
  /// larger capacity (configure, reserve; e.g. an overflowing rows-per-epoch count) throws InvalidArgument
  /// instead of attempting the allocation.
  static constexpr Index kMaxStorageBytes = Index(1) << 40;

  /// Whether `capacity` (>= 0) rows of these shapes fit in kMaxStorageBytes (overflow checked, no allocation).
  [[nodiscard]] static bool storage_fits(Index observation_dim, Index action_dim, Index cost_dim, Index capacity,
                                         Index feature_dim = 0) noexcept {
    // Per row: observation and next observation, action, reward, costs, features (doubles), two flags, a view.
    Index doubles = 0, row_bytes = 0, bytes = 0;
    return !__builtin_mul_overflow(observation_dim, Index(2), &doubles) &&
           !__builtin_add_overflow(doubles, action_dim, &doubles) &&
           !__builtin_add_overflow(doubles, cost_dim, &doubles) &&
           !__builtin_add_overflow(doubles, feature_dim, &doubles) &&
           !__builtin_add_overflow(doubles, Index(1), &doubles) &&
           !__builtin_mul_overflow(doubles, static_cast<Index>(sizeof(double)), &row_bytes) &&
           !__builtin_add_overflow(row_bytes, static_cast<Index>(2 + sizeof(View)), &row_bytes) &&
           !__builtin_mul_overflow(capacity, row_bytes, &bytes) && bytes <= kMaxStorageBytes;
  }

  /// The capacity push() grows a full buffer of `capacity` rows to: twice as many (1024 for an empty buffer), or,
  /// where that would not fit in kMaxStorageBytes, the largest capacity above `capacity` that does, so that the
  /// rows up to the cap can still be pushed; capacity + 1 where not even that fits (push then throws). No
  /// allocation; a negative capacity counts as 0.
  [[nodiscard]] static Index grown_capacity(Index observation_dim, Index action_dim, Index cost_dim, Index capacity,
                                            Index feature_dim = 0) noexcept {
    constexpr Index kMax = std::numeric_limits<Index>::max();
    capacity = std::max<Index>(capacity, 0);
    Index hi = capacity == 0 ? 1024 : (capacity > kMax / 2 ? kMax : 2 * capacity);
    if (storage_fits(observation_dim, action_dim, cost_dim, hi, feature_dim)) return hi;
    Index lo = capacity == kMax ? kMax : capacity + 1;
    if (!storage_fits(observation_dim, action_dim, cost_dim, lo, feature_dim)) return lo;
    // storage_fits is monotone in the capacity: bisect for the largest fitting one in [lo, hi).
    while (hi - lo > 1) {
      const Index mid = lo + (hi - lo) / 2;
      if (storage_fits(observation_dim, action_dim, cost_dim, mid, feature_dim)) {
        lo = mid;
      } else {
        hi = mid;
      }
    }
    return lo;
  }

  RolloutBuffer() = default;
  RolloutBuffer(Index observation_dim, Index action_dim, Index cost_dim, Index capacity, Index feature_dim = 0) {
    configure(observation_dim, action_dim, cost_dim, capacity, feature_dim);
  }

  /// Sets the shapes and the capacity (in steps) and clears the buffer.
  void configure(Index observation_dim, Index action_dim, Index cost_dim, Index capacity, Index feature_dim = 0) {
    require(observation_dim > 0, "RolloutBuffer observation_dim must be positive, got ", observation_dim);
    require(action_dim > 0, "RolloutBuffer action_dim must be positive, got ", action_dim);
    require(cost_dim >= 0 && cost_dim <= kMaxConstraints, "RolloutBuffer cost_dim must lie in [0, ", kMaxConstraints,
            "], got ", cost_dim);
    require(feature_dim >= 0 && feature_dim <= kMaxFeatures, "RolloutBuffer feature_dim must lie in [0, ",
            kMaxFeatures, "], got ", feature_dim);
    require(capacity >= 0, "RolloutBuffer capacity must be non-negative, got ", capacity);
    check_storage(observation_dim, action_dim, cost_dim, capacity, feature_dim);
    obs_dim_ = observation_dim;
    act_dim_ = action_dim;
    cost_dim_ = cost_dim;
    feature_dim_ = feature_dim;
    capacity_ = 0;
    grow(capacity);
    clear();
  }

  /// Forgets every stored step; keeps the storage.
  void clear() noexcept {
    size_ = 0;
    open_begin_ = 0;
    views_.clear();
  }

  /// Makes room for `capacity` steps in total (allocates only when it grows).
  void reserve(Index capacity) {
    if (capacity > capacity_) grow(capacity);
  }

  /// Appends one transition. The episode closes automatically when `step.terminated || step.truncated`.
  /// Throws DimensionError for a wrong size and InvalidArgument for a NaN or infinite value (as append() does
  /// through Trajectory::validate), before anything is stored.
  template <class ObsA, class Act, class Obs>
  void push(const Eigen::MatrixBase<ObsA>& observation, const Eigen::MatrixBase<Act>& action, const Step<Obs>& step) {
    require_dimension("RolloutBuffer::push observation", observation.size(), obs_dim_);
    require_dimension("RolloutBuffer::push action", action.size(), act_dim_);
    require_dimension("RolloutBuffer::push next observation", step.observation.size(), obs_dim_);
    require_dimension("RolloutBuffer::push cost", step.cost.size(), cost_dim_);
    require<DimensionError>(step.features.size() == feature_dim_, "RolloutBuffer::push features have dimension ",
                            step.features.size(), ", expected ", feature_dim_);
    require_all_finite("RolloutBuffer::push observation", observation);
    require_all_finite("RolloutBuffer::push action", action);
    require_all_finite("RolloutBuffer::push next observation", step.observation);
    require(std::isfinite(step.reward), "RolloutBuffer::push reward must be finite, got ", step.reward);
    require_all_finite("RolloutBuffer::push cost", step.cost);
    require_all_finite("RolloutBuffer::push features", step.features);
    if (size_ == capacity_) grow(grown_capacity(obs_dim_, act_dim_, cost_dim_, capacity_, feature_dim_));
    const Index t = size_;
    observations_.row(t) = observation.transpose();
    actions_.row(t) = action.transpose();
    next_observations_.row(t) = step.observation.transpose();
    rewards_(t) = step.reward;
    if (cost_dim_ > 0) costs_.row(t) = step.cost.transpose();
    if (feature_dim_ > 0) features_.row(t) = step.features.transpose();
    terminated_[static_cast<std::size_t>(t)] = step.terminated ? 1 : 0;
    truncated_[static_cast<std::size_t>(t)] = step.truncated ? 1 : 0;
    ++size_;
    if (step.terminated || step.truncated) close_trajectory(true);
  }

  /// Ends the open trajectory without a terminal flag (the rollout stopped mid-episode). Its last step then
  /// bootstraps like a truncation. Does nothing when no step is open.
  void cut_trajectory() { close_trajectory(false); }

  [[nodiscard]] Index size() const noexcept { return size_; }
  [[nodiscard]] Index capacity() const noexcept { return capacity_; }
  [[nodiscard]] bool empty() const noexcept { return size_ == 0; }
  [[nodiscard]] Index observation_dim() const noexcept { return obs_dim_; }
  [[nodiscard]] Index action_dim() const noexcept { return act_dim_; }
  [[nodiscard]] Index cost_dim() const noexcept { return cost_dim_; }
  [[nodiscard]] Index feature_dim() const noexcept { return feature_dim_; }
  /// Number of closed trajectories (steps after the last boundary are not counted until closed).
  [[nodiscard]] Index trajectory_count() const noexcept { return static_cast<Index>(views_.size()); }
  [[nodiscard]] const View& trajectory(Index i) const {
    require(i >= 0 && i < trajectory_count(), "RolloutBuffer::trajectory index ", i, " out of range [0, ",
            trajectory_count(), ")");
    return views_[static_cast<std::size_t>(i)];
  }
  [[nodiscard]] const std::vector<View>& trajectories() const noexcept { return views_; }

  // Views over the stored rows [0, size()).
  [[nodiscard]] auto observations() const { return observations_.topRows(size_); }
  [[nodiscard]] auto next_observations() const { return next_observations_.topRows(size_); }
  [[nodiscard]] auto actions() const { return actions_.topRows(size_); }
  [[nodiscard]] auto rewards() const { return rewards_.head(size_); }
  [[nodiscard]] auto costs() const { return costs_.topRows(size_); }
  [[nodiscard]] auto features() const { return features_.topRows(size_); }
  /// The flags of stored row t; throws InvalidArgument unless 0 <= t < size().
  [[nodiscard]] bool terminated(Index t) const {
    check_row(t, "terminated");
    return terminated_[static_cast<std::size_t>(t)] != 0;
  }
  [[nodiscard]] bool truncated(Index t) const {
    check_row(t, "truncated");
    return truncated_[static_cast<std::size_t>(t)] != 0;
  }

  /// Copies trajectory `i` out as an owning Trajectory (Minari layout, N+1 observations).
  [[nodiscard]] Trajectory to_trajectory(Index i) const {
    const View& v = trajectory(i);
    Trajectory out;
    out.observations.resize(v.length + 1, obs_dim_);
    out.observations.topRows(v.length) = observations_.middleRows(v.begin, v.length);
    out.observations.row(v.length) = next_observations_.row(v.begin + v.length - 1);
    out.actions = actions_.middleRows(v.begin, v.length);
    out.rewards = rewards_.segment(v.begin, v.length);
    out.costs = costs_.middleRows(v.begin, v.length);
    out.features = features_.middleRows(v.begin, v.length);
    out.terminations.assign(terminated_.begin() + v.begin, terminated_.begin() + v.begin + v.length);
    out.truncations.assign(truncated_.begin() + v.begin, truncated_.begin() + v.begin + v.length);
    return out;
  }

  /// Appends a whole trajectory (for example a loaded demonstration) as one closed episode.
  void append(const Trajectory& trajectory) {
    trajectory.validate();
    require_dimension("RolloutBuffer::append observations", trajectory.observations.cols(), obs_dim_);
    require_dimension("RolloutBuffer::append actions", trajectory.actions.cols(), act_dim_);
    require_dimension("RolloutBuffer::append costs", trajectory.costs.cols(), cost_dim_);
    require(open_begin_ == size_, "RolloutBuffer::append called while a trajectory is open");
    const Index n = trajectory.length();
    if (n == 0) return;
    reserve(size_ + n);
    observations_.middleRows(size_, n) = trajectory.observations.topRows(n);
    next_observations_.middleRows(size_, n) = trajectory.observations.bottomRows(n);
    actions_.middleRows(size_, n) = trajectory.actions;
    rewards_.segment(size_, n) = trajectory.rewards;
    costs_.middleRows(size_, n) = trajectory.costs;
    if (feature_dim_ > 0) {
      require_dimension("RolloutBuffer::append features", trajectory.features.cols(), feature_dim_);
      features_.middleRows(size_, n) = trajectory.features;
    }
    for (Index t = 0; t < n; ++t) {
      terminated_[static_cast<std::size_t>(size_ + t)] = trajectory.terminations[static_cast<std::size_t>(t)];
      truncated_[static_cast<std::size_t>(size_ + t)] = trajectory.truncations[static_cast<std::size_t>(t)];
    }
    size_ += n;
    const bool complete = trajectory.terminations.back() != 0 || trajectory.truncations.back() != 0;
    close_trajectory(complete);
  }

 private:
  // Builds its message only on failure (terminated/truncated sit on the GAE hot path).
  void check_row(Index t, const char* what) const {
    require(t >= 0 && t < size_, "RolloutBuffer::", what, " row ", t, " out of range [0, ", size_, ")");
  }

  void close_trajectory(bool complete) {
    if (size_ == open_begin_) return;
    views_.push_back(View{open_begin_, size_ - open_begin_, complete});
    open_begin_ = size_;
  }

  // Before any storage changes (configure keeps the buffer as it was on failure).
  static void check_storage(Index observation_dim, Index action_dim, Index cost_dim, Index capacity,
                            Index feature_dim) {
    if (!storage_fits(observation_dim, action_dim, cost_dim, capacity, feature_dim)) {
      throw InvalidArgument(message("RolloutBuffer capacity ", capacity, " (rows of ", observation_dim,
                                    " observation, ", action_dim, " action, ", cost_dim, " cost and ", feature_dim,
                                    " feature entries) needs more than ", kMaxStorageBytes, " bytes of storage"));
    }
  }

  void grow(Index capacity) {
    check_storage(obs_dim_, act_dim_, cost_dim_, capacity, feature_dim_);
    observations_.conservativeResize(capacity, obs_dim_);
    next_observations_.conservativeResize(capacity, obs_dim_);
    actions_.conservativeResize(capacity, act_dim_);
    rewards_.conservativeResize(capacity);
    costs_.conservativeResize(capacity, cost_dim_);
    features_.conservativeResize(capacity, feature_dim_);
    terminated_.resize(static_cast<std::size_t>(capacity));
    truncated_.resize(static_cast<std::size_t>(capacity));
    views_.reserve(static_cast<std::size_t>(capacity));
    capacity_ = capacity;
  }

  Index obs_dim_ = 0, act_dim_ = 0, cost_dim_ = 0, feature_dim_ = 0;
  Index capacity_ = 0, size_ = 0, open_begin_ = 0;
  Matrix observations_, next_observations_, actions_, costs_, features_;
  Vector rewards_;
  std::vector<std::uint8_t> terminated_, truncated_;
  std::vector<View> views_;
};

}  // namespace dial
