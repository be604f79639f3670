#include "core/pipeline/reconstructor.h"

#include "absl/strings/str_cat.h"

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

}  // namespace haustra
