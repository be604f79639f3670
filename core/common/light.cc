#include "core/common/light.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace haustra {
namespace {

absl::Status CheckPositive(const char* name, double value) {
  if (std::isfinite(value) && value > 0.0) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(name, " must be finite and > 0, got ", value));
}

}  // namespace

absl::Status LightCalibration::Validate() const {
  if (absl::Status s = CheckPositive("c", c); !s.ok()) return s;
  if (absl::Status s = CheckPositive("gamma", gamma); !s.ok()) return s;
  if (absl::Status s = CheckPositive("albedo", albedo); !s.ok()) return s;
  if (!light_offset_mm.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "light_offset_mm must be finite, got (", light_offset_mm.x(), ", ",
        light_offset_mm.y(), ", ", light_offset_mm.z(), ")"));
  }
  return absl::OkStatus();
}

}  // namespace haustra
