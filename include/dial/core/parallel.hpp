// Deterministic parallel loops: a small persistent thread pool behind dial::set_threads / dial::parallel_for.
// Reference: DESIGN 5 (the same seed gives bit-identical results with parallelism on or off).
//
// The library splits work into tasks whose results do not depend on which thread runs them or in which order
// (nn::gemm's output tiles, each computed by the same Eigen calls as on one thread), so a run gives the same bits
// with any thread count. With one thread (the default) nothing is started and every loop runs on the caller.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "dial/core/error.hpp"
#include "dial/core/types.hpp"

namespace dial {

namespace detail {

/// task(i) for i in [0, count) on this thread; like the pool, runs every task and then rethrows the first error.
template <class F>
void run_here(Index count, F& task) {
  std::exception_ptr error;
  for (Index i = 0; i < count; ++i) {
    try {
      task(i);
    } catch (...) {
      if (!error) error = std::current_exception();
    }
  }
  if (error) std::rethrow_exception(error);
}

/// Workers that run the tasks of one parallel_for at a time; the calling thread takes part. A loop is published
/// as (trampoline, context, count) and its tasks are handed out through an atomic counter, so a call allocates
/// nothing. Loops called from inside a task run on that thread (no nesting).
class ThreadPool {
 public:
  explicit ThreadPool(int threads) {
    Eigen::initParallel();
    try {
      for (int i = 1; i < threads; ++i) workers_.emplace_back([this] { work(); });
    } catch (...) {  // a thread that could not start: stop the ones that did, then report it
      stop();
      throw;
    }
  }
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;
  ~ThreadPool() { stop(); }

  [[nodiscard]] int threads() const noexcept { return static_cast<int>(workers_.size()) + 1; }
  /// Loops handed to the workers so far.
  [[nodiscard]] std::uint64_t loops() {
    const std::lock_guard<std::mutex> lock(mutex_);
    return generation_;
  }

  /// Runs task(i) for every i in [0, count) on the pool and the caller; returns when all have finished. The
  /// first exception thrown by a task is rethrown here (the remaining tasks still run).
  template <class F>
  void run(Index count, F& task) {
    if (count <= 0) return;
    if (workers_.empty() || count == 1 || inside_task()) {
      run_here(count, task);
      return;
    }
    const std::lock_guard<std::mutex> one_loop(loop_mutex_);
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      trampoline_ = [](void* context, Index i) { (*static_cast<F*>(context))(i); };  // F may be const
      context_ = const_cast<void*>(static_cast<const void*>(&task));
      count_ = count;
      next_.store(0, std::memory_order_relaxed);
      busy_ = static_cast<int>(workers_.size());
      error_ = nullptr;
      ++generation_;
    }
    wake_.notify_all();
    drain();
    std::unique_lock<std::mutex> lock(mutex_);
    done_.wait(lock, [this] { return busy_ == 0; });
    context_ = nullptr;
    if (error_) std::rethrow_exception(error_);
  }

 private:
  void stop() noexcept {
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
    }
    wake_.notify_all();
    for (auto& w : workers_) w.join();
  }

  static bool& inside_task() noexcept {
    thread_local bool inside = false;
    return inside;
  }

  // Takes tasks until none is left (caller and workers alike).
  void drain() {
    const bool was_inside = inside_task();
    inside_task() = true;
    for (;;) {
      const Index i = next_.fetch_add(1, std::memory_order_relaxed);
      if (i >= count_) break;
      try {
        trampoline_(context_, i);
      } catch (...) {
        const std::lock_guard<std::mutex> lock(mutex_);
        if (!error_) error_ = std::current_exception();
      }
    }
    inside_task() = was_inside;
  }

  void work() {
    std::uint64_t seen = 0;
    for (;;) {
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [&] { return stopping_ || generation_ != seen; });
        if (stopping_) return;
        seen = generation_;
      }
      drain();
      {
        const std::lock_guard<std::mutex> lock(mutex_);
        --busy_;
      }
      done_.notify_one();
    }
  }

  std::vector<std::thread> workers_;
  std::mutex loop_mutex_;  // one loop at a time if several user threads share the pool
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  void (*trampoline_)(void*, Index) = nullptr;
  void* context_ = nullptr;
  Index count_ = 0;
  std::atomic<Index> next_{0};
  int busy_ = 0;
  std::uint64_t generation_ = 0;
  bool stopping_ = false;
  std::exception_ptr error_;
};

inline std::unique_ptr<ThreadPool>& pool_slot() {
  static std::unique_ptr<ThreadPool> pool;
  return pool;
}

}  // namespace detail

/// Sets the number of threads of the library's parallel kernels (1, the default: none is started). Results are
/// bit-identical for every value. Call it between computations, not while one runs on another thread. Throws
/// InvalidArgument when `threads` is not positive, std::system_error when a thread cannot be started (then
/// threads() is 1).
inline void set_threads(int threads) {
  require(threads >= 1, "set_threads: the thread count must be at least 1, got ", threads);
  auto& pool = detail::pool_slot();
  if (pool && pool->threads() == threads) return;
  pool.reset();
  if (threads > 1) pool = std::make_unique<detail::ThreadPool>(threads);
}

/// The number of threads set by set_threads (1 by default).
[[nodiscard]] inline int threads() noexcept {
  const auto& pool = detail::pool_slot();
  return pool ? pool->threads() : 1;
}

/// How many parallel_for loops the pool has handed to its workers since set_threads started it: 0 with one thread,
/// and loops of one task or called from inside a task (which run on the calling thread) do not count. A
/// diagnostic, to check that a kernel is split: nn::gemm counts one loop per product above kParallelGemmWork.
[[nodiscard]] inline std::uint64_t pool_loops() {
  const auto& pool = detail::pool_slot();
  return pool ? pool->loops() : 0;
}

/// Calls task(i) for i in [0, count), in any order and on any of threads() threads, and returns when all are
/// done. Tasks must be independent (write disjoint data). Every task runs even when one throws; the first
/// exception (in task order on one thread; the first to be caught on several) is rethrown after the loop.
template <class F>
void parallel_for(Index count, F&& task) {
  auto& pool = detail::pool_slot();
  if (!pool || count <= 1) {
    detail::run_here(count, task);
    return;
  }
  pool->run(count, task);
}

}  // namespace dial
