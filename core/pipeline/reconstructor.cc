#include "core/pipeline/reconstructor.h"

#include "absl/strings/str_cat.h"
#include "core/pipeline/bam.h"
#include "core/pipeline/single_frame.h"

namespace haustra {

std::string_view FrameStatusName(FrameStatus status) {
  switch (status) {
    case FrameStatus::kOk: return "ok";
    case FrameStatus::kReference: return "reference";
    case FrameStatus::kNoLumen: return "no_lumen";
    case FrameStatus::kNoContours: return "no_contours";
    case FrameStatus::kTrackingLost: return "tracking_lost";
    case FrameStatus::kBadImage: return "bad_image";
  }
  return "unknown";
}

absl::Status PipelineOptions::Validate() const {
  if (depth_model != "near_light" && depth_model != "paper") {
    return absl::InvalidArgumentError(
        absl::StrCat("depth_model must be near_light or paper, got \"", depth_model, "\""));
  }
  if (!(min_common_label_fraction >= 0.0 && min_common_label_fraction <= 1.0)) {
    return absl::InvalidArgumentError("min_common_label_fraction must be in [0, 1]");
  }
  return absl::OkStatus();
}

std::vector<std::string> PipelineNames() { return {"bam", "single-frame"}; }

absl::StatusOr<std::unique_ptr<Reconstructor>> MakeReconstructor(std::string_view pipeline,
                                                                 const Camera& camera,
                                                                 const LightCalibration& light,
                                                                 const PipelineOptions& options) {
  if (auto s = options.Validate(); !s.ok()) return s;
  if (camera.width_px() <= 0 || camera.height_px() <= 0)
    return absl::InvalidArgumentError("camera has no image size");
  if (pipeline == "bam") {
    auto bam = BamOptionsFrom(options);
    if (!bam.ok()) return bam.status();
    return MakeBamReconstructor(camera, light, *bam);
  }
  if (pipeline == "single-frame") return MakeSingleFrameReconstructor(camera, light, options);
  return absl::InvalidArgumentError(
      absl::StrCat("unknown pipeline \"", std::string(pipeline), "\" (bam or single-frame)"));
}

}  // namespace haustra
