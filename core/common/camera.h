// The one camera type of the project: Kannala-Brandt fisheye (cv::fisheye's model; D = 0 is the
// equidistant projection of Xu et al., Eq. 5-6) or pinhole (OpenCV's k1 k2 p1 p2 [k3]), with the
// field-of-view limit and the optional validity mask of ../shared/docs/sequence-format.md.
//
// Axes are OpenCV's: x right, y down, z forward. Pixel (0,0) is the centre of the top-left pixel.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace haustra {

enum class CameraModel {
  kKannalaBrandt,  // cv::fisheye: theta_d = theta (1 + k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8), r = f theta_d
  kPinhole,        // cv::projectPoints with D = k1 k2 p1 p2 [k3]
};

// "kannala_brandt", "equidistant" (kannala_brandt with D = 0) or "pinhole".
absl::StatusOr<CameraModel> ParseCameraModel(const std::string& name);
std::string CameraModelName(CameraModel model);

class Camera {
 public:
  Camera() = default;

  // Validates and builds a camera. distortion: 4 values for Kannala-Brandt, 4 or 5 for pinhole
  // (an empty vector means no distortion). fov_deg <= 0 means "no limit beyond the model's own"
  // (180 degrees for pinhole, the largest monotonic theta for Kannala-Brandt).
  static absl::StatusOr<Camera> Create(CameraModel model, int width_px, int height_px, double fx_px,
                                       double fy_px, double cx_px, double cy_px,
                                       std::vector<double> distortion, double fov_deg = 0.0,
                                       cv::Mat mask = cv::Mat());

  // Xu et al.'s equidistant camera (Eq. 5-6): f = 2 R0 / psi, R0 = image-circle radius in px,
  // psi = field of view, principal point at the image centre.
  static absl::StatusOr<Camera> Equidistant(int width_px, int height_px, double fov_deg,
                                            double image_circle_radius_px);

  CameraModel model() const { return model_; }
  int width_px() const { return width_px_; }
  int height_px() const { return height_px_; }
  double fx_px() const { return fx_px_; }
  double fy_px() const { return fy_px_; }
  double cx_px() const { return cx_px_; }
  double cy_px() const { return cy_px_; }
  const std::vector<double>& distortion() const { return distortion_; }
  // Full usable field of view in degrees (2 x the largest valid ray angle).
  double fov_deg() const { return fov_deg_; }
  // True when fov_deg came from the camera file rather than the model's own limit.
  bool has_explicit_fov() const { return explicit_fov_; }
  // CV_8UC1, nonzero = valid; empty means every pixel inside the field of view is valid.
  const cv::Mat& mask() const { return mask_; }
  cv::Matx33d K() const;

  // Projects a point in camera coordinates (mm or any unit) to a pixel. Returns nullopt for
  // points at or behind the lens plane beyond the model's reach, or outside the field of view.
  // The pixel may still lie outside the image: see IsInside.
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& point_in_cam) const;

  // The unit ray (camera coordinates) through a pixel. nullopt when the pixel is beyond the
  // field of view (no ray of the model lands there).
  std::optional<Eigen::Vector3d> Unproject(const Eigen::Vector2d& pixel) const;

  // Angle between a ray and the optical axis, radians.
  static double RayAngle(const Eigen::Vector3d& ray);

  // Inside the image bounds, the field of view and the mask.
  bool IsValidPixel(const Eigen::Vector2d& pixel) const;

  // True when the point projects to a valid pixel.
  bool Sees(const Eigen::Vector3d& point_in_cam) const;

  // Per-pixel unit rays (CV_32FC3, NaN where Unproject fails): a lookup table for dense work.
  cv::Mat RayMap() const;

  // Per-pixel validity (CV_8UC1, 255 = valid): bounds, field of view and mask combined.
  cv::Mat ValidMask() const;

 private:
  // Kannala-Brandt distortion: theta -> theta_d.
  double DistortTheta(double theta) const;
  // Inverse of DistortTheta by Newton's method; nullopt if it does not converge.
  std::optional<double> UndistortThetaD(double theta_d) const;

  CameraModel model_ = CameraModel::kPinhole;
  int width_px_ = 0;
  int height_px_ = 0;
  double fx_px_ = 1.0, fy_px_ = 1.0, cx_px_ = 0.0, cy_px_ = 0.0;
  std::vector<double> distortion_;
  double fov_deg_ = 180.0;
  bool explicit_fov_ = false;
  double max_theta_rad_ = 0.0;
  cv::Mat mask_;
};

}  // namespace haustra
