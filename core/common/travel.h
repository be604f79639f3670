// How far a capsule has travelled, and how far in it is, from its poses as they come
// (Koulaouzidis et al. localise a capsule by its travel distance).
//
// Tremor: a position counts only once it lies at least min_step from the last counted one, so
// back-and-forth jitter smaller than the step adds nothing, and a slow drift adds its length once
// it exceeds the step (the path is the polyline through the counted positions).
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

  // The path length so far (the sum of the counted steps).
  double travel() const { return travel_; }
  // The distance from the start along the way in (negative behind the start).
  double distance_from_start() const { return from_start_; }

 private:
  double min_step_;
  bool started_ = false;
  Eigen::Vector3d last_ = Eigen::Vector3d::Zero();
  double travel_ = 0.0;
  double from_start_ = 0.0;
};

}  // namespace haustra
