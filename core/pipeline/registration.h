// Stages 7 and 8 of Xu et al. (Sec. 3, Eq. 10-12), the 3D-3D registration: the rigid motion Omega = ref_from_target that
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
#include "core/pipeline/flow_field.h"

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
  absl::Status Validate() const;
};

struct MotionEstimate {
  Eigen::Isometry3d ref_from_target = Eigen::Isometry3d::Identity();
  double rms_residual = 0.0;  // over the inliers, units of the points (mm or relative)
  int inliers = 0;
  int correspondences = 0;
  std::vector<bool> inlier_mask;
};

// Omega from corresponding points (q_ref[i] <-> p_target[i]). rng: the session's generator.
// FailedPrecondition with fewer than options.min_correspondences correspondences or inliers.
absl::StatusOr<MotionEstimate> EstimateMotion(const Points3d& q_ref, const Points3d& p_target,
                                              const MotionOptions& options, std::mt19937& rng);

// Correspondences of one fold: each reference point (2D + 3D) displaced by the flow lands near
// the target contour; its nearest target point (within max_distance_px) is its partner.
// Appends to q_ref / p_target. With a camera, a displaced pixel the camera cannot unproject
// gives no correspondence, and target_rays (optional) gets the unit ray of each kept displaced
// pixel; ref_indices (optional) gets each kept reference index.
struct CorrespondenceOptions {
  // Largest distance of a flow-displaced reference point from its target partner, px.
  double max_distance_px = 4.0;
};
void FoldCorrespondences(const std::vector<Eigen::Vector2d>& ref_px, const Points3d& ref_3d,
                         const std::vector<bool>& ref_valid,
                         const std::vector<Eigen::Vector2d>& target_px, const Points3d& target_3d,
                         const std::vector<bool>& target_valid, const FlowField& flow,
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
