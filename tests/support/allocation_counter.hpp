// The test suite's one allocation counter, linked into every test binary that checks a hot path allocates nothing
// after set-up (DESIGN.md section 5). It counts
//   - every call of the replaceable global operator new family (plain, array, nothrow and aligned forms), in every
//     build: replacing them is allowed under the sanitizers, which then see matching malloc/free pairs;
//   - malloc, calloc and realloc (through glibc's __libc_* entry points), on glibc without a sanitizer only: the
//     sanitizers bring their own malloc, and interposing it there would break their bookkeeping.
// Eigen allocates with malloc, not operator new. Where malloc is not counted, a test that must also rule out
// Eigen's heap use defines EIGEN_RUNTIME_NO_MALLOC and calls Eigen::internal::set_is_malloc_allowed(false): an
// eigen_assert, active in the Debug/sanitizer build.
// Reference: [new.delete] replaceable allocation functions; Eigen's EIGEN_RUNTIME_NO_MALLOC.
#pragma once

#include <cstddef>  // first: through the library's configuration it defines __GLIBC__, which the test below reads

// Interposing malloc under a sanitizer breaks it: under clang's AddressSanitizer, when only g++'s macros were
// read here, every test program stopped at start-up ("AddressSanitizer: CHECK failed: asan_posix.cpp:124").
#include "sanitizers.hpp"

#if defined(DIAL_TEST_SANITIZED) || !defined(__GLIBC__)
#define DIAL_TEST_COUNT_MALLOC 0
#else
#define DIAL_TEST_COUNT_MALLOC 1
#endif

namespace dial_test {

/// Whether malloc/calloc/realloc are counted in this build (operator new always is).
inline constexpr bool kCountsMalloc = DIAL_TEST_COUNT_MALLOC != 0;

/// Allocations counted so far in this process, on every thread.
long allocations() noexcept;

/// Allocations counted while `f()` runs (on every thread, so the pool's workers too).
template <class F>
long allocations_during(F&& f) {
  const long before = allocations();
  static_cast<F&&>(f)();
  return allocations() - before;
}

}  // namespace dial_test
