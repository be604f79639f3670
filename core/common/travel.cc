#include "core/common/travel.h"

#include <algorithm>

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
  const bool has_direction = viewing_direction.allFinite() && viewing_direction.norm() > 0.0;
  const double along = has_direction ? step.dot(viewing_direction.normalized()) : 0.0;
  if (length < min_step_) {  // tremor, or a step under way: the farthest it has come
    pending_length_ = std::max(pending_length_, length);
    pending_along_ = along;
    return;
  }
  travel_ += length;
  from_start_ += along;
  pending_length_ = pending_along_ = 0.0;
  last_ = position;
}

}  // namespace haustra
