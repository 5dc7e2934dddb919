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
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
