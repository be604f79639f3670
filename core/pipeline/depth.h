// Stages 3 and 4 of Xu et al. (Sec. 2.3): fold-contour pixels -> unit rays (BackProject, Eq. 4-6)
// and the distance along each ray from the brightness of the image (EstimateDepth, Eq. 7 or a
// physically based near-light model). A 3D point is ray * distance (Eq. 4: d_u is the distance
// along the ray, not z).
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/camera.h"
#include "core/common/geometry.h"
#include "core/common/light.h"

namespace haustra {

// Unit rays of a contour's pixels. valid[i] is false where the pixel has no ray (beyond the field
// of view); rays[i] is then (0, 0, 0).
struct ContourRays {
  std::vector<Eigen::Vector3d> rays;
  std::vector<bool> valid;
  int num_valid() const;
};

// Eq. 4-6: with the calibrated camera the ray of a pixel is Camera::Unproject (for the
// equidistant model, Kannala-Brandt with D = 0, that is exactly delta_u = r_u / f of Eq. 5).
ContourRays BackProject(const Camera& camera, const std::vector<Eigen::Vector2d>& points_px);

enum class DepthModel {
  // Eq. 7 exactly as written: d = C (1 - w + w cos(arcsin(delta) (1 - h))) / i, with delta the
  // ray angle in radians (clamped to 1 for the arcsin), i the gray value in [0, 1].
  kPaper,
  // Inverse-square law with Lambert's cosine, light at the lens (or offset):
  //   I_lin = C * albedo * cos(incidence) / |light - X|^2,  I_lin = (g / 255)^gamma.
  // Measured at the brightest non-specular pixel of the fold's camera-facing flank next to the
  // contour, where the fold surface faces the light (cos(incidence) ~ assumed_cos_incidence).
  kNearLight,
};
absl::StatusOr<DepthModel> ParseDepthModel(std::string_view name);  // "paper", "near_light"
std::string_view DepthModelName(DepthModel model);

struct DepthOptions {
  DepthModel model = DepthModel::kNearLight;
  // Gray values (0..255) at or above this are specular highlights, never used as brightness.
  double specular_gray = 245.0;
  // Pixels around a specular highlight that are ignored too (its halo), px at 320 x 320; scaled
  // with the image size (min(width, height) / 320).
  double specular_margin_px = 1.0;
  // Length of the search along the contour normal (each side), px at 320 x 320, scaled with the
  // image size. The paper's "fixed region" for w_u and its 10 neighbours for h_u.
  double normal_search_px = 10.0;
  // near_light: cos(incidence) at the brightest spot of the fold flank (it faces the light).
  double assumed_cos_incidence = 1.0;
  // near_light: the sensor's gamma when the light is not calibrated (a typical camera encodes
  // gray = I^(1/2.2)). With a calibrated light, LightCalibration::gamma is used.
  double uncalibrated_gamma = 2.2;
  // Robustness along the contour (a fold's distance varies slowly along its ridge): each point's
  // distance is replaced by the median over a window of neighbouring contour points, then
  // averaged over the same window. Half window = max(min_half_window, this fraction of the
  // contour's points); cyclic for a closed contour. 0 and 0 = no smoothing.
  double smoothing_window_fraction = 0.06;
  int min_half_window = 4;
  // Gray-value smoothing before sampling (Gaussian sigma, px at 320 x 320; 0 = none).
  double smoothing_sigma_px = 1.0;
  absl::Status Validate() const;
};

// Per-point ray distances (mm with a calibrated light, else relative units with C = 1).
struct ContourDepth {
  std::vector<double> distance;  // along the ray; 0 where !valid
  std::vector<bool> valid;
  int num_valid() const;
};

// Diagnostics of the paper's Eq. 7 terms for one point (exposed for tests).
struct PaperTerms {
  double w = 0.0;  // normalised distance to the brightest non-specular spot along the normal
  double h = 0.0;  // normalised gray difference inside vs outside the contour
  double i = 0.0;  // gray value in [0, 1]
};

// The distance of each contour point along its ray. gray: CV_8UC1 image; valid_mask: CV_8UC1
// (nonzero = valid) or empty; points_px ordered along the contour, rays from BackProject;
// lumen_centre_px tells inside (towards the lumen) from outside; closed: the contour is a ring
// (its smoothing wraps around). paper_terms, when given, receives
// the Eq. 7 terms (model kPaper only).
absl::StatusOr<ContourDepth> EstimateDepth(const cv::Mat& gray, const cv::Mat& valid_mask,
                                           const std::vector<Eigen::Vector2d>& points_px,
                                           const ContourRays& rays,
                                           const Eigen::Vector2d& lumen_centre_px, bool closed,
                                           const LightCalibration& light,
                                           const DepthOptions& options,
                                           std::vector<PaperTerms>* paper_terms = nullptr);

// Robust smoothing of per-point values along a contour: a running median, then a running mean,
// over the same window (half window = max(min_half_window, window_fraction * points); cyclic
// when closed). Invalid points are filled where the window holds valid ones.
void SmoothAlongContour(bool closed, double window_fraction, int min_half_window,
                        std::vector<double>* values, std::vector<bool>* valid);

// The near-light inversion for one pixel: the distance d along the unit ray such that
// I_lin = C * albedo * cos_incidence / |light_offset - d ray|^2. Returns 0 for I_lin <= 0.
double NearLightDistance(double intensity_linear, const Eigen::Vector3d& ray, double c,
                         double albedo, double cos_incidence,
                         const Eigen::Vector3d& light_offset_mm);

// The paper's Eq. 7 for one point.
double PaperDistance(const PaperTerms& terms, double ray_angle_rad, double c);

}  // namespace haustra
