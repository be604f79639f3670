// Stage 5 of Xu et al. (Sec. 3, Eq. 8-9): dense optical flow from the reference to a target frame.
// cv::DISOpticalFlow gives the coarse-to-fine patch flow; cv::VariationalRefinement then minimises
// Brox et al.'s energy (gray and gradient constancy data term, smoothness term, Charbonnier
// penalty sqrt(s^2 + 0.001^2)) on it. The flow is computed on a downscaled copy when the image is
// larger than max_side_px and scaled back, which keeps the cost per frame bounded.
#pragma once

#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace haustra {

struct FlowOptions {
  // cv::DISOpticalFlow preset: 0 = ultrafast, 1 = fast, 2 = medium.
  int dis_preset = 1;
  // Working resolution: the longer image side is scaled down to at most this many px.
  int max_side_px = 320;
  // DIS patch size and stride (px at the working resolution).
  int patch_size_px = 8;
  int patch_stride_px = 4;
  // Gradient-descent iterations per DIS patch.
  int gradient_descent_iterations = 16;
  // Variational refinement (Eq. 9): outer fixed-point iterations (0 = DIS only), inner SOR
  // iterations, smoothness weight alpha, gray-constancy weight delta, gradient-constancy weight
  // gamma (OpenCV's names).
  int refinement_fixed_point_iterations = 5;
  int refinement_sor_iterations = 5;
  float refinement_alpha = 20.0f;
  float refinement_delta = 5.0f;
  float refinement_gamma = 10.0f;
  absl::Status Validate() const;
};

// Flow from reference to target: CV_32FC2, (dx, dy) px at the input resolution, such that
// reference pixel p corresponds to target pixel p + flow(p). Both images CV_8UC1, same size.
absl::StatusOr<cv::Mat> ComputeFlow(const cv::Mat& reference_gray, const cv::Mat& target_gray,
                                    const FlowOptions& options);

}  // namespace haustra
