// Allocation counter of the constraint tests: every operator new form, and (glibc, no sanitizer) malloc itself.
// Reference: DESIGN.md section 5 (no allocation inside a training or evaluation step's inner loops).
#pragma once

#include <atomic>

// The sanitizers bring their own malloc; interposing it there would break their bookkeeping. operator new is
// counted in every build (replacing it is allowed under AddressSanitizer), and Eigen's own mallocs are caught by
// EIGEN_RUNTIME_NO_MALLOC (an eigen_assert, active in the Debug/sanitizer build) where malloc is not counted.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__) || !defined(__GLIBC__)
#define DIAL_TEST_COUNT_MALLOC 0
#else
#define DIAL_TEST_COUNT_MALLOC 1
#endif

namespace dial_test {
/// Number of operator new calls plus (when DIAL_TEST_COUNT_MALLOC) malloc/calloc/realloc calls so far.
extern std::atomic<long> allocation_count;
}  // namespace dial_test
