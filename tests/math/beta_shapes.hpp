// The grid of Beta shape parameters (a and b alike) over which the math tests compare dial's kernels with their
// references: from strongly U-shaped (0.05) to sharply peaked (200). Shared by the module's test sources.
#pragma once

#include <vector>

namespace dial_test {

inline const std::vector<double> kBetaShapes = {0.05, 0.13, 0.4, 1.0, 2.5, 7.0, 20.0, 60.0, 200.0};

}  // namespace dial_test
