// Allocation counter of the constraint tests (malloc interposition, glibc only, off under sanitizers).
// Reference: DESIGN.md section 5 (no allocation inside a training or evaluation step's inner loops).
#pragma once

#include <atomic>

// The sanitizers bring their own malloc; interposing it there would break their bookkeeping.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__) || !defined(__GLIBC__)
#define DIAL_TEST_COUNT_ALLOCATIONS 0
#else
#define DIAL_TEST_COUNT_ALLOCATIONS 1
#endif

namespace dial_test {
/// Number of malloc/calloc/realloc calls so far (always 0 when counting is off).
extern std::atomic<long> allocation_count;
}  // namespace dial_test
