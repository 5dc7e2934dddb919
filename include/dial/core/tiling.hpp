// check_tiling: trajectory boundaries {begin, length} must tile the rows of a batch in order, as
// RolloutBuffer::trajectories() produces them. The one check behind the entropy kernels' importance weights, the
// constraints' inverse step and MERL's reward update. Reference: DESIGN.md section 5 (bad input raises dial::Error).
#pragma once

#include <string_view>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"

namespace dial {

/// What check_tiling accepts besides a tiling of non-empty trajectories.
enum class Tiling {
  non_empty,       ///< every trajectory has at least one row, and there is at least one trajectory
  empty_allowed,   ///< trajectories of no rows (and no trajectories for no rows) are allowed
};

/// Throws DimensionError unless `views` (anything iterable whose elements have `begin` and `length`, such as
/// RolloutBuffer::trajectories()) tile the rows [0, rows) in order: each begins where the one before ends, none
/// has a negative length (nor an empty one under Tiling::non_empty) or reaches past the batch, and together they
/// cover it. The message starts with `who` followed by `what` (string views, so that a valid call allocates
/// nothing: "BetaConstraint", "::inverse_step") and names the first trajectory at fault. Each length is checked
/// against the rows left before it is added, so a huge length cannot overflow the sum. Returns the number of
/// trajectories.
template <class Views>
Index check_tiling(const Views& views, Index rows, Tiling rule, std::string_view who, std::string_view what = {}) {
  const bool non_empty = rule == Tiling::non_empty;
  Index next = 0, count = 0;
  for (const auto& view : views) {
    const auto begin = static_cast<Index>(view.begin);
    const auto length = static_cast<Index>(view.length);
    require<DimensionError>(begin == next, who, what, ": trajectory ", count, " begins at row ", begin,
                            ", expected ", next, " (length ", length, "; trajectories must tile the batch in order)");
    require<DimensionError>(length > 0 || (!non_empty && length == 0), who, what, ": trajectory ", count,
                            " has length ", length, ", expected a ", non_empty ? "positive" : "non-negative",
                            " length");
    require<DimensionError>(length <= rows - next, who, what, ": trajectory ", count, " begins at row ", begin,
                            " with length ", length, ", beyond the batch of ", rows, " rows");
    next += length;
    ++count;
  }
  require<DimensionError>(count > 0 || !non_empty, who, what, ": no trajectories for the batch of ", rows, " rows");
  require<DimensionError>(next == rows, who, what, ": the trajectories cover ", next, " rows, the batch has ", rows);
  return count;
}

}  // namespace dial
