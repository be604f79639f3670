#include "core/common/camera.h"

#include <cmath>

#include <opencv2/calib3d.hpp>

#include "absl/strings/str_cat.h"

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;

double Deg2Rad(double deg) { return deg * kPi / 180.0; }

}  // namespace

absl::StatusOr<CameraModel> ParseCameraModel(const std::string& name) {
  if (name == "kannala_brandt" || name == "equidistant" || name == "fisheye") {
    return CameraModel::kKannalaBrandt;
  }
  if (name == "pinhole") return CameraModel::kPinhole;
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown camera model \"", name, "\" (expected kannala_brandt, equidistant or pinhole)"));
}

std::string CameraModelName(CameraModel model) {
  return model == CameraModel::kKannalaBrandt ? "kannala_brandt" : "pinhole";
}

absl::StatusOr<Camera> Camera::Create(CameraModel model, int width_px, int height_px, double fx_px,
                                      double fy_px, double cx_px, double cy_px,
                                      std::vector<double> distortion, double fov_deg,
                                      cv::Mat mask) {
  if (width_px <= 0 || height_px <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("camera image size must be positive, got ", width_px, " x ", height_px));
  }
  if (!(fx_px > 0) || !(fy_px > 0) || !std::isfinite(fx_px) || !std::isfinite(fy_px)) {
    return absl::InvalidArgumentError(
        absl::StrCat("camera focal lengths must be positive, got fx=", fx_px, " fy=", fy_px));
  }
  if (!std::isfinite(cx_px) || !std::isfinite(cy_px)) {
    return absl::InvalidArgumentError("camera principal point is not finite");
  }
  if (distortion.empty()) distortion.assign(model == CameraModel::kKannalaBrandt ? 4 : 5, 0.0);
  if (model == CameraModel::kKannalaBrandt && distortion.size() != 4) {
    return absl::InvalidArgumentError(absl::StrCat(
        "kannala_brandt needs 4 distortion coefficients k1..k4, got ", distortion.size()));
  }
  if (model == CameraModel::kPinhole) {
    if (distortion.size() == 4) distortion.push_back(0.0);
    if (distortion.size() != 5) {
      return absl::InvalidArgumentError(absl::StrCat(
          "pinhole needs 4 or 5 distortion coefficients k1 k2 p1 p2 [k3], got ", distortion.size()));
    }
  }
  for (double d : distortion) {
    if (!std::isfinite(d)) return absl::InvalidArgumentError("distortion coefficient not finite");
  }
  if (!std::isfinite(fov_deg) || fov_deg < 0.0 || fov_deg > 360.0) {
    return absl::InvalidArgumentError(absl::StrCat("fov_deg must be in [0, 360], got ", fov_deg));
  }
  if (!mask.empty()) {
    if (mask.type() != CV_8UC1) {
      return absl::InvalidArgumentError("camera mask must be an 8-bit single-channel image");
    }
    if (mask.cols != width_px || mask.rows != height_px) {
      return absl::InvalidArgumentError(absl::StrCat("camera mask is ", mask.cols, " x ", mask.rows,
                                                     " but the image is ", width_px, " x ",
                                                     height_px));
    }
  }

  Camera cam;
  cam.model_ = model;
  cam.width_px_ = width_px;
  cam.height_px_ = height_px;
  cam.fx_px_ = fx_px;
  cam.fy_px_ = fy_px;
  cam.cx_px_ = cx_px;
  cam.cy_px_ = cy_px;
  cam.distortion_ = std::move(distortion);
  cam.mask_ = mask;

  // The model's own limit on theta: pinhole stops short of 90 degrees; Kannala-Brandt stops
  // where theta_d stops increasing (beyond it the projection folds back), at most 180 degrees.
  double model_max_theta = 0.0;
  if (model == CameraModel::kPinhole) {
    model_max_theta = Deg2Rad(89.0);
  } else {
    constexpr double kStep = 1e-3;
    double prev = 0.0;
    double theta = kStep;
    for (; theta <= kPi; theta += kStep) {
      const double td = cam.DistortTheta(theta);
      if (td <= prev) break;
      prev = td;
    }
    model_max_theta = theta - kStep;
  }
  if (fov_deg > 0.0) {
    cam.explicit_fov_ = true;
    cam.max_theta_rad_ = std::min(model_max_theta, Deg2Rad(fov_deg / 2.0));
  } else {
    cam.max_theta_rad_ = model_max_theta;
  }
  cam.fov_deg_ = 2.0 * cam.max_theta_rad_ * 180.0 / kPi;
  return cam;
}

absl::StatusOr<Camera> Camera::Equidistant(int width_px, int height_px, double fov_deg,
                                           double image_circle_radius_px) {
  if (!(fov_deg > 0.0) || !(image_circle_radius_px > 0.0)) {
    return absl::InvalidArgumentError("equidistant camera needs fov_deg > 0 and a radius > 0");
  }
  // Eq. 6: delta = r psi / (2 R0), so f = 2 R0 / psi (psi in radians).
  const double f_px = 2.0 * image_circle_radius_px / Deg2Rad(fov_deg);
  return Create(CameraModel::kKannalaBrandt, width_px, height_px, f_px, f_px,
                (width_px - 1) / 2.0, (height_px - 1) / 2.0, {0, 0, 0, 0}, fov_deg);
}

cv::Matx33d Camera::K() const {
  return cv::Matx33d(fx_px_, 0, cx_px_, 0, fy_px_, cy_px_, 0, 0, 1);
}

double Camera::DistortTheta(double theta) const {
  const double t2 = theta * theta;
  const auto& k = distortion_;
  return theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
}

std::optional<double> Camera::UndistortThetaD(double theta_d) const {
  // Newton on f(theta) = DistortTheta(theta) - theta_d, from theta = theta_d; f is monotonic on
  // [0, max_theta_rad_], so a bracketed fallback keeps it safe.
  double lo = 0.0, hi = max_theta_rad_;
  if (theta_d > DistortTheta(hi) + 1e-12) return std::nullopt;
  double theta = std::min(theta_d, hi);
  const auto& k = distortion_;
  for (int i = 0; i < 30; ++i) {
    const double t2 = theta * theta;
    const double f = DistortTheta(theta) - theta_d;
    if (std::abs(f) < 1e-13) return theta;
    if (f > 0) hi = theta; else lo = theta;
    const double df =
        1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])));
    double next = df > 0 ? theta - f / df : 0.5 * (lo + hi);
    if (next <= lo || next >= hi) next = 0.5 * (lo + hi);
    theta = next;
  }
  return theta;
}

double Camera::RayAngle(const Eigen::Vector3d& ray) {
  return std::atan2(ray.head<2>().norm(), ray.z());
}

std::optional<Eigen::Vector2d> Camera::Project(const Eigen::Vector3d& p) const {
  const double r_xy = p.head<2>().norm();
  const double theta = std::atan2(r_xy, p.z());
  if (!(theta <= max_theta_rad_)) return std::nullopt;
  if (model_ == CameraModel::kKannalaBrandt) {
    if (r_xy < 1e-300) return Eigen::Vector2d(cx_px_, cy_px_);
    const double scale = DistortTheta(theta) / r_xy;
    return Eigen::Vector2d(fx_px_ * p.x() * scale + cx_px_, fy_px_ * p.y() * scale + cy_px_);
  }
  const double x = p.x() / p.z(), y = p.y() / p.z();
  const auto& d = distortion_;  // k1 k2 p1 p2 k3
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
  const double xd = x * radial + 2.0 * d[2] * x * y + d[3] * (r2 + 2.0 * x * x);
  const double yd = y * radial + d[2] * (r2 + 2.0 * y * y) + 2.0 * d[3] * x * y;
  return Eigen::Vector2d(fx_px_ * xd + cx_px_, fy_px_ * yd + cy_px_);
}

std::optional<Eigen::Vector3d> Camera::Unproject(const Eigen::Vector2d& pixel) const {
  const double xd = (pixel.x() - cx_px_) / fx_px_;
  const double yd = (pixel.y() - cy_px_) / fy_px_;
  if (model_ == CameraModel::kKannalaBrandt) {
    const double theta_d = std::hypot(xd, yd);
    if (theta_d < 1e-300) return Eigen::Vector3d(0, 0, 1);
    const auto theta = UndistortThetaD(theta_d);
    if (!theta || *theta > max_theta_rad_) return std::nullopt;
    const double s = std::sin(*theta) / theta_d;
    return Eigen::Vector3d(xd * s, yd * s, std::cos(*theta));
  }
  // Pinhole: OpenCV's iterative undistortion, run to convergence.
  std::vector<cv::Point2d> src{{pixel.x(), pixel.y()}}, dst;
  cv::undistortPoints(src, dst, K(), distortion_, cv::noArray(), cv::noArray(),
                      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-14));
  Eigen::Vector3d ray(dst[0].x, dst[0].y, 1.0);
  ray.normalize();
  if (RayAngle(ray) > max_theta_rad_) return std::nullopt;
  return ray;
}

bool Camera::IsValidPixel(const Eigen::Vector2d& pixel) const {
  if (!(pixel.x() >= -0.5 && pixel.y() >= -0.5 && pixel.x() < width_px_ - 0.5 &&
        pixel.y() < height_px_ - 0.5)) {
    return false;
  }
  if (!mask_.empty()) {
    const int u = static_cast<int>(std::lround(pixel.x()));
    const int v = static_cast<int>(std::lround(pixel.y()));
    if (mask_.at<uint8_t>(std::clamp(v, 0, height_px_ - 1), std::clamp(u, 0, width_px_ - 1)) == 0)
      return false;
  }
  return Unproject(pixel).has_value();
}

bool Camera::Sees(const Eigen::Vector3d& point_in_cam) const {
  const auto px = Project(point_in_cam);
  return px && IsValidPixel(*px);
}

cv::Mat Camera::RayMap() const {
  cv::Mat rays(height_px_, width_px_, CV_32FC3);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int v = 0; v < height_px_; ++v) {
    auto* row = rays.ptr<cv::Vec3f>(v);
    for (int u = 0; u < width_px_; ++u) {
      const auto ray = Unproject(Eigen::Vector2d(u, v));
      row[u] = ray ? cv::Vec3f(ray->x(), ray->y(), ray->z()) : cv::Vec3f(nan, nan, nan);
    }
  }
  return rays;
}

cv::Mat Camera::ValidMask() const {
  cv::Mat valid(height_px_, width_px_, CV_8UC1, cv::Scalar(0));
  for (int v = 0; v < height_px_; ++v) {
    auto* row = valid.ptr<uint8_t>(v);
    const uint8_t* m = mask_.empty() ? nullptr : mask_.ptr<uint8_t>(v);
    for (int u = 0; u < width_px_; ++u) {
      if (m && m[u] == 0) continue;
      row[u] = Unproject(Eigen::Vector2d(u, v)) ? 255 : 0;
    }
  }
  return valid;
}

}  // namespace haustra
