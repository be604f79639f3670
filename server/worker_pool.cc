#include "server/worker_pool.h"

#include <algorithm>
#include <utility>

namespace haustra::server {

WorkerPool::WorkerPool(int threads) {
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads_.reserve(threads);
  for (int i = 0; i < threads; ++i) threads_.emplace_back([this] { Run(); });
}

WorkerPool::~WorkerPool() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  cv_.notify_all();
  for (std::thread& t : threads_) t.join();
}

void WorkerPool::Submit(std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    tasks_.push_back(std::move(task));
  }
  cv_.notify_one();
}

void WorkerPool::Run() {
  for (;;) {
    std::function<void()> task;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stopping_ || !tasks_.empty(); });
      if (tasks_.empty()) return;  // stopping and drained
      task = std::move(tasks_.front());
      tasks_.pop_front();
    }
    task();
  }
}

void SerialQueue::Post(std::function<void()> task) {
  bool schedule = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    tasks_.push_back(std::move(task));
    if (!scheduled_) scheduled_ = schedule = true;
  }
  if (schedule) pool_->Submit([self = shared_from_this()] { self->RunOne(); });
}

int SerialQueue::pending() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(tasks_.size()) + running_;
}

void SerialQueue::RunOne() {
  std::function<void()> task;
  {
    std::lock_guard<std::mutex> lock(mu_);
    task = std::move(tasks_.front());
    tasks_.pop_front();
    running_ = 1;
  }
  task();
  bool reschedule = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    running_ = 0;
    if (tasks_.empty()) {
      scheduled_ = false;
    } else {
      reschedule = true;
    }
  }
  if (reschedule) pool_->Submit([self = shared_from_this()] { self->RunOne(); });
}

}  // namespace haustra::server
