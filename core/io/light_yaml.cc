#include "core/io/light_yaml.h"

#include <vector>

#include <opencv2/core.hpp>

#include "absl/strings/str_cat.h"
#include "core/io/files.h"

namespace haustra::io {
namespace {

using internal::HasValue;
using internal::WithFile;

// An optional key holding one number > 0; *value is left as it is when the key is absent.
absl::Status ReadOptionalPositive(const cv::FileStorage& fs, const std::string& path,
                                  const char* key, double* value) {
  if (!HasValue(fs[key])) return absl::OkStatus();
  absl::StatusOr<double> v = internal::ReadNumber(fs[key], key);
  if (!v.ok()) return WithFile(path, v.status());
  if (!(*v > 0.0)) return absl::InvalidArgumentError(absl::StrCat(path, ": ", key, " must be > 0"));
  *value = *v;
  return absl::OkStatus();
}

absl::StatusOr<LightCalibration> ReadLightNodes(const cv::FileStorage& fs,
                                                const std::string& path) {
  LightCalibration light;
  light.known = true;
  absl::StatusOr<double> c = internal::ReadNumber(fs["C"], "C");
  if (!c.ok()) return WithFile(path, c.status());
  if (!(*c > 0.0)) return absl::InvalidArgumentError(absl::StrCat(path, ": C must be > 0"));
  light.c = *c;
  if (absl::Status s = ReadOptionalPositive(fs, path, "gamma", &light.gamma); !s.ok()) return s;
  if (HasValue(fs["light_offset_mm"])) {
    absl::StatusOr<std::vector<double>> o =
        internal::ReadNumbers(fs["light_offset_mm"], "light_offset_mm");
    if (!o.ok()) return WithFile(path, o.status());
    if (o->size() != 3) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": light_offset_mm must hold 3 numbers, got ", o->size()));
    }
    light.light_offset_mm = Eigen::Vector3d((*o)[0], (*o)[1], (*o)[2]);
  }
  if (absl::Status s = ReadOptionalPositive(fs, path, "albedo", &light.albedo); !s.ok()) return s;
  if (absl::Status s = light.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", s.message()));
  }
  return light;
}

}  // namespace

absl::StatusOr<LightCalibration> ReadLightYaml(const std::string& path) {
  return internal::ReadYaml<LightCalibration>(
      path, "light YAML", [&](const cv::FileStorage& yaml) { return ReadLightNodes(yaml, path); });
}

absl::Status WriteLightYaml(const std::string& path, const LightCalibration& light) {
  if (!(light.c > 0.0) || !(light.gamma > 0.0) || !(light.albedo > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("light calibration for ", path, " needs C, gamma and albedo > 0"));
  }
  return internal::WriteYaml(path, [&](cv::FileStorage& fs) {
    fs << "C" << light.c;
    fs << "gamma" << light.gamma;
    fs << "light_offset_mm"
       << "[" << light.light_offset_mm.x() << light.light_offset_mm.y() << light.light_offset_mm.z()
       << "]";
    fs << "albedo" << light.albedo;
  });
}

}  // namespace haustra::io
