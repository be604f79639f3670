#include "core/pipeline/pose_smoother.h"

#include <algorithm>
#include <cmath>

#include "core/common/geometry.h"

namespace haustra {

void PoseSmoother::Restart(double t_s) {
  samples_.clear();
  samples_.push_back({t_s, Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()});
}

Eigen::Isometry3d PoseSmoother::Add(double t_s, const Eigen::Isometry3d& ref_from_frame) {
  samples_.push_back({t_s, RotationVector(ref_from_frame.linear()), ref_from_frame.translation()});
  // Only the window is ever read: older samples are dropped.
  if (samples_.size() > static_cast<size_t>(window_frames_))
    samples_.erase(samples_.begin(), samples_.end() - window_frames_);
  return window_frames_ > 1 ? Fit(t_s) : ref_from_frame;
}

Eigen::Isometry3d PoseSmoother::Fit(double t_s) const {
  if (samples_.size() < 2) {
    const Sample& s = samples_.back();
    return MakeIsometry(s.rotation, s.translation);
  }
  // Least squares y = a + b (t - t_s) per component: the intercept a at t_s.
  double st = 0, stt = 0;
  Eigen::Matrix<double, 6, 1> sy = Eigen::Matrix<double, 6, 1>::Zero(), sty = sy;
  for (const auto& s : samples_) {
    Eigen::Matrix<double, 6, 1> y;
    y << s.rotation, s.translation;
    const double t = s.t_s - t_s;
    st += t;
    stt += t * t;
    sy += y;
    sty += t * y;
  }
  const double n = static_cast<double>(samples_.size());
  const double det = n * stt - st * st;
  Eigen::Matrix<double, 6, 1> value = sy / n;
  if (std::abs(det) > 1e-12) value = (stt * sy - st * sty) / det;
  return MakeIsometry(value.head<3>(), value.tail<3>());
}

}  // namespace haustra
