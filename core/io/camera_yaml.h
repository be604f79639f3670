// camera.yaml (../shared/docs/sequence-format.md): the camera model and its mask.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"

namespace haustra::io {

// camera.yaml: model, image_width, image_height, K, D, optional fov_deg and mask. The mask path
// is resolved relative to the yaml's folder; nonzero = valid (a .jpg mask: > 127). Any
// cv::Exception becomes InvalidArgument naming the file.
absl::StatusOr<Camera> ReadCameraYaml(const std::string& path);
// Writes camera.yaml; when the camera has a mask it is also written as an 8-bit PNG next to the
// yaml under mask_file ("mask.png" when mask_file is empty). fov_deg is written only when the
// camera's field of view came from a file (Camera::has_explicit_fov).
absl::Status WriteCameraYaml(const std::string& path, const Camera& camera,
                             const std::string& mask_file = "");

}  // namespace haustra::io
