// How far a capsule has travelled, and how far in it is, from its poses as they come
// (Koulaouzidis et al. localise a capsule by its travel distance).
//
// Tremor: a position counts only once it lies at least min_step from the last counted one, so
// back-and-forth jitter smaller than the step does not accumulate, and a slow drift adds its
// length once it exceeds the step. The path is the polyline through the counted positions and
// on: the step under way counts as far as it has come from the last counted position (the
// farthest so far, so the reading never falls), and the reading does not lag the capsule by up
// to a step. Tremor at rest moves the reading by less than a step, never more.
// How far in: each counted step projected onto the camera's viewing direction (the capsule
// looks along the lumen), summed with its sign: a pass forward adds, a return leg with the
// camera still looking ahead takes it back off. A sum of steps, not a distance between far
// apart positions, so the trajectory's slow drift does not enter it.
#pragma once

#include <Eigen/Core>

namespace haustra {

class TravelMeter {
 public:
  // min_step > 0 (the positions' unit).
  explicit TravelMeter(double min_step) : min_step_(min_step) {}

  // Adds the next pose: the camera's position and its viewing direction (unit, e.g. the
  // world_from_frame rotation's third column). Non-finite positions are ignored.
  void Add(const Eigen::Vector3d& position, const Eigen::Vector3d& viewing_direction);

  // The path length so far: the counted steps and the step under way.
  double travel() const { return travel_ + pending_length_; }
  // The distance from the start along the way in (negative behind the start), the step under
  // way included.
  double distance_from_start() const { return from_start_ + pending_along_; }

 private:
  double min_step_;
  bool started_ = false;
  Eigen::Vector3d last_ = Eigen::Vector3d::Zero();
  double travel_ = 0.0;
  double from_start_ = 0.0;
  // The step under way (shorter than min_step): the farthest distance from the last counted
  // position since it was counted, and the latest position's offset from it along the latest
  // viewing direction.
  double pending_length_ = 0.0;
  double pending_along_ = 0.0;
};

}  // namespace haustra
