// Internal: a small persistent thread pool with a static-chunked parallel_for. Thread t always gets
// the same contiguous range, so per-thread accumulators are deterministic for a given thread count.
#pragma once

#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace sulvio::solver {

class ThreadPool {
 public:
  explicit ThreadPool(int num_threads) : n_(std::max(1, num_threads)) {
    for (int t = 1; t < n_; ++t) workers_.emplace_back([this, t] { loop(t); });
  }
  ~ThreadPool() {
    {
      std::lock_guard<std::mutex> lk(m_);
      stop_ = true;
      ++generation_;
    }
    cv_.notify_all();
    for (auto& w : workers_) w.join();
  }
  int size() const { return n_; }

  /// fn(thread_index, begin, end) once per thread over n contiguous chunks of [0, count). Threads keep
  /// their accumulators in locals and publish once, so nothing shares a cache line in the hot loop.
  void parallel_range(std::size_t count, const std::function<void(int, std::size_t, std::size_t)>& fn) {
    if (n_ == 1 || count < 64) {
      fn(0, 0, count);
      return;
    }
    {
      std::lock_guard<std::mutex> lk(m_);
      fn_ = &fn;
      count_ = count;
      pending_ = n_ - 1;
      ++generation_;
    }
    cv_.notify_all();
    run_chunk(0);
    std::unique_lock<std::mutex> lk(m_);
    done_cv_.wait(lk, [this] { return pending_ == 0; });
    fn_ = nullptr;
  }

  /// fn(thread_index, i) for i in [0, count).
  template <typename F>
  void parallel_for(std::size_t count, F&& fn) {
    parallel_range(count, [&fn](int t, std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) fn(t, i);
    });
  }

 private:
  void run_chunk(int t) {
    const std::size_t b = count_ * static_cast<std::size_t>(t) / static_cast<std::size_t>(n_);
    const std::size_t e = count_ * static_cast<std::size_t>(t + 1) / static_cast<std::size_t>(n_);
    (*fn_)(t, b, e);
  }
  void loop(int t) {
    std::size_t seen = 0;
    while (true) {
      {
        std::unique_lock<std::mutex> lk(m_);
        cv_.wait(lk, [&] { return generation_ != seen; });
        seen = generation_;
        if (stop_) return;
      }
      run_chunk(t);
      {
        std::lock_guard<std::mutex> lk(m_);
        if (--pending_ == 0) done_cv_.notify_one();
      }
    }
  }

  int n_;
  std::vector<std::thread> workers_;
  std::mutex m_;
  std::condition_variable cv_, done_cv_;
  const std::function<void(int, std::size_t, std::size_t)>* fn_ = nullptr;
  std::size_t count_ = 0;
  int pending_ = 0;
  std::size_t generation_ = 0;
  bool stop_ = false;
};

}  // namespace sulvio::solver
