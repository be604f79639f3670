// The per-frame part of every pipeline (Xu et al., Sec. 2): lumen, fold contours, back-projection
// and brightness depth of one frame.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/pipeline/contours.h"
#include "core/pipeline/depth.h"
#include "core/pipeline/lumen.h"
#include "core/pipeline/types.h"

namespace haustra {

struct FrameStageOptions {
  LumenOptions lumen;
  ContourOptions contours;
  DepthOptions depth;
  // Bad image: mean gray of the valid pixels below dark_gray or above bright_gray, or their
  // standard deviation below min_std_gray (black, saturated or featureless).
  double dark_gray = 6.0;
  double bright_gray = 245.0;
  double min_std_gray = 2.0;
  // Contours with fewer valid 3D points than this are dropped.
  int min_contour_points = 8;
  absl::Status Validate() const;
};

// Builds the per-frame options from the pipeline options (depth model).
absl::StatusOr<FrameStageOptions> FrameStageOptionsFrom(const PipelineOptions& options);

// One frame's folds: contours in 2D and in the frame's camera coordinates (points_cam_mm,
// mm or relative units); points without a depth are dropped so points_px and points_cam_mm stay
// aligned. Labels are -1. status is kOk, kBadImage, kNoLumen or kNoContours.
struct FrameFolds {
  FrameStatus status = FrameStatus::kOk;
  std::string message;
  cv::Mat gray;                     // CV_8UC1 (the input converted)
  Lumen lumen;
  Eigen::Vector3d lumen_ray = Eigen::Vector3d::UnitZ();  // unit ray through the lumen centre
  std::vector<FoldContour> contours;
  std::vector<StageTiming> timings;
};

// Checks the frame against the camera: InvalidArgument for a wrong size or type.
absl::Status CheckFrameImage(const cv::Mat& image, const Camera& camera);

// Runs lumen -> contours -> back-projection -> depth on one frame. valid_mask:
// camera.ValidMask(), computed once per session. lumen_prior: the previous frame's lumen (null
// = none), a tie-break for the lumen stage.
absl::StatusOr<FrameFolds> ReconstructFrameFolds(const cv::Mat& image, const Camera& camera,
                                                 const cv::Mat& valid_mask,
                                                 const LightCalibration& light,
                                                 const FrameStageOptions& options,
                                                 const Lumen* lumen_prior = nullptr);

// The part of a frame's result that every pipeline fills the same way: index, timestamp,
// status, message, lumen, timings and the scale (metric when the light is calibrated).
FrameResult FrameResultHeader(const FrameInput& frame, const FrameFolds& folds,
                              const LightCalibration& light);
}  // namespace haustra
