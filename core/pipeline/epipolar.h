// Beyond Eq. 10 of Xu et al.: the rotation and the direction of the translation from the
// epipolar geometry of the flow's unit-ray correspondences (cv::findEssentialMat and
// cv::recoverPose on normalised coordinates, refined by Levenberg-Marquardt on the angular
// epipolar error). It needs no depth, so the brightness depth's per-fold errors do not leak into
// the rotation; the length of the translation comes from the brightness depth (bam.cc).
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/geometry.h"
#include "core/pipeline/types.h"

namespace haustra {

struct EpipolarOptions {
  // RANSAC inlier threshold: the angular epipolar error of the target ray from the epipolar
  // plane of the reference ray, rad, > 0 (0.003 ~ 0.35 px at f = 117 px).
  double ransac_threshold = 0.003;
  // Probability that the RANSAC draws at least one all-inlier minimal set, (0, 1).
  double confidence = 0.999;
  // Hard maximum of RANSAC iterations (minimal sets of 5 rays drawn and solved), >= 1. The
  // RANSAC stops earlier once log(1 - confidence) / log(1 - w^5) iterations are done, w the best
  // inlier fraction so far; the minimal solver costs ~0.25 ms per set on one core, so the cap
  // bounds the RANSAC at ~15 ms. With this cap the confidence holds only for inlier fractions
  // of at least (1 - (1 - confidence)^(1 / ransac_max_iterations))^(1/5) (0.64 at 60 and
  // 0.999): a best model below that fraction is a failure (kInlierFractionTooLow), not a motion.
  int ransac_max_iterations = 60;
  // Seed of the RANSAC's generator (each call starts from it: the same rays give the same motion).
  uint64_t ransac_seed = 1;
  // Below this median parallax (radians, after removing the rotation) the translation direction
  // is undefined: no epipolar motion.
  double min_median_parallax_rad = 0.004;
  // Rays closer than this to the lens plane (z of the unit ray) are not used.
  double min_ray_z = 0.1;
  int min_points = 30;
  // Refinement after RANSAC (the 5-point model of one minimal set is only as good as those 5
  // rays): Levenberg-Marquardt (cv::LMSolver) over the rotation and the direction of the
  // translation, minimising the angular distance of each inlier's reference ray from its
  // epipolar plane (the plane through the baseline and the target ray): a geometric error on
  // the unit sphere, equally valid at every field angle of a fisheye lens. 0 = no refinement.
  int refine_iterations = 30;
  // Inliers of the refinement: angular epipolar error below this (radians, ~0.5 px at
  // f = 117 px). The RANSAC inliers start it, the refined model's inliers finish it.
  double refine_inlier_rad = 0.004;
  // RefineEpipolarFromStarts: a start's first refinement takes its inliers within this multiple
  // of refine_inlier_rad (a start a few tenths of a degree off has few inliers at the final
  // threshold, and they lie on one side). 1 = no wide stage (a start known to be close).
  double start_inlier_factor = 4.0;
  absl::Status Validate() const;
};

// What EstimateEpipolarMotion's RANSAC did.
struct EpipolarRansacSummary {
  int candidates = 0;  // rays usable by the RANSAC (both at z >= min_ray_z)
  int iterations = 0;  // minimal sets drawn, <= ransac_max_iterations
  // The adaptive iteration count at the end (from the best inlier fraction, capped).
  int required_iterations = 0;
  int inliers = 0;  // of the best RANSAC model, before the refinement
  double inlier_fraction = 0.0;  // inliers / candidates
  // The least inlier fraction the iteration cap can trust at the confidence (see
  // EpipolarOptions::ransac_max_iterations).
  double min_inlier_fraction = 0.0;
  // kNone on success; kTooFewEpipolarInliers (too few rays, inliers or points in front),
  // kInlierFractionTooLow, kParallaxTooSmall.
  MotionFailure failure = MotionFailure::kNone;
};

struct EpipolarMotion {
  Eigen::Isometry3d ref_from_target_unit = Eigen::Isometry3d::Identity();  // |t| = 1
  int inliers = 0;
  double median_parallax_rad = 0.0;
  // RMS angular epipolar error of the inliers (radians).
  double rms_error_rad = 0.0;
  std::vector<bool> inlier_mask;
};

// Angular distance (radians) of the reference ray a from the epipolar plane spanned by the
// baseline and the target ray b under ref_from_target (|t| irrelevant).
double EpipolarAngleError(const Eigen::Vector3d& a_ref, const Eigen::Vector3d& b_target,
                          const Eigen::Isometry3d& ref_from_target);

// The rays (reference and target both at z >= options.min_ray_z) whose angular epipolar error
// under ref_from_target is at most options.refine_inlier_rad: the inliers of the refinements.
std::vector<bool> EpipolarInliers(const Points3d& ref_rays, const Points3d& target_rays,
                                  const Eigen::Isometry3d& ref_from_target, const EpipolarOptions& options);

// ref_rays[i] <-> target_rays[i] (unit rays, the same world point seen from both cameras), by
// RANSAC over minimal sets of 5 rays (OpenCV's 5-point solver, cv::findEssentialMat on the 5
// rays' normalised coordinates), scored by the angular epipolar error, then the LM refinement.
// The RANSAC does at most options.ransac_max_iterations iterations (adaptive count below it).
// OutOfRange when the inliers' median parallax is below min_median_parallax_rad (no translation
// direction: a property of the rays, whatever the estimator); FailedPrecondition for too few
// rays or inliers, or an inlier fraction below what the iteration cap can trust; *summary
// (optional) says which, and what the RANSAC did. The translation's sign (the epipolar error is
// the same for t and -t) is the one that puts more inliers in front of both cameras, here and
// in RefineEpipolarFromStarts (a refinement started forwards would otherwise stay forwards when
// the capsule backs away).
absl::StatusOr<EpipolarMotion> EstimateEpipolarMotion(const Points3d& ref_rays,
                                                      const Points3d& target_rays,
                                                      const EpipolarOptions& options,
                                                      EpipolarRansacSummary* summary = nullptr);

// The refinement of EstimateEpipolarMotion alone (no RANSAC): Levenberg-Marquardt on the angular
// epipolar error of the rays within options.refine_inlier_rad of the start pose (|t| irrelevant;
// the result has |t| = 1). Returns the start (normalised) when too few rays qualify.
Eigen::Isometry3d RefineEpipolarMotion(const Points3d& ref_rays, const Points3d& target_rays,
                                       const Eigen::Isometry3d& start, const EpipolarOptions& options);

// The epipolar motion without RANSAC: each start pose (e.g. the previous frame's epipolar motion
// against the same reference, the 3D-3D Omega) is refined as RefineEpipolarMotion, first on the
// inliers within start_inlier_factor x refine_inlier_rad, then within refine_inlier_rad; the one
// with the least MSAC cost (errors capped at refine_inlier_rad) wins. A few LM runs instead of
// the RANSAC's 5-point hypotheses (~0.25 ms each) on noisy rays. Inliers and parallax as
// EstimateEpipolarMotion.
absl::StatusOr<EpipolarMotion> RefineEpipolarFromStarts(const Points3d& ref_rays, const Points3d& target_rays,
                                                        const std::vector<Eigen::Isometry3d>& starts,
                                                        const EpipolarOptions& options);

// How well the flow's rays pin a pose down: the Gauss-Newton covariance sigma^2 (J^T J)^-1 of
// the 5 parameters of the angular epipolar error (rotation, translation direction) at `pose`,
// over the rays within options.refine_inlier_rad of it (sigma^2 = their sum of squared errors
// over (count - 5), J the error's Jacobian). A pose that the rays do not separate from a sideways translation (the
// rotation-for-translation valley of a narrow, forward-looking view) has a large marginal
// rotation sigma; a pose away from the rays' optimum has few inliers.
struct EpipolarUncertainty {
  int usable_rays = 0;  // rays with both z >= min_ray_z
  int inliers = 0;      // of those, within refine_inlier_rad of the pose
  double rotation_sigma_rad = 0.0;   // sqrt of the trace of the rotation block
  double direction_sigma_rad = 0.0;  // sqrt of the trace of the direction block
};

// nullopt when fewer than options.min_points rays are inliers, the pose has no translation
// direction, or J^T J is singular.
std::optional<EpipolarUncertainty> EpipolarPoseUncertainty(const Points3d& ref_rays,
                                                           const Points3d& target_rays,
                                                           const Eigen::Isometry3d& pose,
                                                           const EpipolarOptions& options);

// Distance along the reference ray a of the point seen along the target ray b (target camera
// coordinates), by the midpoint of the closest approach; parallax: the angle between the two
// rays in the reference frame. Returns <= 0 when the rays do not meet in front of the cameras.
double TriangulateAlongReferenceRay(const Eigen::Vector3d& a_ref, const Eigen::Vector3d& b_target,
                                    const Eigen::Isometry3d& ref_from_target,
                                    double* parallax_rad = nullptr);

}  // namespace haustra
