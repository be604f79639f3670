// Stage 5 of Xu et al. (Sec. 3, Eq. 8-9): dense optical flow from the reference to a target frame.
// cv::DISOpticalFlow gives the coarse-to-fine patch flow; cv::VariationalRefinement then minimises
// Brox et al.'s energy (gray and gradient constancy data term, smoothness term, Charbonnier
// penalty sqrt(s^2 + 0.001^2)) on it. DIS runs on a copy downscaled to max_side_px, the refinement
// on one downscaled to refinement_max_side_px (the DIS flow scaled to it), and the flow is scaled
// back to the input size, which keeps the cost per frame bounded.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/video/tracking.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace haustra {

struct FlowOptions {
  // cv::DISOpticalFlow preset: 0 = ultrafast, 1 = fast, 2 = medium.
  int dis_preset = 1;
  // DIS working resolution: the longer image side is scaled down to at most this many px.
  int max_side_px = 320;
  // Refinement working resolution: the variational refinement runs on copies whose longer side
  // is at most this many px (never larger than the DIS working size), seeded with the DIS flow
  // scaled to that size. Its cost grows with the pixel count: at 160 px it is a quarter of
  // refining at 320 px (BM_Flow 320 x 320: ~15 -> ~5 ms), and on the eval suite (4 motions,
  // 320 and 960, bam, near_light) the fold depth and circumference errors stayed the same and the
  // translation and rotation errors moved within the spread of other flow perturbations
  // (issue 3). 320 reproduces refining at the DIS resolution.
  int refinement_max_side_px = 160;
  // DIS patch size and stride (px at the working resolution). Stride 6 (the fast preset's 4
  // costs ~2x at dis_finest_scale 1) and 8 iterations keep DIS at the finer level within the
  // budget: at 320 x 320 the flow costs ~4.5 ms against ~6.5 ms with stride 4 and 16 iterations,
  // for the same motion errors on the eval suite (issue 3).
  int patch_size_px = 8;
  int patch_stride_px = 6;
  // Gradient-descent iterations per DIS patch.
  int gradient_descent_iterations = 8;
  // Variational refinement (Eq. 9): outer fixed-point iterations (0 = DIS only), inner SOR
  // iterations, smoothness weight alpha, gray-constancy weight delta, gradient-constancy weight
  // gamma (OpenCV's names). 3 outer iterations (OpenCV's presets use 5) cost ~0.7 ms less at
  // 160 px, and the eval suite's errors matched those of 5 within their noise (320: mean
  // translation 10.8 / rotation 13.0 % against 10.9 / 12.8 %; 960: 10.6 / 51.4 against
  // 10.7 / 52.2 %; depth and circumference unchanged).
  int refinement_fixed_point_iterations = 3;
  int refinement_sor_iterations = 5;
  float refinement_alpha = 20.0f;
  float refinement_delta = 5.0f;
  float refinement_gamma = 10.0f;
  // DIS's finest pyramid level (0 = the working resolution; the flow is upsampled bilinearly
  // from it); -1 = the preset's (2 for ultrafast and fast, 1 for medium). 1 (160 px at the 320 px
  // working size) instead of the fast preset's 2: the epipolar motion needs the finer flow. On
  // the eval suite (near_light, 4 motions) the rotation error at 960 x 720 went from 6-24 % to
  // 5-13 % and the translation error from 11-15 % to 8-11 %.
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
  int preset = -1;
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

}  // namespace haustra
