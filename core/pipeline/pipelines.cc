#include "core/pipeline/pipelines.h"

#include "absl/strings/str_cat.h"
#include "core/pipeline/bam.h"
#include "core/pipeline/single_frame.h"

namespace haustra {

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
