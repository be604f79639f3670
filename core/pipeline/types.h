// The pipeline's value types: a frame as it arrives, what the stages find in it (lumen, fold
// contours), a frame's result (status, pose, why it got the motion it got) and the session's
// accumulated model. Plain values, shared by every stage and pipeline; the interface that
// produces them is in reconstructor.h.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "core/common/fold_ring.h"
#include "core/common/geometry.h"

namespace haustra {

// One decoded frame as the capsule gave it.
struct FrameInput {
  cv::Mat image;            // 8-bit, 1 (gray) or 3 (BGR) channels, the camera's size
  int64_t index = 0;        // frame index within the session (0, 1, 2, ...)
  double timestamp_s = 0.0;
};

enum class FrameStatus {
  kOk = 0,              // contours found and registered, pose estimated
  kReference = 1,       // this frame became a (new) reference; its pose is chained
  kNoLumen = 2,         // no lumen found (e.g. facing the wall); no contours
  kNoContours = 3,      // a lumen but no usable fold contour
  kTrackingLost = 4,    // contours found but too few in common with the reference: no pose
  kBadImage = 5,        // black, saturated or featureless image
};
std::string_view FrameStatusName(FrameStatus status);

// Where a frame's motion (Omega = ref_from_frame) came from.
enum class MotionSource {
  kNone = 0,            // no motion: a frame without pose, or the session's first reference
  kEpipolar = 1,        // the flow's epipolar geometry, its length from the brightness depth
  kRegistration3d = 2,  // the 3D-3D registration of same-label contour points (Eq. 10-11)
  // The flow's epipolar rotation and translation direction, the translation's length that of the
  // 3D-3D registration along that direction: where too few contour points triangulate for the
  // brightness depth's length (MotionFailure::kTooFewScalePoints).
  kEpipolarRegistrationLength = 3,
};
std::string_view MotionSourceName(MotionSource source);

// Why a motion estimator gave no motion for a frame.
enum class MotionFailure {
  kNone = 0,
  kNoCommonFold = 1,             // 3D-3D: no fold in common with the reference
  kTooFewCorrespondences = 2,    // 3D-3D: fewer point correspondences than MotionOptions needs
  kTooFewRegistrationInliers = 3,  // 3D-3D: too few correspondences agree on one motion
  kParallaxTooSmall = 4,         // epipolar: the rays' parallax leaves no translation direction
  kTooFewEpipolarInliers = 5,    // epipolar: too few rays or inliers for the epipolar geometry
  kTooFewScalePoints = 6,        // epipolar: too few contour points for the translation's length
  kInlierFractionTooLow = 7,     // epipolar: the RANSAC's best inlier fraction is below what its
                                 // iteration cap can trust (EpipolarOptions::ransac_max_iterations)
  kRegistrationDisagrees = 8,    // 3D-3D: its rotation is farther from the optical flow's rotation
                                 // than BamOptions::max_registration_disagreement_deg
};
std::string_view MotionFailureName(MotionFailure failure);

// Why a frame became a reference.
enum class ReferenceReason {
  kNone = 0,            // the frame is not a new reference
  kFirst = 1,           // the session's first frame with folds: the world frame
  kFewCommonFolds = 2,  // fewer than min_common_label_fraction of the reference's folds left
  kEpipolarLost = 3,    // the epipolar motion, which had registered frames, was lost
  // Tracking was lost for BamOptions::relocalise_after_lost_frames frames: the session starts
  // again from this frame, posed where the last posed frame was (a guess; the path has a gap).
  kRelocalised = 4,
};
std::string_view ReferenceReasonName(ReferenceReason reason);

struct Lumen {
  bool found = false;
  Eigen::Vector2d centre_px = Eigen::Vector2d::Zero();
  double area_px = 0.0;
  double mean_gray = 0.0;                   // in the smoothed image, 0..255
  std::vector<Eigen::Vector2d> outline_px;  // region boundary
  // How plainly the lumen stands out, 0..1 (lumen.h: contrast with its surround x the closed
  // part of its outline x its solidity); 0 when not found.
  double confidence = 0.0;
};

struct FoldContour {
  int label = -1;                           // registry label (0#, 1#, ...); -1 = unlabelled
  bool closed = false;                      // a ring around the lumen, or an honest partial
  std::vector<Eigen::Vector2d> points_px;   // in order around the lumen
  Points3d points_ref_mm;                   // in the current reference camera's coordinates
  Points3d points_world_mm;                 // in the session's world frame (first reference)
  Points3d points_cam_mm;                   // in this frame's own camera coordinates
};

struct StageTiming {
  std::string stage;  // "lumen", "contours", "depth", "flow", "registry", "motion", "flow_refine", ...
  double ms = 0.0;
};

struct FrameResult {
  int64_t index = 0;
  double timestamp_s = 0.0;
  FrameStatus status = FrameStatus::kOk;
  std::string message;  // human-readable detail for the status

  Lumen lumen;
  std::vector<FoldContour> contours;

  // Pose of this frame. has_pose is false when the frame could not be registered.
  bool has_pose = false;
  int64_t reference_index = 0;                                       // current reference frame
  Eigen::Isometry3d ref_from_frame = Eigen::Isometry3d::Identity();  // Omega, mm
  Eigen::Isometry3d world_from_frame = Eigen::Isometry3d::Identity();
  double omega_residual_mm = 0.0;  // RMS residual of the contour registration
  int omega_inliers = 0;           // correspondences kept
  // How far the pose can be trusted, [0, 1] (0 without a pose; 1 for the session's first
  // reference, the world frame by definition). bam: the fraction of the flow's epipolar grid
  // rays consistent with the pose, times 1 / (1 + sigma^2 / BamOptions::pose_confidence_sigma_deg^2),
  // sigma^2 = pose_rotation_sigma_deg^2 + pose_direction_sigma_deg^2, the marginal 1-sigma
  // uncertainties (Gauss-Newton covariance of the angular epipolar error at the pose) of its
  // rotation and translation direction against the reference, deg. A reference keeps the
  // confidence of the pose it was registered with; a relocalised one (posed at the last pose) has 0.
  double pose_confidence = 0.0;
  double pose_rotation_sigma_deg = 0.0;
  double pose_direction_sigma_deg = 0.0;
  // Where the capsule is along its way (TravelMeter over the posed frames' positions, this
  // frame's included when it has a pose; carried over when it has none), in the session's unit
  // (mm with light calibration): the path length travelled since the session's first frame, and
  // the distance from the start along the way in (a return leg brings it back down).
  double travel_distance_mm = 0.0;
  double distance_from_start_mm = 0.0;

  // Why the frame got the motion it got: its source, why the epipolar motion was not used
  // (kNone when it was, or was not tried), why the 3D-3D registration gave none (kNone unless
  // the frame is kTrackingLost), and why the frame became a reference.
  MotionSource motion_source = MotionSource::kNone;
  MotionFailure epipolar_failure = MotionFailure::kNone;
  MotionFailure registration_failure = MotionFailure::kNone;
  ReferenceReason reference_reason = ReferenceReason::kNone;

  // The best Omega so far against the current reference (Eq. 12): the target with the least
  // residual. best_omega_index is that target's frame index (-1 = none yet).
  int64_t best_omega_index = -1;
  Eigen::Isometry3d best_ref_from_frame = Eigen::Isometry3d::Identity();
  double best_omega_residual_mm = 0.0;

  bool metric_scale = false;  // lengths are mm (light calibrated) or relative units
  std::vector<StageTiming> timings;
  cv::Mat depth_mm;  // optional dense ray-distance map (CV_32F), empty when not computed
};

// A fold of the session's registered model: every observation of one label fused in the world.
using RegisteredFold = FoldRing;

struct TrajectoryPoint {
  int64_t index = 0;
  double timestamp_s = 0.0;
  Eigen::Isometry3d world_from_frame = Eigen::Isometry3d::Identity();
};

// The session's accumulated model.
struct ReconstructionModel {
  bool metric_scale = false;
  // As FrameResult's, at the last frame the model reflects.
  double travel_distance_mm = 0.0;
  double distance_from_start_mm = 0.0;
  std::vector<RegisteredFold> folds;
  std::vector<TrajectoryPoint> trajectory;  // frames that have a pose, in order
  // The trajectory holds every trajectory_stride-th of the session's session_pose_count poses
  // and the last (TrajectoryStride; 1: all of them).
  int64_t trajectory_stride = 1;
  int64_t session_pose_count = 0;
};

// The least k whose every k-th of `count` poses and the last number at most max_points (>= 2);
// 1 when they all fit or max_points is 0 (no limit).
int64_t TrajectoryStride(int64_t count, int64_t max_points);
// The indices, in [0, count), of every stride-th pose and the last.
std::vector<int64_t> StridedIndices(int64_t count, int64_t stride);
// Those poses of `poses` (any random-access container of TrajectoryPoint), all of them when
// stride is 1.
template <typename Poses>
std::vector<TrajectoryPoint> StridedPoses(const Poses& poses, int64_t stride) {
  if (stride <= 1) return std::vector<TrajectoryPoint>(poses.begin(), poses.end());
  std::vector<TrajectoryPoint> out;
  for (int64_t i : StridedIndices(static_cast<int64_t>(poses.size()), stride)) {
    out.push_back(poses[static_cast<size_t>(i)]);
  }
  return out;
}

// Options shared by every pipeline; each pipeline reads the ones it needs.
struct PipelineOptions {
  // Depth model: "near_light" (inverse-square + Lambert, physically based) or "paper" (Eq. 7).
  std::string depth_model = "near_light";
  // Seed of the session's random number generator (RANSAC); results never depend on threads.
  uint64_t seed = 1;
  // Fraction of the reference's labels that must remain in common before a new reference, in
  // [0, 1].
  double min_common_label_fraction = 0.2;
  // Compute the optional dense depth map for each frame (costs time).
  bool dense_depth = false;
  absl::Status Validate() const;
};

}  // namespace haustra
