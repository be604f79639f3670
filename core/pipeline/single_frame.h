// The `single-frame` pipeline: the brightness-only baseline of the paper's Table I. Each frame is
// reconstructed alone (frame_stages.h), with no motion; the session's model is the first
// reference frame's rings (the first frame where folds were found), with the identity pose.
#pragma once

#include <memory>

#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/pipeline/reconstructor.h"

namespace haustra {

absl::StatusOr<std::unique_ptr<Reconstructor>> MakeSingleFrameReconstructor(
    const Camera& camera, const LightCalibration& light, const PipelineOptions& options);

}  // namespace haustra
