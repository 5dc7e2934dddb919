// Counts calls to malloc/calloc/realloc in the constraint test binary, to check that hot paths do not allocate.
// Reference: DESIGN.md section 5 (no allocation inside inner loops). glibc's __libc_* entry points do the work.
#include "allocation_counter.hpp"

#if DIAL_TEST_COUNT_ALLOCATIONS
#include <cstddef>

extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t count, std::size_t size);
void* __libc_realloc(void* pointer, std::size_t size);

void* malloc(std::size_t size) {
  dial_test::allocation_count.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) {
  dial_test::allocation_count.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(count, size);
}
void* realloc(void* pointer, std::size_t size) {
  dial_test::allocation_count.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(pointer, size);
}
}
#endif

namespace dial_test {
std::atomic<long> allocation_count{0};
}  // namespace dial_test
