// Photometric calibration of a capsule's light and sensor (light.yaml of the sequence format).
#pragma once

#include <Eigen/Core>

#include "absl/status/status.h"

namespace haustra {

struct LightCalibration {
  // False when the device is not calibrated: reconstruction is then up to one unknown scale.
  bool known = false;
  // Brightness-to-depth constant: the C of Xu et al.'s Eq. 7 for the `paper` depth model, and
  // for the near-light model the radiance constant in  I = C * albedo * cos(incidence) / d^2
  // with I the linearised gray value in [0, 1] and d in mm (so C has units of mm^2).
  double c = 1.0;
  // Sensor response: stored gray g in [0,1] relates to linear irradiance E by g = E^(1/gamma).
  double gamma = 1.0;
  // Position of the point light in camera coordinates, mm (0 = at the lens).
  Eigen::Vector3d light_offset_mm = Eigen::Vector3d::Zero();
  // Surface albedo of the tissue the constant was fitted on (1 when folded into c).
  double albedo = 1.0;

  // OK when c, gamma and albedo are finite and > 0 and the light offset is finite; otherwise
  // INVALID_ARGUMENT whose message starts with the
  // field's name ("c must be ..."). (A NaN or negative constant would make every depth NaN.)
  absl::Status Validate() const;
};

}  // namespace haustra
