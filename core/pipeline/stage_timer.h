// Wall-clock time of a pipeline stage (FrameResult::timings).
#pragma once

#include <chrono>

namespace haustra {

class StageTimer {
 public:
  StageTimer() : start_(std::chrono::steady_clock::now()) {}
  // Milliseconds since construction.
  double ms() const {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

}  // namespace haustra
