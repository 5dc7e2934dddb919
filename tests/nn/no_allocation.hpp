// Eigen configuration of the nn and rl tests: EIGEN_RUNTIME_NO_MALLOC and a throwing eigen_assert. With the
// allocation counter of tests/support (allocation_counter.hpp) it makes their no-allocation guards.
// Reference: Eigen documentation, "EIGEN_RUNTIME_NO_MALLOC"; the no-allocation requirement (DESIGN 5).
// This header is force-included (-include) into every TU of the test executables, before Eigen, so that all TUs
// see the same Eigen configuration: eigen_assert throws (also in Release), and allocation can be forbidden.
#pragma once

#define EIGEN_RUNTIME_NO_MALLOC
#include <stdexcept>
#define eigen_assert(x)                                                         \
  do {                                                                          \
    if (!(x)) throw ::std::logic_error("Eigen assertion failed: " #x);          \
  } while (false)
