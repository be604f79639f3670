#include "core/pipeline/contours.h"

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <vector>

#include "absl/strings/str_cat.h"

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;

double Deg2Rad(double deg) { return deg * kPi / 180.0; }
double Rad2Deg(double rad) { return rad * 180.0 / kPi; }

// Wraps an angle to (-pi, pi].
double WrapPi(double a) {
  a = std::fmod(a + kPi, kTwoPi);
  if (a <= 0.0) a += kTwoPi;
  return a - kPi;
}

// A point of a chain in polar coordinates around o; theta is unwrapped (increasing).
struct Polar {
  double theta;
  double r;
};
using PolarChain = std::vector<Polar>;

Eigen::Vector2d ToCart(const Eigen::Vector2d& o, double theta, double r) {
  return o + r * Eigen::Vector2d(std::cos(theta), std::sin(theta));
}


// One end of a chain: its last sample, the radius slope dr/dtheta and the unit tangent in
// the direction of increasing theta.
struct End {
  double theta = 0.0;
  double r = 0.0;
  double slope = 0.0;
  Eigen::Vector2d point = Eigen::Vector2d::Zero();
  Eigen::Vector2d tangent = Eigen::Vector2d::Zero();
};

struct Segment {
  PolarChain samples;  // increasing theta, theta of the first in [0, 2 pi)
  double min_r = 0.0;
  bool used = false;
  End front, back;  // its two ends (computed once)
};

End EndOf(const PolarChain& c, bool at_back, double window_px, const Eigen::Vector2d& o) {
  const int n = static_cast<int>(c.size());
  const int step = at_back ? -1 : 1;
  const int first = at_back ? n - 1 : 0;
  End e;
  e.theta = c[first].theta;
  e.r = c[first].r;
  e.point = ToCart(o, e.theta, e.r);
  // Least-squares line r(theta) over the samples within window_px of arc from the end.
  double s0 = 0, s1 = 0, s2 = 0, t1 = 0, t2 = 0;
  double arc = 0.0;
  Eigen::Vector2d prev = e.point;
  for (int i = first, k = 0; i >= 0 && i < n; i += step, ++k) {
    const Eigen::Vector2d q = ToCart(o, c[i].theta, c[i].r);
    arc += (q - prev).norm();
    prev = q;
    if (arc > window_px && k >= 2) break;
    const double x = c[i].theta - e.theta;
    s0 += 1;
    s1 += x;
    s2 += x * x;
    t1 += c[i].r;
    t2 += x * c[i].r;
  }
  const double det = s0 * s2 - s1 * s1;
  if (s0 >= 3 && det > 1e-12) e.slope = (s0 * t2 - s1 * t1) / det;
  const double max_slope = 0.5 * e.r;  // the curve leaves a circle at no more than ~27 deg
  e.slope = std::clamp(e.slope, -max_slope, max_slope);
  const Eigen::Vector2d radial(std::cos(e.theta), std::sin(e.theta));
  const Eigen::Vector2d normal(-radial.y(), radial.x());
  e.tangent = (e.slope * radial + e.r * normal).normalized();
  return e;
}

double AngleBetweenDeg(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const double c = std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0);
  return Rad2Deg(std::acos(c));
}

// Samples of the smooth (cubic Hermite in theta) bridge strictly between a and b.
void Bridge(const End& a, const End& b_in, double theta_b, PolarChain* out) {
  const double h = theta_b - a.theta;
  if (h <= 0.0) return;
  const double r_mean = 0.5 * (a.r + b_in.r);
  const int n = static_cast<int>(std::floor(h * r_mean));  // ~1 px apart
  for (int i = 1; i < n; ++i) {
    const double t = static_cast<double>(i) / n;
    const double t2 = t * t, t3 = t2 * t;
    const double h00 = 2 * t3 - 3 * t2 + 1, h10 = t3 - 2 * t2 + t;
    const double h01 = -2 * t3 + 3 * t2, h11 = t3 - t2;
    const double r = h00 * a.r + h10 * h * a.slope + h01 * b_in.r + h11 * h * b_in.slope;
    out->push_back({a.theta + t * h, std::max(r, 0.5)});
  }
}

// Builds a segment from the pixels of one edge component.
Segment MakeSegment(const std::vector<cv::Point>& pixels, const Eigen::Vector2d& o) {
  const int n = static_cast<int>(pixels.size());
  std::vector<Polar> p(n);
  for (int i = 0; i < n; ++i) {
    const double dx = pixels[i].x - o.x(), dy = pixels[i].y - o.y();
    double th = std::atan2(dy, dx);
    if (th < 0) th += kTwoPi;
    p[i] = {th, std::hypot(dx, dy)};
  }
  std::sort(p.begin(), p.end(), [](const Polar& a, const Polar& b) {
    return a.theta < b.theta || (a.theta == b.theta && a.r < b.r);
  });
  // Start after the largest azimuth gap (so a segment crossing theta = 0 stays contiguous).
  int start = 0;
  double largest = p.front().theta + kTwoPi - p.back().theta;
  for (int i = 1; i < n; ++i) {
    if (p[i].theta - p[i - 1].theta > largest) {
      largest = p[i].theta - p[i - 1].theta;
      start = i;
    }
  }
  std::vector<Polar> q;
  q.reserve(n);
  for (int k = 0; k < n; ++k) {
    Polar s = p[(start + k) % n];
    if (start + k >= n) s.theta += kTwoPi;
    q.push_back(s);
  }
  double r_mean = 0.0;
  for (const Polar& s : q) r_mean += s.r;
  r_mean /= n;
  // Bins of ~1 px of arc: mean azimuth, median radius.
  const double bin = 1.0 / std::max(r_mean, 1.0);
  Segment seg;
  seg.min_r = std::numeric_limits<double>::max();
  std::vector<double> rs;
  for (int i = 0; i < n;) {
    int j = i;
    double th_sum = 0.0;
    rs.clear();
    while (j < n && q[j].theta - q[i].theta < bin) {
      th_sum += q[j].theta;
      rs.push_back(q[j].r);
      ++j;
    }
    std::nth_element(rs.begin(), rs.begin() + rs.size() / 2, rs.end());
    const double r = rs[rs.size() / 2];
    seg.samples.push_back({th_sum / (j - i), r});
    seg.min_r = std::min(seg.min_r, r);
    i = j;
  }
  if (seg.samples.front().theta >= kTwoPi) {
    for (Polar& s : seg.samples) s.theta -= kTwoPi;
  }
  return seg;
}

// Eq. 3.
double JoinCost(double d_px, double theta0_deg, double theta1_deg, double theta2_deg,
                double lambda_px, double theta_m_deg, double p) {
  const double theta = std::max({theta0_deg, theta1_deg, theta2_deg});
  return d_px / lambda_px * p + theta / theta_m_deg * (1.0 - p);
}

// RMS residual of r(theta) from a least-squares fit of c0 + first and second harmonics,
// relative to the mean radius.
double RadialRoughness(const PolarChain& c) {
  const int n = static_cast<int>(c.size());
  if (n < 8) return 0.0;
  Eigen::MatrixXd a(n, 5);
  Eigen::VectorXd b(n);
  double mean_r = 0.0;
  for (int i = 0; i < n; ++i) {
    const double t = c[i].theta;
    a.row(i) << 1.0, std::cos(t), std::sin(t), std::cos(2 * t), std::sin(2 * t);
    b(i) = c[i].r;
    mean_r += c[i].r;
  }
  mean_r /= n;
  const Eigen::VectorXd x = a.colPivHouseholderQr().solve(b);
  const double rms = std::sqrt((a * x - b).squaredNorm() / n);
  return rms / std::max(mean_r, 1.0);
}

// Cartesian contour from a chain, resampled at step_px by arc length.
std::vector<Eigen::Vector2d> Resample(const PolarChain& chain, bool closed, double step_px,
                                      const Eigen::Vector2d& o) {
  std::vector<Eigen::Vector2d> pts;
  pts.reserve(chain.size() + 1);
  for (const Polar& s : chain) pts.push_back(ToCart(o, s.theta, s.r));
  if (closed) pts.push_back(pts.front());
  std::vector<Eigen::Vector2d> out;
  if (pts.size() < 2) return pts;
  double total = 0.0;
  for (size_t i = 1; i < pts.size(); ++i) total += (pts[i] - pts[i - 1]).norm();
  const int n = std::max(2, static_cast<int>(std::round(total / step_px)));
  const double step = total / n;
  const int count = closed ? n : n + 1;
  out.reserve(count);
  size_t seg = 1;
  double seg_start = 0.0;
  double seg_len = (pts[1] - pts[0]).norm();
  for (int k = 0; k < count; ++k) {
    const double s = std::min(k * step, total);
    while (seg + 1 < pts.size() && s > seg_start + seg_len) {
      seg_start += seg_len;
      ++seg;
      seg_len = (pts[seg] - pts[seg - 1]).norm();
    }
    const double t = seg_len > 0.0 ? std::clamp((s - seg_start) / seg_len, 0.0, 1.0) : 0.0;
    out.push_back(pts[seg - 1] + t * (pts[seg] - pts[seg - 1]));
  }
  return out;
}

}  // namespace

absl::Status ContourOptions::Validate() const {
  auto bad = [](const std::string& what) { return absl::InvalidArgumentError(what); };
  if (!(level_delta_gray >= 1.0 && level_delta_gray <= 32.0)) {
    return bad(absl::StrCat("level_delta_gray must be in [1, 32], got ", level_delta_gray));
  }
  if (!(level_max_variation > 0.0 && level_max_variation <= 4.0)) {
    return bad(absl::StrCat("level_max_variation must be in (0, 4], got ", level_max_variation));
  }
  if (!(level_min_radius_fraction >= 0.0 && level_min_radius_fraction < 0.5)) {
    return bad(absl::StrCat("level_min_radius_fraction must be in [0, 0.5), got ",
                            level_min_radius_fraction));
  }
  if (!(level_min_support >= 0.0 && level_min_support <= 1.0)) {
    return bad(absl::StrCat("level_min_support must be in [0, 1], got ", level_min_support));
  }
  if (level_spill_gray < 0 || level_spill_gray > 64) {
    return bad(absl::StrCat("level_spill_gray must be in [0, 64], got ", level_spill_gray));
  }
  if (!(level_min_spill >= 1.0 && level_min_spill <= 16.0)) {
    return bad(absl::StrCat("level_min_spill must be in [1, 16], got ", level_min_spill));
  }
  if (!(doubled_edge_max_gap_fraction >= 0.0 && doubled_edge_max_gap_fraction < 1.0)) {
    return bad(absl::StrCat("doubled_edge_max_gap_fraction must be in [0, 1), got ",
                            doubled_edge_max_gap_fraction));
  }
  if (!(doubled_edge_min_dip_gray >= 0.0 && doubled_edge_min_dip_gray <= 64.0)) {
    return bad(absl::StrCat("doubled_edge_min_dip_gray must be in [0, 64], got ",
                            doubled_edge_min_dip_gray));
  }
  if (working_max_side_px != 0 && working_max_side_px < 64) {
    return bad(absl::StrCat("working_max_side_px must be 0 or >= 64, got ", working_max_side_px));
  }
  if (!(level_duplicate_px >= 0.0 && std::isfinite(level_duplicate_px))) {
    return bad(absl::StrCat("level_duplicate_px must be >= 0, got ", level_duplicate_px));
  }
  if (!(log_offset_gray >= 0.0 && std::isfinite(log_offset_gray))) {
    return bad(absl::StrCat("log_offset_gray must be >= 0 (0 = off), got ", log_offset_gray));
  }
  if (!(gaussian_sigma_px >= 0.0 && gaussian_sigma_px < 100.0)) {
    return bad(absl::StrCat("gaussian_sigma_px must be in [0, 100), got ", gaussian_sigma_px));
  }
  if (!(canny_high_quantile > 0.0 && canny_high_quantile < 1.0)) {
    return bad(absl::StrCat("canny_high_quantile must be in (0, 1), got ", canny_high_quantile));
  }
  if (!(canny_low_ratio > 0.0 && canny_low_ratio <= 1.0)) {
    return bad(absl::StrCat("canny_low_ratio must be in (0, 1], got ", canny_low_ratio));
  }
  if (!(canny_min_step_gray >= 0.0 && canny_min_step_gray <= 255.0)) {
    return bad(absl::StrCat("canny_min_step_gray must be in [0, 255], got ", canny_min_step_gray));
  }
  if (!(canny_low >= 0.0 && canny_high >= 0.0 && std::isfinite(canny_low) &&
        std::isfinite(canny_high)) ||
      (canny_high > 0.0 && canny_low > canny_high) || (canny_high == 0.0 && canny_low > 0.0)) {
    return bad(absl::StrCat("need 0 <= canny_low <= canny_high (or both 0 = auto), got ", canny_low,
                            ", ", canny_high));
  }
  if (!(min_edge_length_px >= 0.0 && std::isfinite(min_edge_length_px))) {
    return bad(absl::StrCat("min_edge_length_px must be >= 0, got ", min_edge_length_px));
  }
  if (!(max_edge_radial_angle_deg > 0.0 && max_edge_radial_angle_deg <= 90.0)) {
    return bad(absl::StrCat("max_edge_radial_angle_deg must be in (0, 90], got ",
                            max_edge_radial_angle_deg));
  }
  if (!(lambda_px >= 0.0 && std::isfinite(lambda_px))) {
    return bad(absl::StrCat("lambda_px must be >= 0 (0 = auto), got ", lambda_px));
  }
  if (!(theta_m_deg > 0.0 && theta_m_deg <= 180.0)) {
    return bad(absl::StrCat("theta_m_deg must be in (0, 180], got ", theta_m_deg));
  }
  if (!(p_weight >= 0.0 && p_weight <= 1.0)) {
    return bad(absl::StrCat("p_weight must be in [0, 1], got ", p_weight));
  }
  if (!(tangent_window_px >= 0.0 && std::isfinite(tangent_window_px))) {
    return bad(absl::StrCat("tangent_window_px must be >= 0, got ", tangent_window_px));
  }
  if (!(max_overlap_deg >= 0.0 && max_overlap_deg < 90.0)) {
    return bad(absl::StrCat("max_overlap_deg must be in [0, 90), got ", max_overlap_deg));
  }
  if (!(max_join_radius_dev >= 0.0 && max_join_radius_dev <= 1.0)) {
    return bad(absl::StrCat("max_join_radius_dev must be in [0, 1] (0 = off), got ",
                            max_join_radius_dev));
  }
  if (!(max_partial_roughness >= 0.0 && max_partial_roughness <= 1.0)) {
    return bad(absl::StrCat("max_partial_roughness must be in [0, 1] (0 = off), got ",
                            max_partial_roughness));
  }
  if (!(resample_step_px >= 0.25 && resample_step_px <= 100.0)) {
    return bad(absl::StrCat("resample_step_px must be in [0.25, 100], got ", resample_step_px));
  }
  if (!(min_partial_coverage_deg >= 0.0 && min_partial_coverage_deg <= 360.0)) {
    return bad(absl::StrCat("min_partial_coverage_deg must be in [0, 360], got ",
                            min_partial_coverage_deg));
  }
  if (!(mask_margin_px >= 0.0 && mask_margin_px < 1000.0)) {
    return bad(absl::StrCat("mask_margin_px must be in [0, 1000), got ", mask_margin_px));
  }
  if (!(min_radius_px >= 0.0 && std::isfinite(min_radius_px))) {
    return bad(absl::StrCat("min_radius_px must be >= 0, got ", min_radius_px));
  }
  return absl::OkStatus();
}

namespace {

// The options' automatic values resolved for one image, px.
struct ContourScales {
  double sigma_px = 0.0;            // Gaussian smoothing before Canny
  double min_edge_length_px = 0.0;  // shortest segment kept
  double lambda_px = 0.0;           // Eq. 3 lambda
  double tangent_window_px = 0.0;   // chain end used for the end tangent and radius slope
  int margin_px = 0;                // edge pixels this close to the rim or border are dropped
  double chord_min_px = 0.0;        // below this a join's chord direction is pixel noise
};

ContourScales ResolveScales(const ContourOptions& options, cv::Size size) {
  ContourScales s;
  const int min_side = std::min(size.width, size.height);
  s.sigma_px =
      options.gaussian_sigma_px > 0.0 ? options.gaussian_sigma_px : std::max(1.0, min_side / 240.0);
  s.min_edge_length_px = options.min_edge_length_px > 0.0 ? options.min_edge_length_px
                                                          : std::max(6.0, min_side / 32.0);
  s.lambda_px = options.lambda_px > 0.0 ? options.lambda_px : min_side / 10.0;
  s.tangent_window_px = options.tangent_window_px > 0.0 ? options.tangent_window_px
                                                        : std::max(5.0, s.lambda_px / 3.0);
  const double margin_px =
      options.mask_margin_px > 0.0 ? options.mask_margin_px : 2.0 * s.sigma_px + 2.0;
  s.margin_px = static_cast<int>(std::ceil(margin_px));
  s.chord_min_px = 1.5 * s.sigma_px + 2.0;
  return s;
}

// Where edge pixels may lie: inside the image less margin_px, and inside the valid mask eroded
// by margin_px.
struct EdgeArea {
  cv::Mat valid;  // the eroded valid mask, CV_8UC1; empty = all valid
  int margin_px = 0;
  cv::Size size;

  bool Contains(int x, int y) const {
    if (x < margin_px || y < margin_px || x >= size.width - margin_px ||
        y >= size.height - margin_px) {
      return false;
    }
    return valid.empty() || valid.at<uint8_t>(y, x) != 0;
  }
};

EdgeArea MakeEdgeArea(const cv::Mat& valid_mask, int margin_px, cv::Size size) {
  EdgeArea area;
  area.margin_px = margin_px;
  area.size = size;
  if (!valid_mask.empty() && cv::countNonZero(valid_mask) != static_cast<int>(valid_mask.total())) {
    cv::compare(valid_mask, 0, area.valid, cv::CMP_NE);
    cv::erode(
        area.valid, area.valid,
        cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * margin_px + 1, 2 * margin_px + 1)),
        cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  }
  return area;
}

// The image the edges are found on: log-compressed (L = 255 ln(1 + g / k) / ln(1 + 255 / k)),
// or gray itself when log_offset_gray is 0. Never a header of gray (cv::LUT would write into
// the caller's image).
cv::Mat EdgeSource(const cv::Mat& gray, double log_offset_gray) {
  if (log_offset_gray <= 0.0) return gray;
  cv::Mat lut(1, 256, CV_8UC1);
  const double k = log_offset_gray, scale = 255.0 / std::log1p(255.0 / k);
  for (int g = 0; g < 256; ++g) {
    lut.at<uint8_t>(g) = cv::saturate_cast<uint8_t>(scale * std::log1p(g / k));
  }
  cv::Mat source;
  cv::LUT(gray, lut, source);
  return source;
}

// Automatic Canny high threshold, Sobel L1 units: the canny_high_quantile of the gradient
// magnitude |dx| + |dy| over the edge area (every second pixel), at least the floor of a
// canny_min_step_gray step edge after the Gaussian, 8 step / (sqrt(2 pi) sigma). None when
// the area has no pixel.
std::optional<double> AutomaticCannyHigh(const cv::Mat& dx, const cv::Mat& dy, const EdgeArea& area,
                                         const ContourOptions& options, double sigma_px) {
  constexpr int kBins = 2048;
  std::vector<int> hist(kBins, 0);
  int total = 0;
  for (int y = area.margin_px; y < area.size.height - area.margin_px; y += 2) {
    const int16_t* gx = dx.ptr<int16_t>(y);
    const int16_t* gy = dy.ptr<int16_t>(y);
    for (int x = area.margin_px; x < area.size.width - area.margin_px; x += 2) {
      if (!area.valid.empty() && !area.valid.at<uint8_t>(y, x)) continue;
      const int magnitude = std::min(kBins - 1, std::abs(gx[x]) + std::abs(gy[x]));
      ++hist[magnitude];
      ++total;
    }
  }
  if (total == 0) return std::nullopt;
  const int target = static_cast<int>(std::ceil(options.canny_high_quantile * total));
  int accumulated = 0, quantile = 0;
  for (; quantile < kBins; ++quantile) {
    accumulated += hist[quantile];
    if (accumulated >= target) break;
  }
  const double floor = 8.0 * options.canny_min_step_gray / (std::sqrt(2.0 * kPi) * sigma_px);
  return std::max(static_cast<double>(quantile), floor);
}

// Step 1: Canny edges (CV_8UC1) and the Sobel gradients they come from (CV_16S) of the
// smoothed edge source. False when the area has no pixel for the automatic thresholds.
bool FindEdges(const cv::Mat& gray, const EdgeArea& area, const ContourOptions& options,
               double sigma_px, cv::Mat* smooth, cv::Mat* edges, cv::Mat* dx, cv::Mat* dy,
               ContourSummary* sum) {
  cv::GaussianBlur(EdgeSource(gray, options.log_offset_gray), *smooth, cv::Size(0, 0), sigma_px,
                   sigma_px, cv::BORDER_REPLICATE);
  cv::Sobel(*smooth, *dx, CV_16S, 1, 0, 3, 1, 0, cv::BORDER_REPLICATE);
  cv::Sobel(*smooth, *dy, CV_16S, 0, 1, 3, 1, 0, cv::BORDER_REPLICATE);
  double high = options.canny_high, low = options.canny_low;
  if (high <= 0.0) {
    const std::optional<double> automatic_high =
        AutomaticCannyHigh(*dx, *dy, area, options, sigma_px);
    if (!automatic_high) return false;
    high = *automatic_high;
    low = options.canny_low_ratio * high;
  }
  sum->canny_low = low;
  sum->canny_high = high;
  cv::Canny(*dx, *dy, *edges, low, high, false);
  return true;
}

// Step 6: the rings of the nested dark regions around o. A priority flood from o gives every
// pixel of the edge area the least level at which it joins o's dark region (the highest gray on
// the best path from o); the region at level l is every pixel at or below it. Where a fold's
// crest rings the region, the region stops growing while l climbs the crest's gray ramp: its
// area is stable (the idea of maximally stable extremal regions, cv::MSER, which does not
// restrict its regions to those holding o). Levels where the relative growth
// (A(l + delta) - A(l - delta)) / A(l) is a local minimum below level_max_variation, before the
// region reaches the edge area's rim or half the image, are rings, if their radius differs
// from a stabler ring's and the region spills past them (a crest holds the region back, the
// wall's shading only slows it: ContourOptions::level_spill_gray).
// Each point of a ring moves along its ray to the steepest gradient within level_duplicate_px;
// a ring is kept when at least level_min_support of its azimuth bins reach min_gradient there
// (the frame's Canny low threshold).
std::vector<FoldContour2d> LevelSetRings(const cv::Mat& smooth, const cv::Mat& dx,
                                         const cv::Mat& dy, const EdgeArea& area,
                                         const Eigen::Vector2d& o, const ContourOptions& options,
                                         double min_gradient) {
  // The flood runs on the image area-downsampled by an integer factor so that its shorter side
  // is at most kFloodSidePx (its cost is linear in the pixels); the rings' points are then
  // placed at full resolution on the gradient.
  constexpr int kFloodSidePx = 720;
  const int factor = std::max(1, std::min(smooth.cols, smooth.rows) / kFloodSidePx);
  cv::Mat flood_gray = smooth;
  if (factor > 1) {
    cv::resize(smooth, flood_gray, cv::Size(smooth.cols / factor, smooth.rows / factor), 0, 0,
               cv::INTER_AREA);
  }
  const int width = flood_gray.cols, height = flood_gray.rows;
  auto to_full = [&](double v) { return (v + 0.5) * factor - 0.5; };
  const Eigen::Vector2d o_flood((o.x() + 0.5) / factor - 0.5, (o.y() + 0.5) / factor - 0.5);
  const int ox = static_cast<int>(std::lround(o_flood.x()));
  const int oy = static_cast<int>(std::lround(o_flood.y()));
  // state: 0 = outside the edge area (every full-resolution pixel under a flood pixel in it),
  // with a one-pixel frame of 0 so that no neighbour leaves the image; 1 = inside, not yet
  // queued; 2 = queued. One byte read per neighbour.
  if (ox < 0 || oy < 0 || ox >= width || oy >= height) return {};
  std::vector<uint8_t> state(static_cast<size_t>(width) * height, 0);
  if (factor == 1) {
    const int m = std::max(1, area.margin_px);
    for (int y = m; y < height - m; ++y) {
      uint8_t* row = state.data() + static_cast<size_t>(y) * width;
      if (area.valid.empty()) {
        std::fill(row + m, row + width - m, uint8_t{1});
      } else {
        const uint8_t* valid = area.valid.ptr<uint8_t>(y);
        for (int x = m; x < width - m; ++x) row[x] = valid[x] != 0;
      }
    }
  } else {
    for (int y = 1; y + 1 < height; ++y) {
      uint8_t* row = state.data() + static_cast<size_t>(y) * width;
      for (int x = 1; x + 1 < width; ++x) {
        row[x] = area.Contains(x * factor, y * factor) &&
                 area.Contains(x * factor + factor - 1, y * factor + factor - 1);
      }
    }
  }
  uint8_t* st = state.data();
  const uint8_t* gray = flood_gray.data;
  cv::Mat level(height, width, CV_8UC1, cv::Scalar(255));  // 255 = not flooded
  uint8_t* lv = level.data;
  std::array<std::vector<int>, 256> buckets;
  std::array<int, 256> count{};
  const int seed = oy * width + ox;
  if (st[seed] == 0) return {};
  buckets[gray[seed]].push_back(seed);
  st[seed] = 2;
  const int neighbours[4] = {-1, 1, -width, width};
  int rim_level = 256;  // the least level at which the region touches the rim (or grows too big)
  std::array<cv::Rect, 256> boxes;  // the region's box after each level
  int box_min_x = ox, box_max_x = ox, box_min_y = oy, box_max_y = oy;
  const int max_flooded = static_cast<int>(0.5 * width * height);
  // A pixel's row p / width as a multiply and a shift (Granlund and Montgomery's division by
  // an invariant integer): exact for every p < 2^kIndexBits with shift kIndexBits + ceil(log2
  // width) and multiplier ceil(2^shift / width).
  // (A flood image of 2^24 pixels, kFloodSidePx on its shorter side, would be over 23,000 px
  // long; such a frame gets no level-set rings.)
  constexpr int kIndexBits = 24;
  if (static_cast<int64_t>(width) * height >= (int64_t{1} << kIndexBits)) return {};
  int width_bits = 0;
  while ((1 << width_bits) < width) ++width_bits;
  const int row_shift = kIndexBits + width_bits;
  const uint64_t row_multiplier = ((uint64_t{1} << row_shift) + width - 1) / width;
  int flooded = 0;
  for (int l = 0; l < 256 && l < rim_level; ++l) {
    std::vector<int>& bucket = buckets[l];
    int at_level = 0;
    while (!bucket.empty()) {
      const int p = bucket.back();
      bucket.pop_back();
      lv[p] = static_cast<uint8_t>(l);
      if (flooded + ++at_level > max_flooded) rim_level = std::min(rim_level, l);
      const int py = static_cast<int>((static_cast<uint64_t>(p) * row_multiplier) >> row_shift);
      const int px = p - py * width;
      box_min_x = std::min(box_min_x, px);
      box_max_x = std::max(box_max_x, px);
      box_min_y = std::min(box_min_y, py);
      box_max_y = std::max(box_max_y, py);
      for (const int d : neighbours) {
        const int q = p + d;
        const uint8_t s_q = st[q];
        if (s_q == 0) {
          rim_level = std::min(rim_level, l);
        } else if (s_q == 1) {
          st[q] = 2;
          buckets[std::max<int>(l, gray[q])].push_back(q);
        }
      }
    }
    count[l] = at_level;
    flooded += at_level;
    boxes[l] = cv::Rect(box_min_x, box_min_y, box_max_x - box_min_x + 1, box_max_y - box_min_y + 1);
  }
  if (rim_level > 255) rim_level = 255;
  std::array<double, 256> cumulative{};
  double total = 0.0;
  for (int l = 0; l < 256; ++l) {
    total += count[l];
    cumulative[l] = total;
  }
  const int delta = std::max(1, static_cast<int>(std::lround(options.level_delta_gray)));
  const double min_side = std::min(width, height);
  const double min_area = kPi * std::pow(options.level_min_radius_fraction * min_side, 2);
  std::vector<double> variation(256, std::numeric_limits<double>::infinity());
  for (int l = delta; l + delta < rim_level; ++l) {
    if (cumulative[l] < min_area) continue;
    variation[l] = (cumulative[l + delta] - cumulative[l - delta]) / cumulative[l];
  }
  std::vector<int> stable;
  for (int l = delta; l + delta < rim_level; ++l) {
    const double v = variation[l];
    if (!(v < options.level_max_variation)) continue;
    if (v > variation[l - 1] || v > variation[l + 1]) continue;
    if (!stable.empty() && stable.back() == l - 1 && variation[l - 1] == v) continue;  // plateau
    stable.push_back(l);
  }
  std::stable_sort(stable.begin(), stable.end(),
                   [&](int a, int b) { return variation[a] < variation[b]; });

  std::vector<FoldContour2d> rings;
  std::vector<double> ring_radii;
  cv::Mat region;
  for (const int l : stable) {
    if (options.level_spill_gray > 0) {
      // The ring's plateau ends where its region has grown by level_max_variation (the crest's
      // top); past it the region must spill. The flood stopped at the rim, so cumulative[]
      // beyond rim_level is the region at the rim: a region that reaches it first never spills.
      const double plateau_end_area = (1.0 + options.level_max_variation) * cumulative[l];
      int end = l;
      while (end < 255 && cumulative[end + 1] <= plateau_end_area) ++end;
      const int past = std::min(255, end + options.level_spill_gray);
      if (cumulative[past] < options.level_min_spill * cumulative[end]) continue;
    }
    const double radius = factor * std::sqrt(cumulative[l] / kPi);  // full resolution
    bool duplicate = false;
    for (const double r : ring_radii) {
      duplicate |= std::abs(r - radius) < std::max(options.level_duplicate_px, 0.08 * radius);
    }
    if (duplicate) continue;
    // The region within its box and a pixel around it, outlined in flood image coordinates.
    const cv::Rect roi = cv::Rect(boxes[l].x - 1, boxes[l].y - 1, boxes[l].width + 2,
                                  boxes[l].height + 2) & cv::Rect(0, 0, width, height);
    cv::compare(level(roi), l, region, cv::CMP_LE);
    std::vector<std::vector<cv::Point>> outlines;
    cv::findContours(region, outlines, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE, roi.tl());
    if (outlines.empty()) continue;
    const auto& outline = *std::max_element(
        outlines.begin(), outlines.end(), [](const auto& a, const auto& b) { return a.size() < b.size(); });
    // Star-shaped around o: the outermost point per azimuth bin of about resample_step_px. The
    // outline is walked as a closed polygon, each step cut into pieces of at most half a bin of
    // azimuth, so that a ring whose outline passes near o (a lobed far fold around an off-centre
    // lumen, where one px of outline sweeps several bins) still marks every bin it crosses.
    const int bins = std::max(24, static_cast<int>(std::lround(2.0 * kPi * radius / options.resample_step_px)));
    std::vector<double> bin_r(bins, -1.0);
    const double bin_rad = kTwoPi / bins;
    auto mark = [&](double x, double y, double theta) {
      if (theta < 0) theta += kTwoPi;
      const int b = std::min(bins - 1, static_cast<int>(theta / kTwoPi * bins));
      bin_r[b] = std::max(bin_r[b], std::hypot(x, y));
    };
    // The outline's points about o, with their azimuths (each computed once).
    std::vector<Eigen::Vector3d> polar(outline.size());
    for (size_t i = 0; i < outline.size(); ++i) {
      const double x = to_full(outline[i].x) - o.x(), y = to_full(outline[i].y) - o.y();
      polar[i] = {x, y, std::atan2(y, x)};
    }
    for (size_t i = 0; i < polar.size(); ++i) {
      const Eigen::Vector3d& p = polar[i];
      const Eigen::Vector3d& q = polar[(i + 1) % polar.size()];
      mark(p.x(), p.y(), p.z());
      const double step_rad = std::abs(WrapPi(q.z() - p.z()));
      const int pieces = std::max(1, static_cast<int>(std::ceil(step_rad / (0.5 * bin_rad))));
      for (int k = 1; k < pieces; ++k) {
        const double f = static_cast<double>(k) / pieces;
        const double x = p.x() + f * (q.x() - p.x()), y = p.y() + f * (q.y() - p.y());
        mark(x, y, std::atan2(y, x));
      }
    }
    PolarChain samples;
    for (int b = 0; b < bins; ++b) {
      if (bin_r[b] > 0.0) samples.push_back({(b + 0.5) * kTwoPi / bins, bin_r[b]});
    }
    if (samples.size() < static_cast<size_t>(0.9 * bins)) continue;  // o is not inside it
    // The iso-line lies on the crest's ramp; the edge is where the ramp is steepest: each sample
    // moves along its ray to the gradient's maximum within level_duplicate_px.
    int supported = 0;
    for (Polar& s : samples) {
      double best_r = s.r, best_g = -1.0;
      const double reach = options.level_duplicate_px + factor - 1;
      const double cos_theta = std::cos(s.theta), sin_theta = std::sin(s.theta);
      for (double r = s.r - reach; r <= s.r + reach; r += 0.5) {
        const int x = static_cast<int>(std::lround(o.x() + r * cos_theta));
        const int y = static_cast<int>(std::lround(o.y() + r * sin_theta));
        if (r <= 0.0 || !area.Contains(x, y)) continue;
        const double g = std::abs(dx.at<int16_t>(y, x)) + std::abs(dy.at<int16_t>(y, x));
        if (g > best_g) {
          best_g = g;
          best_r = r;
        }
      }
      s.r = best_r;
      supported += best_g >= min_gradient;
    }
    // An edge all around: a fold with a gap is a partial (the chains'), not a ring closed by
    // the iso-line across the gap.
    if (supported < options.level_min_support * bins) continue;
    FoldContour2d ring;
    ring.closed = true;
    ring.points_px = Resample(samples, true, options.resample_step_px, o);
    rings.push_back(std::move(ring));
    ring_radii.push_back(radius);
  }
  return rings;
}

// The degree of azimuth, [0, 360), of p about o; its azimuth in [0, 2 pi) in *theta (if given).
int AzimuthBin(const Eigen::Vector2d& p, const Eigen::Vector2d& o, double* theta) {
  double a = std::atan2(p.y() - o.y(), p.x() - o.x());
  if (a < 0) a += kTwoPi;
  if (theta != nullptr) *theta = a;
  return std::min(359, static_cast<int>(a / kTwoPi * 360.0));
}

// A closed contour's radius about o per degree of azimuth (a star-shaped ring; the bins its
// points miss take the nearest covered bin's radius).
std::array<double, 360> RadiusByAzimuth(const FoldContour2d& ring, const Eigen::Vector2d& o) {
  std::array<double, 360> radius;
  radius.fill(-1.0);
  for (const Eigen::Vector2d& p : ring.points_px) {
    const int bin = AzimuthBin(p, o, nullptr);
    radius[bin] = std::max(radius[bin], (p - o).norm());
  }
  for (int pass = 0; pass < 2; ++pass) {  // fill gaps from the neighbours, both directions
    for (int k = 0; k < 720; ++k) {
      const int bin = pass == 0 ? k % 360 : 359 - k % 360;
      const int previous = pass == 0 ? (bin + 359) % 360 : (bin + 1) % 360;
      if (radius[bin] < 0.0 && radius[previous] >= 0.0) radius[bin] = radius[previous];
    }
  }
  return radius;
}

// The contours that do not follow one of the rings: those with less than half of their points
// farther than max_distance_px (radially about o) from every ring.
std::vector<FoldContour2d> WithoutDuplicatesOf(const std::vector<FoldContour2d>& rings,
                                               std::vector<FoldContour2d> contours,
                                               const Eigen::Vector2d& o, double max_distance_px) {
  std::vector<std::array<double, 360>> tables;
  for (const FoldContour2d& ring : rings) tables.push_back(RadiusByAzimuth(ring, o));
  std::vector<FoldContour2d> kept;
  for (FoldContour2d& c : contours) {
    int near = 0;
    for (const Eigen::Vector2d& p : c.points_px) {
      const int bin = AzimuthBin(p, o, nullptr);
      const double r = (p - o).norm();
      bool follows = false;
      for (const auto& table : tables) follows |= std::abs(table[bin] - r) <= max_distance_px;
      near += follows;
    }
    if (2 * near < static_cast<int>(c.points_px.size())) kept.push_back(std::move(c));
  }
  return kept;
}

// The largest fall of `smooth` below its running maximum along the ray from o at azimuth
// theta, walked from radius r0 to r1 in 1 px steps (either direction: the fall is taken going
// away from o). Pixels off the image end the walk.
int FallAlongRay(const cv::Mat& smooth, const Eigen::Vector2d& o, double theta, double r0,
                 double r1) {
  const double inner = std::min(r0, r1), outer = std::max(r0, r1);
  const double c = std::cos(theta), s = std::sin(theta);
  int running_max = -1, fall = 0;
  for (double r = inner; r <= outer + 1e-9; r += 1.0) {
    const int x = static_cast<int>(std::lround(o.x() + r * c));
    const int y = static_cast<int>(std::lround(o.y() + r * s));
    if (x < 0 || y < 0 || x >= smooth.cols || y >= smooth.rows) break;
    const int value = smooth.at<uint8_t>(y, x);
    running_max = std::max(running_max, value);
    fall = std::max(fall, running_max - value);
  }
  return fall;
}

// Step 7: the contours without the partials that are a second edge of a closed ring's step
// (ContourOptions::doubled_edge_max_gap_fraction).
std::vector<FoldContour2d> WithoutDoubledEdges(std::vector<FoldContour2d> contours,
                                               const cv::Mat& smooth, const Eigen::Vector2d& o,
                                               const ContourOptions& options) {
  if (options.doubled_edge_max_gap_fraction <= 0.0) return contours;
  std::vector<std::array<double, 360>> rings;
  for (const FoldContour2d& c : contours)
    if (c.closed) rings.push_back(RadiusByAzimuth(c, o));
  if (rings.empty()) return contours;
  std::vector<FoldContour2d> kept;
  for (FoldContour2d& c : contours) {
    if (c.closed) {
      kept.push_back(std::move(c));
      continue;
    }
    int doubled = 0;
    for (const Eigen::Vector2d& p : c.points_px) {
      double theta = 0.0;
      const int bin = AzimuthBin(p, o, &theta);
      const double r = (p - o).norm();
      for (const auto& ring : rings) {
        if (std::abs(ring[bin] - r) > options.doubled_edge_max_gap_fraction * ring[bin]) continue;
        if (FallAlongRay(smooth, o, theta, r, ring[bin]) < options.doubled_edge_min_dip_gray) {
          ++doubled;
          break;
        }
      }
    }
    if (2 * doubled < static_cast<int>(c.points_px.size())) kept.push_back(std::move(c));
  }
  return kept;
}

// Step 2: the edge pixels in the area whose gradient points away from o (ridge polarity; either
// way with ridge_polarity_only = false) within max_edge_radial_angle_deg of the radial
// direction, at least min_radius_px from o. Marks them 255 in *kept (image size).
std::vector<cv::Point> KeepRidgeEdges(const cv::Mat& edges, const cv::Mat& dx, const cv::Mat& dy,
                                      const EdgeArea& area, const Eigen::Vector2d& o,
                                      const ContourOptions& options, cv::Mat* kept,
                                      ContourSummary* sum) {
  const double cos_max = std::cos(Deg2Rad(options.max_edge_radial_angle_deg));
  *kept = cv::Mat(edges.size(), CV_8UC1, cv::Scalar(0));
  std::vector<cv::Point> kept_px;
  for (int y = 0; y < edges.rows; ++y) {
    const uint8_t* edge_row = edges.ptr<uint8_t>(y);
    const int16_t* gx = dx.ptr<int16_t>(y);
    const int16_t* gy = dy.ptr<int16_t>(y);
    uint8_t* kept_row = kept->ptr<uint8_t>(y);
    for (int x = 0; x < edges.cols; ++x) {
      if (!edge_row[x] || !area.Contains(x, y)) continue;
      ++sum->edge_pixels;
      const double rx = x - o.x(), ry = y - o.y();
      const double radius = std::hypot(rx, ry);
      if (radius < options.min_radius_px) continue;
      const double gradient = std::hypot(static_cast<double>(gx[x]), static_cast<double>(gy[x]));
      if (gradient <= 0.0) continue;
      const double cos_radial = (gx[x] * rx + gy[x] * ry) / (gradient * radius);
      if (options.ridge_polarity_only ? cos_radial < cos_max : std::abs(cos_radial) < cos_max) {
        continue;
      }
      kept_row[x] = 255;
      kept_px.emplace_back(x, y);
    }
  }
  sum->kept_pixels = static_cast<int>(kept_px.size());
  return kept_px;
}

// Step 3: components of the kept pixels, two pixels in one when at most 2 px apart (Chebyshev:
// bridges the 1 px breaks that Canny's non-maximum suppression leaves in noisy edges), of at
// least min_edge_length_px pixels. A flood fill over the sparse pixels that clears *kept.
std::vector<std::vector<cv::Point>> EdgeComponents(const std::vector<cv::Point>& kept_px,
                                                   double min_edge_length_px, cv::Mat* kept) {
  std::vector<std::vector<cv::Point>> components;
  std::vector<cv::Point> stack;
  for (const cv::Point& start : kept_px) {
    if (!kept->at<uint8_t>(start)) continue;
    kept->at<uint8_t>(start) = 0;
    std::vector<cv::Point> component;
    stack.assign(1, start);
    while (!stack.empty()) {
      const cv::Point p = stack.back();
      stack.pop_back();
      component.push_back(p);
      const int y0 = std::max(0, p.y - 2), y1 = std::min(kept->rows - 1, p.y + 2);
      const int x0 = std::max(0, p.x - 2), x1 = std::min(kept->cols - 1, p.x + 2);
      for (int y = y0; y <= y1; ++y) {
        uint8_t* row = kept->ptr<uint8_t>(y);
        for (int x = x0; x <= x1; ++x) {
          if (row[x]) {
            row[x] = 0;
            stack.emplace_back(x, y);
          }
        }
      }
    }
    if (static_cast<double>(component.size()) >= min_edge_length_px) {
      components.push_back(std::move(component));
    }
  }
  return components;
}

// What the grouping (Eq. 3) needs besides the segments.
struct JoinContext {
  Eigen::Vector2d o;  // lumen centre, px
  const ContourOptions* options;
  ContourScales scales;
  double max_overlap_rad = 0.0;  // largest azimuth overlap at a join
};

// The best join found so far: segment -2 = none, -1 = close the ring; side 0 = after the
// chain's back end, 1 = before its front end; theta_shift = the turns added to the segment's
// azimuths to continue the chain's unwrapped azimuth.
struct Join {
  int segment = -2;
  int side = 0;
  double distance_px = std::numeric_limits<double>::max();
  double theta_shift = 0.0;
};

// Eq. 3 for a join of chain end p1 to segment end p2 across the azimuth gap `gap` (rad;
// forward = p2 after p1 in azimuth): accepted when d / lambda * p + max(theta0, theta1,
// theta2) / theta_m * (1 - p) < 1 and (max_join_radius_dev) radially consistent; kept in *best
// when its chord d is the shortest so far.
void ConsiderJoin(const JoinContext& context, int segment, int side, const End& p1, const End& p2,
                  double gap, double theta_shift, bool forward, Join* best) {
  const ContourOptions& options = *context.options;
  const Eigen::Vector2d chord = p2.point - p1.point;
  const double d = chord.norm();
  double theta1_deg = 0.0, theta2_deg = 0.0;
  // Below a few px the chord's direction is pixel noise: only the gap and d count.
  if (d > context.scales.chord_min_px) {
    const Eigen::Vector2d t1 = forward ? p1.tangent : Eigen::Vector2d(-p1.tangent);
    const Eigen::Vector2d t2 = forward ? p2.tangent : Eigen::Vector2d(-p2.tangent);
    theta1_deg = AngleBetweenDeg(t1, chord);
    theta2_deg = AngleBetweenDeg(t2, chord);
  }
  if (options.max_join_radius_dev > 0.0) {
    const double dtheta = forward ? gap : -gap;  // theta(p2) - theta(p1)
    const double deviation =
        std::min({std::abs(p2.r - p1.r), std::abs(p2.r - (p1.r + p1.slope * dtheta)),
                  std::abs(p1.r - (p2.r - p2.slope * dtheta))});
    if (deviation >
        options.max_join_radius_dev * std::max(p1.r, p2.r) + context.scales.chord_min_px) {
      return;
    }
  }
  const double cost = JoinCost(d, Rad2Deg(std::abs(gap)), theta1_deg, theta2_deg,
                               context.scales.lambda_px, options.theta_m_deg, options.p_weight);
  if (cost < 1.0 && d < best->distance_px) {
    *best = Join{segment, side, d, theta_shift};
  }
}

// The nearest join that Eq. 3 accepts for a chain covering `coverage` rad with ends back and
// front: closing the ring, or an unused segment after the back end or before the front end
// (an overlap up to max_overlap_deg allowed, the whole at most one turn plus that).
Join FindBestJoin(const JoinContext& context, const std::vector<Segment>& segments,
                  const std::vector<int>& order, double coverage, const End& back,
                  const End& front) {
  Join best;
  // Closing join: from the back end to the front end one turn later.
  {
    End front_next_turn = front;
    front_next_turn.theta += kTwoPi;
    ConsiderJoin(context, -1, 0, back, front_next_turn, kTwoPi - coverage, 0.0, true, &best);
  }
  const double overlap = context.max_overlap_rad;
  for (int k : order) {
    const Segment& s = segments[k];
    if (s.used) continue;
    const double segment_coverage = s.samples.back().theta - s.samples.front().theta;
    {  // After the back end.
      const End& p2 = s.front;
      const double gap = WrapPi(p2.theta - back.theta);
      if (gap >= -overlap && coverage + gap + segment_coverage <= kTwoPi + overlap) {
        ConsiderJoin(context, k, 0, back, p2, gap, back.theta + gap - p2.theta, true, &best);
      }
    }
    {  // Before the front end.
      const End& p2 = s.back;
      const double gap = WrapPi(front.theta - p2.theta);
      if (gap >= -overlap && coverage + gap + segment_coverage <= kTwoPi + overlap) {
        ConsiderJoin(context, k, 1, front, p2, gap, front.theta - gap - p2.theta, false, &best);
      }
    }
  }
  return best;
}

// Joins a segment to the chain (shifted by the join's turns, its samples that overlap the
// chain dropped) through a smooth bridge over the gap; nothing when it lies wholly inside.
void JoinSegment(const JoinContext& context, const Segment& segment, const Join& join,
                 const End& back, const End& front, PolarChain* chain) {
  PolarChain add = segment.samples;
  for (Polar& sample : add) sample.theta += join.theta_shift;
  const double window = context.scales.tangent_window_px;
  if (join.side == 0) {
    std::erase_if(add, [&](const Polar& sample) { return sample.theta <= chain->back().theta; });
    if (add.empty()) return;
    const End add_front = EndOf(add, false, window, context.o);
    Bridge(back, add_front, add_front.theta, chain);
    chain->insert(chain->end(), add.begin(), add.end());
  } else {
    std::erase_if(add, [&](const Polar& sample) { return sample.theta >= chain->front().theta; });
    if (add.empty()) return;
    const End add_back = EndOf(add, true, window, context.o);
    PolarChain joined = std::move(add);
    Bridge(add_back, front, front.theta, &joined);
    joined.insert(joined.end(), chain->begin(), chain->end());
    *chain = std::move(joined);
  }
}

struct Chain {
  PolarChain samples;
  bool closed = false;
  double mean_r_px = 0.0;  // of the output contour (filled in step 5)
};

// Step 4 for one seed segment: joins (Eq. 3) at either end until the chain closes into a ring
// or no candidate passes. Marks the segments it takes as used.
Chain GrowChain(const JoinContext& context, int seed, const std::vector<int>& order,
                std::vector<Segment>* segments, ContourSummary* sum) {
  Chain chain;
  chain.samples = (*segments)[seed].samples;
  PolarChain& samples = chain.samples;
  const double window = context.scales.tangent_window_px;
  while (true) {
    const double coverage = samples.back().theta - samples.front().theta;
    const double bin = 1.5 / std::max(1.0, samples.back().r);
    if (coverage >= kTwoPi - bin) {
      chain.closed = true;
      return chain;
    }
    const End back = EndOf(samples, true, window, context.o);
    const End front = EndOf(samples, false, window, context.o);
    const Join join = FindBestJoin(context, *segments, order, coverage, back, front);
    if (join.segment == -2) return chain;
    ++sum->joins;
    if (join.segment == -1) {
      End front_next_turn = front;
      front_next_turn.theta += kTwoPi;
      Bridge(back, front_next_turn, front_next_turn.theta, &samples);
      chain.closed = true;
      return chain;
    }
    Segment& segment = (*segments)[join.segment];
    segment.used = true;
    JoinSegment(context, segment, join, back, front, &samples);
  }
}

// Step 5 for one kept chain: the Cartesian contour resampled at resample_step_px; a ring starts
// at azimuth 0 of [0, 2 pi), so its order is by plain azimuth. Sets chain->mean_r_px.
FoldContour2d ToContour(const ContourOptions& options, const Eigen::Vector2d& o, Chain* chain) {
  FoldContour2d contour;
  contour.closed = chain->closed;
  if (chain->closed) {
    for (Polar& sample : chain->samples) {
      sample.theta = std::fmod(sample.theta, kTwoPi);
      if (sample.theta < 0) sample.theta += kTwoPi;
    }
    std::stable_sort(chain->samples.begin(), chain->samples.end(),
                     [](const Polar& a, const Polar& b) { return a.theta < b.theta; });
  }
  contour.points_px = Resample(chain->samples, chain->closed, options.resample_step_px, o);
  double radius_sum = 0.0;
  for (const Eigen::Vector2d& p : contour.points_px) radius_sum += (p - o).norm();
  chain->mean_r_px = radius_sum / std::max<size_t>(1, contour.points_px.size());
  return contour;
}

// Step 4 over all segments, nearest o first, and the chains kept (step 5): closed, or partial
// with min_partial_coverage_deg and a smooth radius profile (max_partial_roughness).
std::vector<Chain> GroupSegments(const JoinContext& context, std::vector<Segment>* segments,
                                 ContourSummary* sum) {
  const ContourOptions& options = *context.options;
  std::vector<int> order(segments->size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return (*segments)[a].min_r < (*segments)[b].min_r; });
  std::vector<Chain> kept;
  for (int seed : order) {
    if ((*segments)[seed].used) continue;
    (*segments)[seed].used = true;
    ++sum->chains;
    Chain chain = GrowChain(context, seed, order, segments, sum);
    const PolarChain& samples = chain.samples;
    const double coverage_deg = Rad2Deg(samples.back().theta - samples.front().theta);
    if (!chain.closed && coverage_deg < options.min_partial_coverage_deg) continue;
    if (samples.size() < 3) continue;
    if (!chain.closed && options.max_partial_roughness > 0.0 &&
        RadialRoughness(samples) > options.max_partial_roughness) {
      continue;
    }
    kept.push_back(std::move(chain));
  }
  return kept;
}

}  // namespace

absl::StatusOr<std::vector<FoldContour2d>> ExtractFoldContours(const cv::Mat& gray,
                                                               const cv::Mat& valid_mask,
                                                               const Lumen& lumen,
                                                               const ContourOptions& options) {
  return ExtractFoldContours(gray, valid_mask, lumen, options, nullptr);
}

absl::StatusOr<std::vector<FoldContour2d>> ExtractFoldContours(const cv::Mat& gray,
                                                               const cv::Mat& valid_mask,
                                                               const Lumen& lumen,
                                                               const ContourOptions& options,
                                                               ContourSummary* summary) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (gray.empty() || gray.type() != CV_8UC1) {
    return absl::InvalidArgumentError("ExtractFoldContours needs a non-empty CV_8UC1 image");
  }
  if (!valid_mask.empty() && (valid_mask.type() != CV_8UC1 || valid_mask.size() != gray.size())) {
    return absl::InvalidArgumentError(
        "ExtractFoldContours: valid_mask must be empty or CV_8UC1 of the image's size");
  }
  ContourSummary local_summary;
  ContourSummary& sum = summary != nullptr ? *summary : local_summary;
  sum = ContourSummary();
  if (!lumen.found || !lumen.centre_px.allFinite()) return std::vector<FoldContour2d>();
  const int side = std::max(gray.cols, gray.rows);
  if (options.working_max_side_px > 0 && side > options.working_max_side_px) {
    // Steps 1-7 on the area-downsampled image (a working pixel is valid only where all of its
    // input pixels are), the contours mapped back to input pixel centres.
    const double factor = static_cast<double>(options.working_max_side_px) / side;
    const cv::Size working(std::max(1, static_cast<int>(std::lround(gray.cols * factor))),
                           std::max(1, static_cast<int>(std::lround(gray.rows * factor))));
    const double sx = static_cast<double>(gray.cols) / working.width;
    const double sy = static_cast<double>(gray.rows) / working.height;
    cv::Mat small_gray, small_mask;
    cv::resize(gray, small_gray, working, 0, 0, cv::INTER_AREA);
    if (!valid_mask.empty()) {
      cv::resize(valid_mask, small_mask, working, 0, 0, cv::INTER_AREA);
      cv::compare(small_mask, 255, small_mask, cv::CMP_GE);
    }
    Lumen small_lumen = lumen;
    small_lumen.centre_px = {(lumen.centre_px.x() + 0.5) / sx - 0.5, (lumen.centre_px.y() + 0.5) / sy - 0.5};
    ContourOptions small_options = options;
    small_options.working_max_side_px = 0;
    small_options.resample_step_px = options.resample_step_px / std::max(sx, sy);
    auto contours = ExtractFoldContours(small_gray, small_mask, small_lumen, small_options, &sum);
    if (!contours.ok()) return contours;
    for (auto& c : *contours)
      for (auto& p : c.points_px) p = {(p.x() + 0.5) * sx - 0.5, (p.y() + 0.5) * sy - 0.5};
    return contours;
  }
  const Eigen::Vector2d o = lumen.centre_px;
  const ContourScales scales = ResolveScales(options, gray.size());
  const EdgeArea area = MakeEdgeArea(valid_mask, scales.margin_px, gray.size());

  // 1. Edges, 2. ridge polarity and orientation.
  cv::Mat smooth, edges, dx, dy;
  if (!FindEdges(gray, area, options, scales.sigma_px, &smooth, &edges, &dx, &dy, &sum)) {
    return std::vector<FoldContour2d>();
  }
  std::vector<FoldContour2d> level_rings;
  if (options.level_set_rings) {
    level_rings = LevelSetRings(smooth, dx, dy, area, o, options, sum.canny_low);
    sum.level_rings = static_cast<int>(level_rings.size());
  }
  cv::Mat kept;
  const std::vector<cv::Point> kept_px =
      KeepRidgeEdges(edges, dx, dy, area, o, options, &kept, &sum);
  if (kept_px.empty() && level_rings.empty()) return std::vector<FoldContour2d>();

  // 3. Segments in polar coordinates around o.
  std::vector<Segment> segments;
  for (const auto& component : EdgeComponents(kept_px, scales.min_edge_length_px, &kept)) {
    if (component.size() < 2) continue;
    segments.push_back(MakeSegment(component, o));
    segments.back().front = EndOf(segments.back().samples, false, scales.tangent_window_px, o);
    segments.back().back = EndOf(segments.back().samples, true, scales.tangent_window_px, o);
  }
  sum.segments = static_cast<int>(segments.size());

  // 4. Grouping (Eq. 3), 5. output sorted by mean distance to o, innermost first.
  const JoinContext context{o, &options, scales, Deg2Rad(options.max_overlap_deg)};
  std::vector<Chain> chains = GroupSegments(context, &segments, &sum);
  std::vector<FoldContour2d> contours;
  for (Chain& chain : chains) contours.push_back(ToContour(options, o, &chain));
  // 6. The level-set rings where no closed chain follows the same edge; they replace the
  // partial chains that follow them.
  if (!level_rings.empty()) {
    std::vector<FoldContour2d> closed_chains;
    for (const FoldContour2d& c : contours)
      if (c.closed) closed_chains.push_back(c);
    level_rings =
        WithoutDuplicatesOf(closed_chains, std::move(level_rings), o, options.level_duplicate_px);
    contours = WithoutDuplicatesOf(level_rings, std::move(contours), o, options.level_duplicate_px);
    for (FoldContour2d& ring : level_rings) contours.push_back(std::move(ring));
  }
  // 7. Without the partials that double a ring's edge.
  contours = WithoutDoubledEdges(std::move(contours), smooth, o, options);
  std::vector<double> mean_r(contours.size(), 0.0);
  for (size_t i = 0; i < contours.size(); ++i) {
    for (const Eigen::Vector2d& p : contours[i].points_px) mean_r[i] += (p - o).norm();
    mean_r[i] /= std::max<size_t>(1, contours[i].points_px.size());
  }
  std::vector<int> by_radius(contours.size());
  std::iota(by_radius.begin(), by_radius.end(), 0);
  std::stable_sort(by_radius.begin(), by_radius.end(),
                   [&](int a, int b) { return mean_r[a] < mean_r[b]; });
  std::vector<FoldContour2d> sorted;
  sorted.reserve(contours.size());
  for (int i : by_radius) sorted.push_back(std::move(contours[i]));
  return sorted;
}

}  // namespace haustra
