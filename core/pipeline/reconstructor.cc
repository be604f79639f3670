#include "core/pipeline/reconstructor.h"

#include <utility>
#include <vector>

namespace haustra {

ReconstructionModel Reconstructor::Model(int64_t max_trajectory_points) const {
  ReconstructionModel model = Model();
  const int64_t poses = static_cast<int64_t>(model.trajectory.size());
  const int64_t stride = TrajectoryStride(poses, max_trajectory_points);
  model.session_pose_count = poses;
  model.trajectory_stride = stride;
  if (stride > 1) model.trajectory = StridedPoses(model.trajectory, stride);
  return model;
}

}  // namespace haustra
