// A fixed pool of worker threads running submitted tasks in submission order (FIFO), and a
// serial queue on top of it that runs one owner's tasks one at a time, in order, on any worker.
// The server keeps one SerialQueue per session: each session's frames run in order while
// different sessions share the workers fairly (one task per turn).
#pragma once

#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"

namespace haustra::server {

class WorkerPool {
 public:
  // threads <= 0: one per hardware thread.
  explicit WorkerPool(int threads);
  // Runs every task already submitted, then joins the threads.
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  void Submit(std::function<void()> task);
  int size() const { return static_cast<int>(threads_.size()); }

 private:
  void Run();

  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> tasks_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<std::thread> threads_;
};

// Tasks posted here run one at a time in posting order. Each task is a separate turn on the
// pool, so a busy queue never starves the others. Must outlive its pending tasks: hold it in a
// shared_ptr (tasks keep it alive).
class SerialQueue : public std::enable_shared_from_this<SerialQueue> {
 public:
  explicit SerialQueue(WorkerPool* pool) : pool_(pool) {}
  void Post(std::function<void()> task);
  // Tasks posted and not yet finished.
  int pending() const;

 private:
  void RunOne();

  WorkerPool* pool_;
  mutable std::mutex mu_;
  std::deque<std::function<void()>> tasks_ ABSL_GUARDED_BY(mu_);
  bool scheduled_ ABSL_GUARDED_BY(mu_) = false;
  int running_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace haustra::server
