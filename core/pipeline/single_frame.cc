#include "core/pipeline/single_frame.h"

#include <chrono>
#include <utility>

#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "core/pipeline/bam.h"

namespace haustra {
namespace {

using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

}  // namespace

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
                                                 const FrameStageOptions& options) {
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

  auto t0 = Clock::now();
  auto lumen = DetectLumen(out.gray, valid_mask, options.lumen);
  out.timings.push_back({"lumen", MsSince(t0)});
  if (!lumen.ok()) return lumen.status();
  out.lumen = *lumen;
  if (!out.lumen.found) {
    out.status = FrameStatus::kNoLumen;
    out.message = "no lumen found";
    return out;
  }
  if (auto ray = camera.Unproject(out.lumen.centre_px)) out.lumen_ray = *ray;

  t0 = Clock::now();
  auto contours = ExtractFoldContours(out.gray, valid_mask, out.lumen, options.contours);
  out.timings.push_back({"contours", MsSince(t0)});
  if (!contours.ok()) return contours.status();

  t0 = Clock::now();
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
  out.timings.push_back({"depth", MsSince(t0)});
  if (out.contours.empty()) {
    out.status = FrameStatus::kNoContours;
    out.message = "no usable fold contour";
  }
  return out;
}

namespace {

class SingleFrameReconstructor : public Reconstructor {
 public:
  SingleFrameReconstructor(const Camera& camera, const LightCalibration& light,
                           FrameStageOptions options)
      : camera_(camera), light_(light), options_(std::move(options)), valid_mask_(camera.ValidMask()) {}

  absl::StatusOr<FrameResult> ProcessFrame(const FrameInput& frame) override {
    if (last_index_ && frame.index <= *last_index_)
      return absl::InvalidArgumentError(absl::StrCat("frame index ", frame.index, " out of order"));
    const auto t0 = Clock::now();
    auto folds = ReconstructFrameFolds(frame.image, camera_, valid_mask_, light_, options_);
    if (!folds.ok()) return folds.status();
    last_index_ = frame.index;
    FrameResult r = FrameResultHeader(frame, *folds, light_);
    if (folds->status == FrameStatus::kOk) {
      r.contours = std::move(folds->contours);
      for (size_t i = 0; i < r.contours.size(); ++i) {
        r.contours[i].label = static_cast<int>(i);  // per frame: no registry without motion
        r.contours[i].points_ref_mm = r.contours[i].points_cam_mm;
        r.contours[i].points_world_mm = r.contours[i].points_cam_mm;
      }
      if (!reference_) {
        // The first frame with folds is the session's world frame and its model.
        reference_ = frame.index;
        r.status = FrameStatus::kReference;
        r.has_pose = true;
        r.reference_index = frame.index;
        model_.trajectory.push_back({frame.index, frame.timestamp_s, Eigen::Isometry3d::Identity()});
        // The same ring representation as the bam model (azimuth bins), from one observation.
        for (const auto& c : r.contours) {
          FoldObservation o;
          o.frame_index = frame.index;
          o.points_world_mm = c.points_cam_mm;
          o.lumen_axis_world = folds->lumen_ray;
          o.closed = c.closed;
          RegisteredFold f = FuseFold(c.label, {o}, FusionOptions{});
          if (f.points_world_mm.size() >= 3) model_.folds.push_back(std::move(f));
        }
        // The same doubled-ring test as the bam model (one observation each: no residual, so
        // closed rings win over open ones), so that the baseline is not penalised for an edge
        // found twice on one fold's flank.
        model_.folds = DropDoubledRings(std::move(model_.folds),
                                        std::vector<double>(model_.folds.size(), 0.0),
                                        FusionOptions{}.max_duplicate_distance_fraction);
      } else {
        r.reference_index = *reference_;
        r.message = "single-frame: no motion";
      }
    }
    r.timings.push_back({"total", MsSince(t0)});
    return r;
  }

  ReconstructionModel Model() const override {
    ReconstructionModel m = model_;
    m.metric_scale = light_.known;
    return m;
  }
  std::string_view pipeline_name() const override { return "single-frame"; }

 private:
  Camera camera_;
  LightCalibration light_;
  FrameStageOptions options_;
  cv::Mat valid_mask_;
  std::optional<int64_t> reference_;
  std::optional<int64_t> last_index_;
  ReconstructionModel model_;
};

}  // namespace

absl::StatusOr<std::unique_ptr<Reconstructor>> MakeSingleFrameReconstructor(
    const Camera& camera, const LightCalibration& light, const PipelineOptions& options) {
  auto stage = FrameStageOptionsFrom(options);
  if (!stage.ok()) return stage.status();
  if (auto s = stage->Validate(); !s.ok()) return s;
  return std::unique_ptr<Reconstructor>(new SingleFrameReconstructor(camera, light, *stage));
}

}  // namespace haustra
