// Stages 7 and 8 of Xu et al. (Sec. 3, Eq. 10-12): the rigid motion Omega = ref_from_target that
// minimises sum ||Q - Omega P||^2 over corresponding 3D contour points of same-label folds
// (Q in the reference camera, P in the target camera), closed form by Eigen::umeyama (rigid),
// made robust by RANSAC on minimal sets and a refit on the inliers. The point correspondence
// inside a fold comes from the optical flow: reference point + flow -> nearest target point.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/geometry.h"

namespace haustra {

struct MotionOptions {
  // RANSAC iterations on minimal sets of 3 correspondences.
  int ransac_iterations = 200;
  // Inlier threshold: a residual below this fraction of the median distance of the reference
  // points from the camera (depth errors scale with depth; works in mm and in relative units).
  double inlier_fraction_of_depth = 0.06;
  // Refit rounds on the inliers after RANSAC.
  int refit_rounds = 3;
  // Fewer correspondences (or inliers) than this: no motion.
  int min_correspondences = 12;
  // Refinement on the target's rays (when they are given): the 3D-3D Omega is refined by
  // minimising the reprojection error of the reference points Q onto the target's flow rays
  // (Levenberg-Marquardt, cv::solvePnPRefineLM on normalised coordinates). The rays come from
  // the flow, which is far more precise than the target's brightness depth, so rotation and the
  // direction of the translation improve; the reference depths keep the scale.
  bool refine_on_rays = false;
  // Correspondences whose ray error exceeds this multiple of the median ray error are dropped
  // before the refinement.
  double ray_outlier_factor = 3.0;
  absl::Status Validate() const;
};

struct MotionEstimate {
  Eigen::Isometry3d ref_from_target = Eigen::Isometry3d::Identity();
  double rms_residual = 0.0;  // over the inliers, units of the points (mm or relative)
  int inliers = 0;
  int correspondences = 0;
  std::vector<bool> inlier_mask;
};

// Omega from corresponding points (q[i] <-> p[i]). rng: the session's generator.
// target_rays (optional, same size): unit rays of the target pixels that correspond to q[i]
// (reference pixel + flow), for the ray refinement.
absl::StatusOr<MotionEstimate> EstimateMotion(const Points3d& q_ref, const Points3d& p_target,
                                              const MotionOptions& options, std::mt19937& rng,
                                              const Points3d* target_rays = nullptr);

// Correspondences of one fold: each reference point (2D + 3D) displaced by the flow lands near
// the target contour; its nearest target point (within max_distance_px) is its partner.
// Appends to q_ref / p_target, and, when camera and target_rays are given, the unit ray of the
// flow-displaced reference pixel to target_rays (and its reference index to ref_indices).
// The ridge is an occluding edge, where the flow mixes the fold with the farther wall behind it:
// the flow is read flow_offset_px outwards (away from lumen_px, on the fold's own camera-facing
// flank) and applied to the ridge point. flow_offset_px = 0 reads it on the ridge.
struct CorrespondenceOptions {
  double max_distance_px = 4.0;
  double flow_offset_px = 0.0;
  Eigen::Vector2d lumen_px = Eigen::Vector2d::Zero();
};
void FoldCorrespondences(const std::vector<Eigen::Vector2d>& ref_px, const Points3d& ref_3d,
                         const std::vector<bool>& ref_valid,
                         const std::vector<Eigen::Vector2d>& target_px, const Points3d& target_3d,
                         const std::vector<bool>& target_valid, const cv::Mat& flow,
                         const CorrespondenceOptions& options, Points3d* q_ref, Points3d* p_target,
                         const Camera* camera = nullptr, Points3d* target_rays = nullptr,
                         std::vector<int>* ref_indices = nullptr);

// Eq. 12: keeps the Omega with the least residual over a reference's targets.
struct BestOmega {
  int64_t frame_index = -1;
  Eigen::Isometry3d ref_from_target = Eigen::Isometry3d::Identity();
  double rms_residual = 0.0;
  // Offers one target's estimate; returns true when it became the best.
  bool Offer(int64_t index, const MotionEstimate& estimate);
  void Reset() { *this = BestOmega{}; }
};

}  // namespace haustra

namespace haustra {

// Beyond Eq. 10: the rotation and the direction of the translation from the epipolar geometry
// of the flow (the essential matrix of unit-ray correspondences, RANSAC, cv::findEssentialMat and
// cv::recoverPose on normalised coordinates). It needs no depth, so the brightness depth's
// per-fold errors do not leak into the rotation; the length of the translation then comes from
// the brightness depth of the reference contours (the median ratio of brightness depth to
// unit-baseline triangulated depth), which keeps the session's one scale.
struct EpipolarOptions {
  // RANSAC threshold on the normalised image plane (tan units; 0.003 ~ 0.35 px at f = 117 px).
  double ransac_threshold = 0.003;
  double confidence = 0.999;
  // Cap on the RANSAC iterations (cv::findEssentialMat's maxIters; it stops earlier once the
  // confidence is reached).
  int ransac_max_iterations = 1000;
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
  // The refinement's loss: 0 = least squares on the rays within refine_inlier_rad (two rounds,
  // the refined model re-selects them); N > 0 = N rounds of iteratively reweighted least squares
  // with Cauchy weights 1 / (1 + (e / refine_inlier_rad)^2), rays within cauchy_cutoff x
  // refine_inlier_rad. A hard threshold near the flow's noise level makes the minimum depend
  // on which rays the start lets in; the Cauchy cost is smooth.
  int cauchy_rounds = 0;
  double cauchy_cutoff = 6.0;
  absl::Status Validate() const;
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

// ref_rays[i] <-> target_rays[i] (unit rays, the same world point seen from both cameras).
// OutOfRange when the inliers' median parallax is below min_median_parallax_rad (no translation
// direction: a property of the rays, whatever the estimator); FailedPrecondition for too few
// rays or inliers. The translation's sign (the epipolar error is the same for t and -t) is the
// one that puts more inliers in front of both cameras, here and in RefineEpipolarFromStarts (a
// refinement started forwards would otherwise stay forwards when the capsule backs away).
absl::StatusOr<EpipolarMotion> EstimateEpipolarMotion(const Points3d& ref_rays,
                                                      const Points3d& target_rays,
                                                      const EpipolarOptions& options);

// The refinement of EstimateEpipolarMotion alone (no RANSAC): Levenberg-Marquardt on the angular
// epipolar error of the rays within options.refine_inlier_rad of the start pose (|t| irrelevant;
// the result has |t| = 1). Returns the start (normalised) when too few rays qualify.
Eigen::Isometry3d RefineEpipolarMotion(const Points3d& ref_rays, const Points3d& target_rays,
                                       const Eigen::Isometry3d& start, const EpipolarOptions& options);

// The epipolar motion without RANSAC: each start pose (e.g. the previous frame's epipolar motion
// against the same reference, the 3D-3D Omega) is refined as RefineEpipolarMotion, first on the
// inliers within start_inlier_factor x refine_inlier_rad, then within refine_inlier_rad; the one
// with the least MSAC cost (errors capped at refine_inlier_rad) wins. A few LM runs instead of
// findEssentialMat's hundreds of 5-point hypotheses on noisy rays (at 320 x 320, ~900 rays:
// RANSAC took 70-200 ms per frame). Inliers and parallax as EstimateEpipolarMotion.
absl::StatusOr<EpipolarMotion> RefineEpipolarFromStarts(const Points3d& ref_rays, const Points3d& target_rays,
                                                        const std::vector<Eigen::Isometry3d>& starts,
                                                        const EpipolarOptions& options);

// Distance along the reference ray a of the point seen along the target ray b (target camera
// coordinates), by the midpoint of the closest approach; parallax: the angle between the two
// rays in the reference frame. Returns <= 0 when the rays do not meet in front of the cameras.
double TriangulateAlongReferenceRay(const Eigen::Vector3d& a_ref, const Eigen::Vector3d& b_target,
                                    const Eigen::Isometry3d& ref_from_target,
                                    double* parallax_rad = nullptr);

}  // namespace haustra
