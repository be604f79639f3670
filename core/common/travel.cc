#include "core/common/travel.h"

namespace haustra {

void TravelMeter::Add(const Eigen::Vector3d& position, const Eigen::Vector3d& viewing_direction) {
  if (!position.allFinite()) return;
  if (!started_) {
    started_ = true;
    last_ = position;
    return;
  }
  const Eigen::Vector3d step = position - last_;
  const double length = step.norm();
  if (length < min_step_) return;  // tremor
  travel_ += length;
  if (viewing_direction.allFinite() && viewing_direction.norm() > 0.0) {
    from_start_ += step.dot(viewing_direction.normalized());
  }
  last_ = position;
}

}  // namespace haustra
