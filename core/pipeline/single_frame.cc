#include "core/pipeline/single_frame.h"

#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/pipeline/frame_stages.h"
#include "core/pipeline/fusion.h"
#include "core/pipeline/stage_timer.h"

namespace haustra {
namespace {

class SingleFrameReconstructor : public Reconstructor {
 public:
  SingleFrameReconstructor(const Camera& camera, const LightCalibration& light,
                           FrameStageOptions options)
      : camera_(camera), light_(light), options_(std::move(options)), valid_mask_(camera.ValidMask()) {}

  absl::StatusOr<FrameResult> ProcessFrame(const FrameInput& frame) override {
    if (last_index_ && frame.index <= *last_index_)
      return absl::InvalidArgumentError(absl::StrCat("frame index ", frame.index, " out of order"));
    const StageTimer total;
    auto folds =
        ReconstructFrameFolds(frame.image, camera_, valid_mask_, light_, options_, &last_lumen_);
    if (!folds.ok()) return folds.status();
    last_index_ = frame.index;
    last_lumen_ = folds->lumen;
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
        r.reference_reason = ReferenceReason::kFirst;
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
    r.timings.push_back({"total", total.ms()});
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
  Lumen last_lumen_;  // the previous frame's, the lumen stage's prior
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
