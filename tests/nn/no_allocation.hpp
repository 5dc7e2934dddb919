// Allocation guards for the nn and rl tests: Eigen's EIGEN_RUNTIME_NO_MALLOC check plus a global operator new counter.
// Reference: Eigen documentation, "EIGEN_RUNTIME_NO_MALLOC"; the no-allocation requirement (DESIGN 5).
// This header is force-included (-include) into every TU of the test executables, before Eigen, so that all TUs
// see the same Eigen configuration: eigen_assert throws (also in Release), and allocation can be forbidden.
#pragma once

#define EIGEN_RUNTIME_NO_MALLOC
#include <cstddef>
#include <stdexcept>
#define eigen_assert(x)                                                         \
  do {                                                                          \
    if (!(x)) throw ::std::logic_error("Eigen assertion failed: " #x);          \
  } while (false)

namespace dial_test {
/// Number of global operator new calls so far (defined in the test TU that replaces operator new).
std::size_t new_calls() noexcept;
}  // namespace dial_test
