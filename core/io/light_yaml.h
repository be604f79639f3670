// light.yaml (../shared/docs/sequence-format.md): the light calibration of a sequence.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/light.h"

namespace haustra::io {

// light.yaml (OpenCV FileStorage YAML), our keys:
//   C                required, > 0: the brightness-to-depth constant (LightCalibration::c)
//   gamma            optional, default 1, > 0: stored gray = linear^(1/gamma)
//   light_offset_mm  optional, default [0, 0, 0]: light position in camera coordinates
//   albedo           optional, default 1, > 0
// The result has known = true.
absl::StatusOr<LightCalibration> ReadLightYaml(const std::string& path);
absl::Status WriteLightYaml(const std::string& path, const LightCalibration& light);

}  // namespace haustra::io
