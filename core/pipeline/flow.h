// Stage 5 of Xu et al. (Sec. 3, Eq. 8-9): dense optical flow from the reference to a target frame.
// cv::DISOpticalFlow gives the coarse-to-fine patch flow; cv::VariationalRefinement then minimises
// Brox et al.'s energy (gray and gradient constancy data term, smoothness term, Charbonnier
// penalty sqrt(s^2 + 0.001^2)) on it. DIS runs on a copy downscaled to max_side_px, the refinement
// on one downscaled to refinement_max_side_px (the DIS flow scaled to it), and the flow is scaled
// back to the input size, which keeps the cost per frame bounded.
#pragma once

#include <optional>

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <opencv2/video/tracking.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pipeline/flow_field.h"

namespace haustra {

// cv::DISOpticalFlow's presets (its PRESET_ULTRAFAST, PRESET_FAST, PRESET_MEDIUM).
enum class DisPreset { kUltrafast = 0, kFast = 1, kMedium = 2 };

struct FlowOptions {
  // The DIS preset the patch settings below start from.
  DisPreset dis_preset = DisPreset::kFast;
  // DIS working resolution: the longer image side is scaled down to at most this many px, >= 32.
  int max_side_px = 320;
  // Refinement working resolution: the variational refinement runs on copies whose longer side
  // is at most this many px (never larger than the DIS working size), seeded with the DIS flow
  // scaled to that size, >= 32. Its cost grows with the pixel count (at 160 px a quarter of
  // refining at 320 px); 320 refines at the DIS resolution.
  int refinement_max_side_px = 160;
  // DIS patch size (>= 4) and stride (1 .. patch size), px at the working resolution.
  int patch_size_px = 8;
  int patch_stride_px = 6;
  // Gradient-descent iterations per DIS patch, >= 1.
  int gradient_descent_iterations = 8;
  // Variational refinement (Eq. 9): outer fixed-point iterations (>= 0; 0 = DIS only), inner SOR
  // iterations (>= 1), smoothness weight alpha, gray-constancy weight delta, gradient-constancy
  // weight gamma (OpenCV's names, >= 0).
  int refinement_fixed_point_iterations = 3;
  int refinement_sor_iterations = 5;
  float refinement_alpha = 20.0f;
  float refinement_delta = 5.0f;
  float refinement_gamma = 10.0f;
  // DIS's finest pyramid level, 0..6 (0 = the working resolution; the flow is upsampled
  // bilinearly from it); -1 = the preset's (2 for ultrafast and fast, 1 for medium). The
  // epipolar motion needs the finer flow of level 1.
  int dis_finest_scale = 1;
  absl::Status Validate() const;
};

// The DIS and variational-refinement instances of one caller, reused from call to call: each
// owns ~30 working buffers of the image size, and allocating and freeing them on every call made
// glibc return the memory to the kernel and page-fault it back in each frame (at 320 x 320 that
// cost 3-4x the computation itself). OpenCV's DIS keeps some state from call to call (a session
// served on a worker thread whose instances had run another session gave other poses), so the
// workspace belongs to one session, never to a thread: a session's results then depend only on
// its own frames.
struct FlowWorkspace {
  std::optional<DisPreset> preset;
  int preset_finest_scale = 2;
  cv::Ptr<cv::DISOpticalFlow> dis;
  cv::Ptr<cv::VariationalRefinement> refine;
};

// Flow from reference to target: CV_32FC2, (dx, dy) px at the input resolution, such that
// reference pixel p corresponds to target pixel p + flow(p). Both images CV_8UC1, same size.
// initial_flow (optional; CV_32FC2 at the input size, e.g. the reference's flow to an earlier
// target) seeds DIS's coarsest level instead of zero, so that large displacements start near
// their value. workspace: the caller's instances (nullptr = fresh ones for this call).
absl::StatusOr<cv::Mat> ComputeFlow(const cv::Mat& reference_gray, const cv::Mat& target_gray,
                                    const FlowOptions& options, const cv::Mat& initial_flow = cv::Mat(),
                                    FlowWorkspace* workspace = nullptr);

// A turn of the image about a centre (input px): x -> centre + Rot(angle) (x - centre), with
// Rot(a) = [cos a, -sin a; sin a, cos a] in (x right, y down) pixel coordinates. A camera rolled
// by phi about its optical axis (ref_from_target = Rz(phi)) sees the reference's pixels turned by
// -phi about the principal point (exactly, for a lens symmetric about its axis with fx = fy).
struct ImageTurn {
  double angle_rad = 0.0;
  Eigen::Vector2d centre_px = Eigen::Vector2d::Zero();
  Eigen::Vector2d Apply(const Eigen::Vector2d& x) const;
  ImageTurn Inverse() const { return {-angle_rad, centre_px}; }
};

// The same flow at the resolution it is computed at (the refinement's working size, or DIS's
// without a refinement), read at input pixels (FlowField::At); ComputeFlow is this upsampled.
// initial_flow: a FlowField of the same input size (e.g. the previous target's), or empty.
// target_turn (optional): the turn expected between the images (a roll); the flow is computed
// against the target turned back by it, so that DIS and the refinement, which under-measure a
// turn (the aperture problem on round folds, and a smoothness that resists a flow's curl), see
// only what the turn leaves, and the turn is composed back into the result: the same
// correspondences, p -> p + flow(p) in the target as given.
absl::StatusOr<FlowField> ComputeFlowField(const cv::Mat& reference_gray, const cv::Mat& target_gray,
                                           const FlowOptions& options, const FlowField& initial_flow,
                                           FlowWorkspace* workspace = nullptr,
                                           const std::optional<ImageTurn>& target_turn = std::nullopt);

// The flow p -> p + flow(p) followed by the turn: p -> turn(p + flow(p)) - p, at every sample of
// the field (its positions in input px, as FlowField::At maps them).
void ComposeTurn(const ImageTurn& turn, FlowField* flow);

}  // namespace haustra
