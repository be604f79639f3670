#include "core/pipeline/types.h"

#include <algorithm>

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

std::string_view MotionSourceName(MotionSource source) {
  switch (source) {
    case MotionSource::kNone: return "none";
    case MotionSource::kEpipolar: return "epipolar";
    case MotionSource::kRegistration3d: return "registration_3d";
    case MotionSource::kEpipolarRegistrationLength: return "epipolar_registration_length";
  }
  return "unknown";
}

std::string_view MotionFailureName(MotionFailure failure) {
  switch (failure) {
    case MotionFailure::kNone: return "none";
    case MotionFailure::kNoCommonFold: return "no_common_fold";
    case MotionFailure::kTooFewCorrespondences: return "too_few_correspondences";
    case MotionFailure::kTooFewRegistrationInliers: return "too_few_registration_inliers";
    case MotionFailure::kParallaxTooSmall: return "parallax_too_small";
    case MotionFailure::kTooFewEpipolarInliers: return "too_few_epipolar_inliers";
    case MotionFailure::kTooFewScalePoints: return "too_few_scale_points";
    case MotionFailure::kInlierFractionTooLow: return "inlier_fraction_too_low";
    case MotionFailure::kRegistrationDisagrees: return "registration_disagrees";
  }
  return "unknown";
}

std::string_view ReferenceReasonName(ReferenceReason reason) {
  switch (reason) {
    case ReferenceReason::kNone: return "none";
    case ReferenceReason::kFirst: return "first";
    case ReferenceReason::kFewCommonFolds: return "few_common_folds";
    case ReferenceReason::kEpipolarLost: return "epipolar_lost";
    case ReferenceReason::kRelocalised: return "relocalised";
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

int64_t TrajectoryStride(int64_t count, int64_t max_points) {
  if (max_points < 2 || count <= max_points) return 1;
  return (count - 2) / (max_points - 1) + 1;
}

std::vector<int64_t> StridedIndices(int64_t count, int64_t stride) {
  std::vector<int64_t> out;
  if (count <= 0) return out;
  stride = std::max<int64_t>(stride, 1);
  out.reserve(static_cast<size_t>((count - 1) / stride + 2));
  for (int64_t i = 0; i < count; i += stride) out.push_back(i);
  if (out.back() != count - 1) out.push_back(count - 1);
  return out;
}

}  // namespace haustra
