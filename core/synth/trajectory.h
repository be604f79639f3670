// Camera trajectories through the phantom (camera axes: x right, y down, z forward).
//
// Motions "1".."4" are Xu et al.'s Table II: the stated totals, reached linearly over the
// sequence, relative to the first frame (cam0_from_camN = exp(u * rotation) + u * translation,
// u = i / (N - 1)), rotations about the first camera's axes (yaw about y, pitch about x):
//   1: 5 mm forward, 2 deg yaw     2: 10 mm forward, 2 deg pitch
//   3: 5 mm, 2 deg yaw, 1 deg pitch  4: 10 mm, 1 deg yaw, 2 deg pitch
// "custom" does the same with rotation_deg / translation_mm. "long" follows the centreline
// forward by long_distance_mm and back (a smooth 1 - cos profile), rolling slowly, with a
// smooth random tremor of position and orientation (as the passes of Koulaouzidis et al.).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/synth/phantom.h"

namespace haustra::synth {

struct TrajectoryOptions {
  std::string motion = "1";  // "1", "2", "3", "4", "custom" or "long"
  int num_frames = 0;        // 0 = the motion's default: 50, or 200 for "long"
  double fps = 5.0;          // timestamps = index / fps
  // custom: total rotation vector (deg, first camera's axes) and translation (mm) at the end.
  Eigen::Vector3d rotation_deg = Eigen::Vector3d::Zero();
  Eigen::Vector3d translation_mm = Eigen::Vector3d::Zero();
  // Start pose: on the centreline at start_s_mm, offset in the cross-section (x, y, mm) and
  // turned by start_rotation_deg (rotation vector, camera axes) from looking down the axis.
  double start_s_mm = 0.0;
  Eigen::Vector2d start_offset_mm = Eigen::Vector2d::Zero();
  Eigen::Vector3d start_rotation_deg = Eigen::Vector3d::Zero();
  // long: distance travelled forward before coming back, roll over the whole pass, tremor.
  double long_distance_mm = 250.0;
  double long_roll_deg = 60.0;
  double tremor_rotation_deg = 1.5;   // amplitude of each rotation component
  double tremor_translation_mm = 1.0;  // amplitude of the lateral offset components
  uint64_t seed = 1;                  // tremor
  int NumFrames() const;
  absl::Status Validate() const;
};

struct Trajectory {
  std::vector<Eigen::Isometry3d> world_from_cam;  // one per frame, mm
  std::vector<double> timestamps_s;
};

// The totals (rotation vector in deg, translation in mm) of motions "1".."4"; error otherwise.
absl::Status PaperMotion(const std::string& motion, Eigen::Vector3d* rotation_deg,
                         Eigen::Vector3d* translation_mm);

absl::StatusOr<Trajectory> MakeTrajectory(const TrajectoryOptions& options,
                                          const Centreline& centreline);

}  // namespace haustra::synth
