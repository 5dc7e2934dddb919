// The two "primary" state dimensions of an environment, used by the state-entropy metric and the visitation maps.
// Reference: DESIGN.md section 4.6; the paper's appendix table of environmental settings.
#pragma once

#include <array>
#include <concepts>

#include "dial/core/types.hpp"

namespace dial {

/// One axis of a visitation histogram: which observation entry, its range and the number of bins.
/// Values outside [low, high] fall into the edge bins (DESIGN 4.6).
struct PrimaryDimension {
  Index index = 0;       ///< entry of the observation vector
  double low = 0.0;      ///< lower edge of the first bin
  double high = 1.0;     ///< upper edge of the last bin
  Index bins = 1;        ///< number of bins
  const char* name = "";  ///< human-readable name ("position", "pole angle", ...)
};

/// Two axes: (x axis, y axis) of a visitation or constraint map.
using PrimaryDimensions = std::array<PrimaryDimension, 2>;

/// Environments that can be summarised by the SE metric expose their two primary dimensions.
template <class E>
concept HasPrimaryDimensions = requires(const E env) {
  { env.primary_dimensions() } -> std::convertible_to<PrimaryDimensions>;
};

}  // namespace dial
