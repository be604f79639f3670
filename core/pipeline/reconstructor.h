// The interface the server holds, one instance per capsule session. A Reconstructor takes one
// decoded frame at a time, in order, and returns that frame's result. It owns the session's
// reference frame and its fold-contour label registry. Not thread-safe: one caller at a time
// (the server runs each session's frames in order on its worker pool). The pipelines that
// implement it are built by name in pipelines.h.
#pragma once

#include <cstdint>
#include <string_view>

#include "absl/status/statusor.h"
#include "core/pipeline/types.h"

namespace haustra {

class Reconstructor {
 public:
  virtual ~Reconstructor() = default;
  // Processes the next frame. A frame where nothing can be found returns a FrameResult whose
  // status says so; an error Status only for input the pipeline cannot take at all (wrong
  // size, wrong type, out-of-order index).
  virtual absl::StatusOr<FrameResult> ProcessFrame(const FrameInput& frame) = 0;
  // The accumulated model so far.
  virtual ReconstructionModel Model() const = 0;
  // The same with at most max_trajectory_points poses (every k-th and the last, TrajectoryStride;
  // 0: all), what GetModel sends. This default strides Model()'s; a pipeline that keeps a long
  // trajectory copies only the poses sent.
  virtual ReconstructionModel Model(int64_t max_trajectory_points) const;
  virtual std::string_view pipeline_name() const = 0;
};

}  // namespace haustra
