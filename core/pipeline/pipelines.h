// The pipelines that implement Reconstructor, built by name: "bam" (Xu et al.'s brightness and
// motion, bam.h) and "single-frame" (the brightness-only baseline, single_frame.h).
#pragma once

#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/light.h"
#include "core/pipeline/reconstructor.h"

namespace haustra {

// Names of the pipelines MakeReconstructor knows ("bam", "single-frame").
std::vector<std::string> PipelineNames();

// Builds a pipeline by name for one session.
absl::StatusOr<std::unique_ptr<Reconstructor>> MakeReconstructor(std::string_view pipeline,
                                                                 const Camera& camera,
                                                                 const LightCalibration& light,
                                                                 const PipelineOptions& options);

}  // namespace haustra
