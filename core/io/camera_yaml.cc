#include "core/io/camera_yaml.h"

#include <algorithm>
#include <filesystem>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "core/io/files.h"

namespace haustra::io {
namespace {

namespace fs = std::filesystem;
using internal::HasValue;
using internal::WithFile;

absl::StatusOr<cv::Mat> ReadMask(const std::string& path) {
  if (!internal::IsFile(path)) {
    return absl::NotFoundError(absl::StrCat("mask file ", path, " not found"));
  }
  cv::Mat raw;
  try {
    raw = cv::imread(path, cv::IMREAD_UNCHANGED | cv::IMREAD_IGNORE_ORIENTATION);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("mask ", path, " unreadable: ", e.what()));
  }
  if (raw.empty()) return absl::InvalidArgumentError(absl::StrCat("mask ", path, " unreadable"));
  if (raw.depth() != CV_8U) {
    return absl::InvalidArgumentError(absl::StrCat("mask ", path, " must be 8-bit"));
  }
  cv::Mat gray;
  if (raw.channels() == 1) {
    gray = raw;
  } else if (raw.channels() == 3) {
    cv::cvtColor(raw, gray, cv::COLOR_BGR2GRAY);
  } else if (raw.channels() == 4) {
    cv::cvtColor(raw, gray, cv::COLOR_BGRA2GRAY);
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("mask ", path, " has ", raw.channels(), " channels"));
  }
  // Nonzero = valid; a lossy (JPEG) mask is thresholded at mid-gray instead.
  const std::string ext = internal::LowerExtension(path);
  const double threshold = (ext == ".jpg" || ext == ".jpeg") ? 127.0 : 0.0;
  cv::Mat mask;
  cv::threshold(gray, mask, threshold, 255.0, cv::THRESH_BINARY);
  return mask;
}

// K as [fx 0 cx; 0 fy cy; 0 0 1], 9 values row by row.
absl::StatusOr<std::vector<double>> ReadK(const cv::FileStorage& fs, const std::string& path) {
  absl::StatusOr<std::vector<double>> k = internal::ReadNumbers(fs["K"], "K");
  if (!k.ok()) return WithFile(path, k.status());
  if (k->size() != 9) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": K must be a 3x3 matrix, got ", k->size(), " values"));
  }
  const std::vector<double>& kk = *k;
  if (kk[1] != 0.0 || kk[3] != 0.0 || kk[6] != 0.0 || kk[7] != 0.0 || kk[8] != 1.0) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": K must be [fx 0 cx; 0 fy cy; 0 0 1] (no skew), got other entries"));
  }
  return k;
}

// D: 4 values for Kannala-Brandt, 4 or 5 for pinhole; "equidistant" needs none or zeros.
absl::StatusOr<std::vector<double>> ReadDistortion(const cv::FileStorage& fs,
                                                   const std::string& path, CameraModel model,
                                                   const std::string& model_name) {
  const bool equidistant = model_name == "equidistant";
  const cv::FileNode d_node = fs["D"];
  if (!HasValue(d_node)) {
    if (!equidistant) return absl::InvalidArgumentError(absl::StrCat(path, ": missing key \"D\""));
    return std::vector<double>(4, 0.0);
  }
  absl::StatusOr<std::vector<double>> d = internal::ReadNumbers(d_node, "D");
  if (!d.ok()) return WithFile(path, d.status());
  if (model == CameraModel::kKannalaBrandt && d->size() != 4) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": ", model_name, " needs D with 4 values k1..k4, got ", d->size()));
  }
  if (model == CameraModel::kPinhole && d->size() != 4 && d->size() != 5) {
    return absl::InvalidArgumentError(absl::StrCat(
        path, ": pinhole needs D with 4 or 5 values k1 k2 p1 p2 [k3], got ", d->size()));
  }
  if (equidistant && std::any_of(d->begin(), d->end(), [](double x) { return x != 0.0; })) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": model \"equidistant\" requires D = 0"));
  }
  return d;
}

// fov_deg in (0, 360]; 0 = not given.
absl::StatusOr<double> ReadFov(const cv::FileStorage& fs, const std::string& path) {
  const cv::FileNode fov_node = fs["fov_deg"];
  if (!HasValue(fov_node)) return 0.0;
  absl::StatusOr<double> fov = internal::ReadNumber(fov_node, "fov_deg");
  if (!fov.ok()) return WithFile(path, fov.status());
  if (!(*fov > 0.0 && *fov <= 360.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": fov_deg must be in (0, 360], got ", *fov));
  }
  return fov;
}

// The mask named by the "mask" key (empty when absent), of the image's size.
absl::StatusOr<cv::Mat> ReadMaskKey(const cv::FileStorage& yaml, const std::string& path,
                                    int width_px, int height_px) {
  const cv::FileNode mask_node = yaml["mask"];
  if (!HasValue(mask_node)) return cv::Mat();
  absl::StatusOr<std::string> mask_file = internal::ReadString(mask_node, "mask");
  if (!mask_file.ok()) return WithFile(path, mask_file.status());
  if (mask_file->empty()) return cv::Mat();
  const fs::path rel(*mask_file);
  const std::string mask_path =
      rel.is_absolute() ? rel.string() : (fs::path(path).parent_path() / rel).string();
  absl::StatusOr<cv::Mat> mask = ReadMask(mask_path);
  if (!mask.ok()) return WithFile(path, mask.status());
  if (mask->cols != width_px || mask->rows != height_px) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": mask ", mask_path, " is ", mask->cols,
                                                   " x ", mask->rows, " but the image is ",
                                                   width_px, " x ", height_px));
  }
  return mask;
}

absl::StatusOr<Camera> ReadCameraNodes(const cv::FileStorage& fs, const std::string& path) {
  absl::StatusOr<std::string> model_name = internal::ReadString(fs["model"], "model");
  if (!model_name.ok()) return WithFile(path, model_name.status());
  absl::StatusOr<CameraModel> model = ParseCameraModel(*model_name);
  if (!model.ok()) return WithFile(path, model.status());
  absl::StatusOr<int> width = internal::ReadInt(fs["image_width"], "image_width");
  if (!width.ok()) return WithFile(path, width.status());
  absl::StatusOr<int> height = internal::ReadInt(fs["image_height"], "image_height");
  if (!height.ok()) return WithFile(path, height.status());
  absl::StatusOr<std::vector<double>> k = ReadK(fs, path);
  if (!k.ok()) return k.status();
  absl::StatusOr<std::vector<double>> d = ReadDistortion(fs, path, *model, *model_name);
  if (!d.ok()) return d.status();
  absl::StatusOr<double> fov_deg = ReadFov(fs, path);
  if (!fov_deg.ok()) return fov_deg.status();
  absl::StatusOr<cv::Mat> mask = ReadMaskKey(fs, path, *width, *height);
  if (!mask.ok()) return mask.status();
  const std::vector<double>& kk = *k;
  absl::StatusOr<Camera> camera =
      Camera::Create(*model, *width, *height, kk[0], kk[4], kk[2], kk[5], *d, *fov_deg, *mask);
  if (!camera.ok()) return WithFile(path, camera.status());
  return camera;
}

}  // namespace

absl::StatusOr<Camera> ReadCameraYaml(const std::string& path) {
  return internal::ReadYaml<Camera>(path, "camera YAML", [&](const cv::FileStorage& yaml) {
    return ReadCameraNodes(yaml, path);
  });
}

absl::Status WriteCameraYaml(const std::string& path, const Camera& camera,
                             const std::string& mask_file) {
  std::string mask_rel = mask_file;
  if (!camera.mask().empty() && mask_rel.empty()) mask_rel = "mask.png";
  if (!camera.mask().empty()) {
    const std::string mask_path = (fs::path(path).parent_path() / mask_rel).string();
    absl::Status st = internal::WriteImage(mask_path, camera.mask());
    if (!st.ok()) return st;
  }
  const cv::Matx33d k = camera.K();
  std::vector<double> d = camera.distortion();
  // Pinhole cameras are stored with 4 coefficients when k3 = 0 (the common form).
  if (camera.model() == CameraModel::kPinhole && d.size() == 5 && d[4] == 0.0) d.resize(4);
  const cv::Mat d_mat = cv::Mat(d, true).reshape(1, static_cast<int>(d.size()));
  return internal::WriteYaml(path, [&](cv::FileStorage& fs) {
    fs << "model" << CameraModelName(camera.model());
    fs << "image_width" << camera.width_px();
    fs << "image_height" << camera.height_px();
    fs << "K" << cv::Mat(k);
    fs << "D" << d_mat;
    if (camera.has_explicit_fov()) fs << "fov_deg" << camera.fov_deg();
    if (!camera.mask().empty()) fs << "mask" << mask_rel;
  });
}

}  // namespace haustra::io
