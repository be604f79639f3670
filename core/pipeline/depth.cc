#include "core/pipeline/depth.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"

namespace haustra {
namespace {

// Bilinear sample of a CV_32FC1 image; false outside.
bool SampleBilinear(const cv::Mat& img, double x, double y, double* value) {
  if (!(x >= 0.0 && y >= 0.0 && x <= img.cols - 1.0 && y <= img.rows - 1.0)) return false;
  const int x0 = std::min(static_cast<int>(x), img.cols - 2 < 0 ? 0 : img.cols - 2);
  const int y0 = std::min(static_cast<int>(y), img.rows - 2 < 0 ? 0 : img.rows - 2);
  const int x1 = std::min(x0 + 1, img.cols - 1), y1 = std::min(y0 + 1, img.rows - 1);
  const double ax = x - x0, ay = y - y0;
  const float* r0 = img.ptr<float>(y0);
  const float* r1 = img.ptr<float>(y1);
  *value = (1 - ay) * ((1 - ax) * r0[x0] + ax * r0[x1]) + ay * ((1 - ax) * r1[x0] + ax * r1[x1]);
  return true;
}

// A pixel position usable for brightness: inside the image and the mask, not specular.
bool Usable(const cv::Mat& gray, const cv::Mat& valid_mask, double x, double y,
            double specular_gray, int margin_px) {
  const int u = static_cast<int>(std::lround(x)), v = static_cast<int>(std::lround(y));
  if (u < 0 || v < 0 || u >= gray.cols || v >= gray.rows) return false;
  if (!valid_mask.empty() && valid_mask.at<uint8_t>(v, u) == 0) return false;
  for (int dv = -margin_px; dv <= margin_px; dv += std::max(1, margin_px)) {
    for (int du = -margin_px; du <= margin_px; du += std::max(1, margin_px)) {
      const int uu = std::clamp(u + du, 0, gray.cols - 1), vv = std::clamp(v + dv, 0, gray.rows - 1);
      if (gray.at<uint8_t>(vv, uu) >= specular_gray) return false;
    }
  }
  return true;
}

}  // namespace

int ContourRays::num_valid() const {
  return static_cast<int>(std::count(valid.begin(), valid.end(), true));
}

int ContourDepth::num_valid() const {
  return static_cast<int>(std::count(valid.begin(), valid.end(), true));
}

ContourRays BackProject(const Camera& camera, const std::vector<Eigen::Vector2d>& points_px) {
  ContourRays out;
  out.rays.reserve(points_px.size());
  out.valid.reserve(points_px.size());
  for (const auto& p : points_px) {
    const auto ray = camera.Unproject(p);
    out.rays.push_back(ray ? *ray : Eigen::Vector3d::Zero());
    out.valid.push_back(ray.has_value());
  }
  return out;
}

absl::StatusOr<DepthModel> ParseDepthModel(std::string_view name) {
  if (name == "paper") return DepthModel::kPaper;
  if (name == "near_light") return DepthModel::kNearLight;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown depth model \"", std::string(name), "\" (paper or near_light)"));
}

std::string_view DepthModelName(DepthModel model) {
  return model == DepthModel::kPaper ? "paper" : "near_light";
}

absl::Status DepthOptions::Validate() const {
  if (!(specular_gray > 0.0 && specular_gray <= 256.0))
    return absl::InvalidArgumentError("specular_gray must be in (0, 256]");
  if (!(specular_margin_px >= 0.0)) return absl::InvalidArgumentError("specular_margin_px < 0");
  if (!(normal_search_px >= 1.0)) return absl::InvalidArgumentError("normal_search_px must be >= 1");
  if (!(assumed_cos_incidence > 0.0 && assumed_cos_incidence <= 1.0))
    return absl::InvalidArgumentError("assumed_cos_incidence must be in (0, 1]");
  if (!(uncalibrated_gamma > 0.0)) return absl::InvalidArgumentError("uncalibrated_gamma must be > 0");
  if (!(smoothing_window_fraction >= 0.0 && smoothing_window_fraction < 0.5))
    return absl::InvalidArgumentError("smoothing_window_fraction must be in [0, 0.5)");
  if (min_half_window < 0) return absl::InvalidArgumentError("min_half_window must be >= 0");
  if (!(smoothing_sigma_px >= 0.0)) return absl::InvalidArgumentError("smoothing_sigma_px < 0");
  return absl::OkStatus();
}

double NearLightDistance(double intensity_linear, const Eigen::Vector3d& ray, double c,
                         double albedo, double cos_incidence,
                         const Eigen::Vector3d& light_offset_mm) {
  if (!(intensity_linear > 0.0)) return 0.0;
  // |L - d v|^2 = K  ->  d^2 - 2 d (v.L) + |L|^2 - K = 0, the root in front of the light.
  const double k = c * albedo * cos_incidence / intensity_linear;
  const double vl = ray.dot(light_offset_mm);
  const double disc = vl * vl - light_offset_mm.squaredNorm() + k;
  if (disc <= 0.0) return std::max(vl, 0.0);
  return vl + std::sqrt(disc);
}

double PaperDistance(const PaperTerms& t, double ray_angle_rad, double c) {
  if (!(t.i > 0.0)) return 0.0;
  // Eq. 7 as written: arcsin of the ray angle (radians), clamped to its domain.
  const double a = std::asin(std::clamp(ray_angle_rad, -1.0, 1.0));
  return c * (1.0 - t.w + t.w * std::cos(a * (1.0 - t.h))) / t.i;
}

void SmoothAlongContour(bool closed, double window_fraction, int min_half_window,
                        std::vector<double>* values, std::vector<bool>* valid) {
  const int n = static_cast<int>(values->size());
  if (n == 0) return;
  const std::vector<double> raw = *values;
  const std::vector<bool> raw_valid = *valid;
  const int hw = std::min((n - 1) / 2, std::max(min_half_window,
                          static_cast<int>(std::lround(window_fraction * n))));
  auto index = [&](int j) -> int {
    if (closed) return ((j % n) + n) % n;
    return j < 0 || j >= n ? -1 : j;
  };
  // The running median keeps the window's valid values sorted: each step drops the value that
  // leaves and inserts the one that enters (O(window) per point, where re-selecting the median
  // of every window cost O(window) with a copy and dominated the depth stage). Its median is
  // the element at size / 2, as std::nth_element picks. 2 hw + 1 <= n, so a closed contour's
  // window never holds a point twice.
  std::vector<double> median(n, 0.0);
  std::vector<bool> median_valid(n, false);
  std::vector<double> window;
  window.reserve(2 * hw + 1);
  auto insert = [&](int j) {
    if (j >= 0 && raw_valid[j]) window.insert(std::upper_bound(window.begin(), window.end(), raw[j]), raw[j]);
  };
  auto erase = [&](int j) {
    if (j >= 0 && raw_valid[j]) window.erase(std::lower_bound(window.begin(), window.end(), raw[j]));
  };
  for (int k = -hw; k <= hw; ++k) insert(index(k));
  for (int i = 0; i < n; ++i) {
    if (i > 0) {
      erase(index(i - 1 - hw));
      insert(index(i + hw));
    }
    if (window.empty()) continue;
    median[i] = hw > 0 ? window[window.size() / 2] : raw[i];
    median_valid[i] = true;
  }
  for (int i = 0; i < n; ++i) {
    double sum = 0.0;
    int count = 0;
    for (int k = -hw; k <= hw; ++k) {
      const int j = index(i + k);
      if (j >= 0 && median_valid[j]) { sum += median[j]; ++count; }
    }
    (*valid)[i] = count > 0;
    (*values)[i] = count > 0 ? sum / count : 0.0;
  }
}

namespace {

// The image scales of EstimateDepth: its options are given at 320 x 320.
struct DepthScales {
  double search_px = 0.0;      // search along the contour normal, each side
  int specular_margin_px = 0;  // halo ignored around a specular highlight
  double smoothing_sigma_px = 0.0;
  int tangent_step = 1;  // contour points either side for the tangent
  int steps = 1;         // samples along the normal, each side
};

DepthScales ResolveScales(const DepthOptions& options, cv::Size size) {
  DepthScales s;
  const double scale = std::min(size.width, size.height) / 320.0;
  s.search_px = std::max(2.0, options.normal_search_px * scale);
  s.specular_margin_px = static_cast<int>(std::lround(options.specular_margin_px * scale));
  s.smoothing_sigma_px = options.smoothing_sigma_px * scale;
  s.tangent_step = std::max(1, static_cast<int>(std::lround(2.0 * scale)));
  s.steps = static_cast<int>(std::ceil(s.search_px));
  return s;
}

// The gray image, Gaussian-smoothed over the region that the normal searches of the contour
// can reach (its bounding box grown by the search, 3 sigma and 2 px), sampled bilinearly.
class SmoothedGray {
 public:
  SmoothedGray(const cv::Mat& gray, const std::vector<Eigen::Vector2d>& points_px,
               const DepthScales& scales) {
    double min_x = 1e18, min_y = 1e18, max_x = -1e18, max_y = -1e18;
    for (const auto& p : points_px) {
      min_x = std::min(min_x, p.x());
      min_y = std::min(min_y, p.y());
      max_x = std::max(max_x, p.x());
      max_y = std::max(max_y, p.y());
    }
    const int pad =
        static_cast<int>(std::ceil(scales.search_px + 3.0 * scales.smoothing_sigma_px + 2.0));
    cv::Rect roi(cv::Point(static_cast<int>(std::floor(min_x)) - pad,
                           static_cast<int>(std::floor(min_y)) - pad),
                 cv::Point(static_cast<int>(std::ceil(max_x)) + pad + 1,
                           static_cast<int>(std::ceil(max_y)) + pad + 1));
    roi &= cv::Rect(0, 0, gray.cols, gray.rows);
    if (roi.empty()) return;
    gray(roi).convertTo(smooth_, CV_32F);
    const double sigma_px = scales.smoothing_sigma_px;
    if (sigma_px > 0.0)
      cv::GaussianBlur(smooth_, smooth_, cv::Size(), sigma_px, sigma_px, cv::BORDER_REPLICATE);
    origin_x_ = roi.x;
    origin_y_ = roi.y;
  }
  bool empty() const { return smooth_.empty(); }
  // The smoothed gray (0..255) at image position (x, y), px; false outside the region.
  bool Sample(double x, double y, double* gray) const {
    return SampleBilinear(smooth_, x - origin_x_, y - origin_y_, gray);
  }

 private:
  cv::Mat smooth_;  // CV_32FC1
  double origin_x_ = 0.0, origin_y_ = 0.0;
};

// The unit normal of the contour at point i, pointing outwards (away from the lumen centre);
// none where neither the tangent nor the direction from the lumen centre is defined.
std::optional<Eigen::Vector2d> OutwardNormal(const std::vector<Eigen::Vector2d>& points_px, int i,
                                             int tangent_step,
                                             const Eigen::Vector2d& lumen_centre_px) {
  const int n = static_cast<int>(points_px.size());
  const Eigen::Vector2d& p = points_px[i];
  const Eigen::Vector2d tangent =
      points_px[std::min(n - 1, i + tangent_step)] - points_px[std::max(0, i - tangent_step)];
  Eigen::Vector2d normal(-tangent.y(), tangent.x());
  if (normal.norm() < 1e-9) normal = p - lumen_centre_px;
  if (normal.norm() < 1e-9) return std::nullopt;
  normal.normalize();
  if (normal.dot(p - lumen_centre_px) < 0.0) normal = -normal;
  return normal;
}

// The light as the near-light model uses it: calibrated, or C = albedo = 1 at the lens with the
// uncalibrated gamma.
struct NearLight {
  double gamma = 1.0;
  double c = 1.0;  // mm^2 when calibrated
  double albedo = 1.0;
  Eigen::Vector3d offset_mm = Eigen::Vector3d::Zero();
};

NearLight ResolveLight(const LightCalibration& light, const DepthOptions& options) {
  NearLight out;
  out.gamma = light.known ? light.gamma : options.uncalibrated_gamma;
  out.c = light.known ? light.c : 1.0;
  out.albedo = light.known ? light.albedo : 1.0;
  out.offset_mm = light.known ? light.light_offset_mm : Eigen::Vector3d::Zero();
  return out;
}

// What one point's distance is read from.
struct PointSearch {
  const cv::Mat& gray;        // CV_8UC1, for the specular test
  const cv::Mat& valid_mask;  // CV_8UC1 or empty
  const SmoothedGray& smooth;
  const DepthOptions& options;
  const DepthScales& scales;

  // Inside the image and the mask, not specular (nor next to a highlight).
  bool UsableAt(const Eigen::Vector2d& q) const {
    return Usable(gray, valid_mask, q.x(), q.y(), options.specular_gray, scales.specular_margin_px);
  }
};

// near_light: the inverse-square inversion (NearLightDistance) at the brightest non-specular
// sample along the outward normal (the fold's camera-facing flank, outside the ridge), its gray
// linearised by the gamma; 0 when there is none.
double NearLightPointDistance(const PointSearch& search, const Eigen::Vector2d& p,
                              const Eigen::Vector2d& normal, const Eigen::Vector3d& ray,
                              const NearLight& light) {
  const int steps = search.scales.steps;
  double brightest = -1.0;
  for (int s = 0; s <= steps; ++s) {
    const Eigen::Vector2d q = p + normal * (search.scales.search_px * s / steps);
    double g;
    if (!search.UsableAt(q)) continue;
    if (!search.smooth.Sample(q.x(), q.y(), &g)) continue;
    brightest = std::max(brightest, g);
  }
  if (brightest <= 0.0) return 0.0;
  const double intensity = std::pow(brightest / 255.0, light.gamma);
  return NearLightDistance(intensity, ray, light.c, light.albedo,
                           search.options.assumed_cos_incidence, light.offset_mm);
}

// paper: Eq. 7's terms at point p; false when the point's gray is not positive. i = the gray
// at p / 255; w = the offset of the brightest non-specular sample along the normal (both sides)
// over the search length; h = |mean gray inside - mean gray outside| / 255 of the samples on
// either side.
bool PaperPointTerms(const PointSearch& search, const Eigen::Vector2d& p,
                     const Eigen::Vector2d& normal, PaperTerms* terms) {
  double g0;
  if (!search.smooth.Sample(p.x(), p.y(), &g0) || g0 <= 0.0) return false;
  PaperTerms& t = *terms;
  t.i = g0 / 255.0;
  const int steps = search.scales.steps;
  const double search_px = search.scales.search_px;
  double brightest = -1.0, brightest_offset_px = 0.0;
  double sum_in = 0.0, sum_out = 0.0;
  int n_in = 0, n_out = 0;
  for (int s = -steps; s <= steps; ++s) {
    const double offset_px = search_px * s / steps;
    const Eigen::Vector2d q = p + normal * offset_px;
    double g;
    if (!search.smooth.Sample(q.x(), q.y(), &g)) continue;
    if (s > 0) {
      sum_out += g;
      ++n_out;
    }
    if (s < 0) {
      sum_in += g;
      ++n_in;
    }
    if (!search.UsableAt(q)) continue;
    if (g > brightest) {
      brightest = g;
      brightest_offset_px = std::abs(offset_px);
    }
  }
  t.w = std::clamp(brightest_offset_px / search_px, 0.0, 1.0);
  if (n_in > 0 && n_out > 0)
    t.h = std::clamp(std::abs(sum_in / n_in - sum_out / n_out) / 255.0, 0.0, 1.0);
  return true;
}

}  // namespace

absl::StatusOr<ContourDepth> EstimateDepth(const cv::Mat& gray, const cv::Mat& valid_mask,
                                           const std::vector<Eigen::Vector2d>& points_px,
                                           const ContourRays& rays,
                                           const Eigen::Vector2d& lumen_centre_px, bool closed,
                                           const LightCalibration& light,
                                           const DepthOptions& options,
                                           std::vector<PaperTerms>* paper_terms) {
  if (auto s = options.Validate(); !s.ok()) return s;
  if (gray.empty() || gray.type() != CV_8UC1)
    return absl::InvalidArgumentError("EstimateDepth needs a CV_8UC1 image");
  if (!valid_mask.empty() && (valid_mask.size() != gray.size() || valid_mask.type() != CV_8UC1))
    return absl::InvalidArgumentError("valid_mask must be CV_8UC1 of the image's size");
  if (rays.rays.size() != points_px.size() || rays.valid.size() != points_px.size())
    return absl::InvalidArgumentError("rays and points_px differ in length");

  const int n = static_cast<int>(points_px.size());
  ContourDepth out;
  out.distance.assign(n, 0.0);
  out.valid.assign(n, false);
  if (paper_terms) paper_terms->assign(n, PaperTerms{});
  if (n == 0) return out;

  const DepthScales scales = ResolveScales(options, gray.size());
  const SmoothedGray smooth(gray, points_px, scales);
  if (smooth.empty()) return out;
  const PointSearch search{gray, valid_mask, smooth, options, scales};
  const NearLight near_light = ResolveLight(light, options);

  // Per-point distances, then smoothed along the contour.
  for (int i = 0; i < n; ++i) {
    if (!rays.valid[i]) continue;
    const std::optional<Eigen::Vector2d> normal =
        OutwardNormal(points_px, i, scales.tangent_step, lumen_centre_px);
    if (!normal) continue;
    double d = 0.0;
    if (options.model == DepthModel::kNearLight) {
      d = NearLightPointDistance(search, points_px[i], *normal, rays.rays[i], near_light);
    } else {
      PaperTerms terms;
      if (!PaperPointTerms(search, points_px[i], *normal, &terms)) continue;
      d = PaperDistance(terms, Camera::RayAngle(rays.rays[i]), near_light.c);  // Eq. 7
      if (paper_terms) (*paper_terms)[i] = terms;
    }
    if (d > 0.0) {
      out.distance[i] = d;
      out.valid[i] = true;
    }
  }
  SmoothAlongContour(closed, options.smoothing_window_fraction, options.min_half_window,
                     &out.distance, &out.valid);
  for (int i = 0; i < n; ++i) out.valid[i] = out.valid[i] && rays.valid[i];
  return out;
}

}  // namespace haustra
