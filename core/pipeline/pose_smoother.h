// The motion prior of the bam pipeline: a frame's pose is the value at its timestamp of a
// straight-line least-squares fit (rotation vector and translation against time) over the raw
// Omegas of the last `window_frames` registered frames of the same reference, its own included,
// so that per-frame registration noise averages out over a locally smooth motion.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace haustra {

class PoseSmoother {
 public:
  // window_frames >= 1; 1 = each frame's own Omega.
  explicit PoseSmoother(int window_frames) : window_frames_(window_frames) {}
  // A new reference at time t_s: the window restarts with the reference itself (the identity
  // at its own time) as its first sample.
  void Restart(double t_s);
  // Adds a frame's raw Omega (ref_from_frame) and returns its smoothed pose.
  Eigen::Isometry3d Add(double t_s, const Eigen::Isometry3d& ref_from_frame);

 private:
  struct Sample {
    double t_s;
    Eigen::Vector3d rotation;  // rotation vector, rad
    Eigen::Vector3d translation;
  };
  Eigen::Isometry3d Fit(double t_s) const;

  int window_frames_;
  std::vector<Sample> samples_;
};

}  // namespace haustra
