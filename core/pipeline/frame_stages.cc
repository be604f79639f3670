#include "core/pipeline/frame_stages.h"


#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "core/pipeline/stage_timer.h"

namespace haustra {
absl::Status FrameStageOptions::Validate() const {
  if (auto s = lumen.Validate(); !s.ok()) return s;
  if (auto s = contours.Validate(); !s.ok()) return s;
  if (auto s = depth.Validate(); !s.ok()) return s;
  if (!(dark_gray >= 0.0 && bright_gray <= 255.0 && dark_gray < bright_gray))
    return absl::InvalidArgumentError("need 0 <= dark_gray < bright_gray <= 255");
  if (!(min_std_gray >= 0.0)) return absl::InvalidArgumentError("min_std_gray must be >= 0");
  if (min_contour_points < 3) return absl::InvalidArgumentError("min_contour_points must be >= 3");
  return absl::OkStatus();
}

absl::StatusOr<FrameStageOptions> FrameStageOptionsFrom(const PipelineOptions& options) {
  if (auto s = options.Validate(); !s.ok()) return s;
  FrameStageOptions out;
  auto model = ParseDepthModel(options.depth_model);
  if (!model.ok()) return model.status();
  out.depth.model = *model;
  return out;
}

absl::Status CheckFrameImage(const cv::Mat& image, const Camera& camera) {
  if (image.empty()) return absl::InvalidArgumentError("empty image");
  if (image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3))
    return absl::InvalidArgumentError("image must be 8-bit gray or BGR");
  if (image.cols != camera.width_px() || image.rows != camera.height_px()) {
    return absl::InvalidArgumentError(absl::StrCat("image is ", image.cols, " x ", image.rows,
                                                   ", the camera ", camera.width_px(), " x ",
                                                   camera.height_px()));
  }
  return absl::OkStatus();
}

FrameResult FrameResultHeader(const FrameInput& frame, const FrameFolds& folds,
                              const LightCalibration& light) {
  FrameResult r;
  r.index = frame.index;
  r.timestamp_s = frame.timestamp_s;
  r.status = folds.status;
  r.message = folds.message;
  r.lumen = folds.lumen;
  r.metric_scale = light.known;
  r.timings = folds.timings;
  return r;
}

absl::StatusOr<FrameFolds> ReconstructFrameFolds(const cv::Mat& image, const Camera& camera,
                                                 const cv::Mat& valid_mask,
                                                 const LightCalibration& light,
                                                 const FrameStageOptions& options,
                                                 const Lumen* lumen_prior) {
  if (auto s = CheckFrameImage(image, camera); !s.ok()) return s;
  FrameFolds out;
  if (image.channels() == 3) {
    cv::cvtColor(image, out.gray, cv::COLOR_BGR2GRAY);
  } else {
    out.gray = image;
  }
  cv::Scalar mean, stddev;
  cv::meanStdDev(out.gray, mean, stddev, valid_mask);
  if (mean[0] < options.dark_gray || mean[0] > options.bright_gray || stddev[0] < options.min_std_gray) {
    out.status = FrameStatus::kBadImage;
    out.message = absl::StrCat("mean gray ", mean[0], ", std ", stddev[0]);
    return out;
  }

  const StageTimer lumen_timer;
  auto lumen = DetectLumen(out.gray, valid_mask, options.lumen, lumen_prior);
  out.timings.push_back({"lumen", lumen_timer.ms()});
  if (!lumen.ok()) return lumen.status();
  out.lumen = *lumen;
  if (!out.lumen.found) {
    out.status = FrameStatus::kNoLumen;
    out.message = "no lumen found";
    return out;
  }
  if (auto ray = camera.Unproject(out.lumen.centre_px)) out.lumen_ray = *ray;

  const StageTimer contours_timer;
  auto contours = ExtractFoldContours(out.gray, valid_mask, out.lumen, options.contours);
  out.timings.push_back({"contours", contours_timer.ms()});
  if (!contours.ok()) return contours.status();

  const StageTimer depth_timer;
  for (const auto& c2d : *contours) {
    const ContourRays rays = BackProject(camera, c2d.points_px);
    auto depth = EstimateDepth(out.gray, valid_mask, c2d.points_px, rays, out.lumen.centre_px,
                               c2d.closed, light, options.depth);
    if (!depth.ok()) return depth.status();
    FoldContour fold;
    fold.closed = c2d.closed;
    for (size_t i = 0; i < c2d.points_px.size(); ++i) {
      if (!depth->valid[i]) continue;
      fold.points_px.push_back(c2d.points_px[i]);
      fold.points_cam_mm.push_back(rays.rays[i] * depth->distance[i]);
    }
    if (static_cast<int>(fold.points_px.size()) < options.min_contour_points) continue;
    out.contours.push_back(std::move(fold));
  }
  out.timings.push_back({"depth", depth_timer.ms()});
  if (out.contours.empty()) {
    out.status = FrameStatus::kNoContours;
    out.message = "no usable fold contour";
  }
  return out;
}

}  // namespace haustra
