// Replaces the global operator new so tests can count heap allocations (std::vector, std::string, ...).
// Reference: [new.delete.single] replaceable allocation functions; used with EIGEN_RUNTIME_NO_MALLOC (no_allocation.hpp).
#include <atomic>
#include <cstdlib>
#include <new>

namespace {
std::atomic<std::size_t> g_new_calls{0};
}

namespace dial_test {
std::size_t new_calls() noexcept { return g_new_calls.load(std::memory_order_relaxed); }
}  // namespace dial_test

void* operator new(std::size_t size) {
  g_new_calls.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return ::operator new(size); }
// The nothrow forms too (std::stable_sort's temporary buffer uses them, e.g. in Catch2's test registry): an
// unreplaced form would allocate through the sanitizer's operator new and be freed here with free(), which
// AddressSanitizer reports as an alloc-dealloc mismatch.
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  g_new_calls.fetch_add(1, std::memory_order_relaxed);
  return std::malloc(size == 0 ? 1 : size);
}
void* operator new[](std::size_t size, const std::nothrow_t& tag) noexcept { return ::operator new(size, tag); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
