#include "core/pipeline/contours.h"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <opencv2/imgproc.hpp>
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
  std::vector<FoldContour2d> result;
  if (!lumen.found || !lumen.centre_px.allFinite()) return result;
  const Eigen::Vector2d o = lumen.centre_px;

  const int min_side = std::min(gray.cols, gray.rows);
  const double sigma =
      options.gaussian_sigma_px > 0.0 ? options.gaussian_sigma_px : std::max(1.0, min_side / 240.0);
  const double min_len = options.min_edge_length_px > 0.0 ? options.min_edge_length_px
                                                          : std::max(6.0, min_side / 32.0);
  const double lambda = options.lambda_px > 0.0 ? options.lambda_px : min_side / 10.0;
  const double window =
      options.tangent_window_px > 0.0 ? options.tangent_window_px : std::max(5.0, lambda / 3.0);
  const double margin = options.mask_margin_px > 0.0 ? options.mask_margin_px : 2.0 * sigma + 2.0;
  const int margin_i = static_cast<int>(std::ceil(margin));
  const double chord_min_px = 1.5 * sigma + 2.0;

  // Valid area shrunk by the margin.
  cv::Mat valid;
  if (!valid_mask.empty() && cv::countNonZero(valid_mask) != static_cast<int>(valid_mask.total())) {
    cv::compare(valid_mask, 0, valid, cv::CMP_NE);
    cv::erode(
        valid, valid,
        cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * margin_i + 1, 2 * margin_i + 1)),
        cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, 0);
  }
  auto is_valid = [&](int x, int y) {
    if (x < margin_i || y < margin_i || x >= gray.cols - margin_i || y >= gray.rows - margin_i) {
      return false;
    }
    return valid.empty() || valid.at<uint8_t>(y, x) != 0;
  };

  // 1. Canny with thresholds from the gradient statistics.
  cv::Mat source;  // never a header of gray: cv::LUT would write into the caller's image
  if (options.log_offset_gray <= 0.0) {
    source = gray;
  } else {
    cv::Mat lut(1, 256, CV_8UC1);
    const double k = options.log_offset_gray, scale = 255.0 / std::log1p(255.0 / k);
    for (int g = 0; g < 256; ++g) {
      lut.at<uint8_t>(g) = cv::saturate_cast<uint8_t>(scale * std::log1p(g / k));
    }
    cv::LUT(gray, lut, source);
  }
  cv::Mat smooth, dx, dy;
  cv::GaussianBlur(source, smooth, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
  cv::Sobel(smooth, dx, CV_16S, 1, 0, 3, 1, 0, cv::BORDER_REPLICATE);
  cv::Sobel(smooth, dy, CV_16S, 0, 1, 3, 1, 0, cv::BORDER_REPLICATE);
  double high = options.canny_high, low = options.canny_low;
  if (high <= 0.0) {
    constexpr int kBins = 2048;
    std::vector<int> hist(kBins, 0);
    int total = 0;
    for (int y = margin_i; y < gray.rows - margin_i; y += 2) {
      const int16_t* gx = dx.ptr<int16_t>(y);
      const int16_t* gy = dy.ptr<int16_t>(y);
      for (int x = margin_i; x < gray.cols - margin_i; x += 2) {
        if (!valid.empty() && !valid.at<uint8_t>(y, x)) continue;
        const int m = std::min(kBins - 1, std::abs(gx[x]) + std::abs(gy[x]));
        ++hist[m];
        ++total;
      }
    }
    if (total == 0) return result;
    const int target = static_cast<int>(std::ceil(options.canny_high_quantile * total));
    int acc = 0, q = 0;
    for (; q < kBins; ++q) {
      acc += hist[q];
      if (acc >= target) break;
    }
    const double floor = 8.0 * options.canny_min_step_gray / (std::sqrt(2.0 * kPi) * sigma);
    high = std::max(static_cast<double>(q), floor);
    low = options.canny_low_ratio * high;
  }
  sum.canny_low = low;
  sum.canny_high = high;
  cv::Mat edges;
  cv::Canny(dx, dy, edges, low, high, false);

  // 2. Polarity and orientation filter.
  const double cos_max = std::cos(Deg2Rad(options.max_edge_radial_angle_deg));
  cv::Mat kept(gray.size(), CV_8UC1, cv::Scalar(0));
  std::vector<cv::Point> kept_px;
  for (int y = 0; y < edges.rows; ++y) {
    const uint8_t* e = edges.ptr<uint8_t>(y);
    const int16_t* gx = dx.ptr<int16_t>(y);
    const int16_t* gy = dy.ptr<int16_t>(y);
    uint8_t* k = kept.ptr<uint8_t>(y);
    for (int x = 0; x < edges.cols; ++x) {
      if (!e[x] || !is_valid(x, y)) continue;
      ++sum.edge_pixels;
      const double rx = x - o.x(), ry = y - o.y();
      const double rn = std::hypot(rx, ry);
      if (rn < options.min_radius_px) continue;
      const double gn = std::hypot(static_cast<double>(gx[x]), static_cast<double>(gy[x]));
      if (gn <= 0.0) continue;
      const double c = (gx[x] * rx + gy[x] * ry) / (gn * rn);
      if (options.ridge_polarity_only ? c < cos_max : std::abs(c) < cos_max) continue;
      k[x] = 255;
      kept_px.emplace_back(x, y);
    }
  }
  sum.kept_pixels = static_cast<int>(kept_px.size());
  if (kept_px.empty()) return result;

  // 3. Segments.
  // Canny's non-maximum suppression leaves 1 px breaks in noisy edges: two kept pixels are in
  // the same component when they are at most 2 px apart (Chebyshev), i.e. 8-connected after a
  // one-pixel dilation. Flood fill over the (sparse) kept pixels, clearing them as visited.
  std::vector<std::vector<cv::Point>> comp;
  {
    std::vector<cv::Point> stack;
    for (const cv::Point& p0 : kept_px) {
      if (!kept.at<uint8_t>(p0)) continue;
      kept.at<uint8_t>(p0) = 0;
      std::vector<cv::Point> c;
      stack.assign(1, p0);
      while (!stack.empty()) {
        const cv::Point p = stack.back();
        stack.pop_back();
        c.push_back(p);
        const int y0 = std::max(0, p.y - 2), y1 = std::min(kept.rows - 1, p.y + 2);
        const int x0 = std::max(0, p.x - 2), x1 = std::min(kept.cols - 1, p.x + 2);
        for (int y = y0; y <= y1; ++y) {
          uint8_t* row = kept.ptr<uint8_t>(y);
          for (int x = x0; x <= x1; ++x) {
            if (row[x]) {
              row[x] = 0;
              stack.emplace_back(x, y);
            }
          }
        }
      }
      if (static_cast<double>(c.size()) >= min_len) comp.push_back(std::move(c));
    }
  }
  std::vector<Segment> segs;
  for (const auto& c : comp) {
    if (c.size() < 2) continue;
    segs.push_back(MakeSegment(c, o));
    segs.back().front = EndOf(segs.back().samples, false, window, o);
    segs.back().back = EndOf(segs.back().samples, true, window, o);
  }
  sum.segments = static_cast<int>(segs.size());

  // 4. Grouping by Eq. 3.
  std::vector<int> order(segs.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return segs[a].min_r < segs[b].min_r; });
  const double overlap = Deg2Rad(options.max_overlap_deg);
  struct Found {
    PolarChain chain;
    bool closed;
    double mean_r;
  };
  std::vector<Found> found;
  for (int seed : order) {
    if (segs[seed].used) continue;
    segs[seed].used = true;
    ++sum.chains;
    PolarChain chain = segs[seed].samples;
    bool closed = false;
    while (true) {
      const double coverage = chain.back().theta - chain.front().theta;
      const double bin = 1.5 / std::max(1.0, chain.back().r);
      if (coverage >= kTwoPi - bin) {
        closed = true;
        break;
      }
      const End back = EndOf(chain, true, window, o);
      const End front = EndOf(chain, false, window, o);
      // Candidates: -1 = close the ring; otherwise (segment, side) with side 0 = after back.
      int best_seg = -2, best_side = 0;
      double best_d = std::numeric_limits<double>::max();
      double best_shift = 0.0;
      auto consider = [&](int k, int side, const End& p1, const End& p2, double gap, double shift,
                          bool forward) {
        const Eigen::Vector2d chord = p2.point - p1.point;
        const double d = chord.norm();
        double th1 = 0.0, th2 = 0.0;
        // Below a few px the chord's direction is pixel noise: only the gap and d count.
        if (d > chord_min_px) {
          const Eigen::Vector2d t1 = forward ? p1.tangent : Eigen::Vector2d(-p1.tangent);
          const Eigen::Vector2d t2 = forward ? p2.tangent : Eigen::Vector2d(-p2.tangent);
          th1 = AngleBetweenDeg(t1, chord);
          th2 = AngleBetweenDeg(t2, chord);
        }
        if (options.max_join_radius_dev > 0.0) {
          const double dth = forward ? gap : -gap;  // theta(p2) - theta(p1)
          const double dev = std::min({std::abs(p2.r - p1.r),
                                       std::abs(p2.r - (p1.r + p1.slope * dth)),
                                       std::abs(p1.r - (p2.r - p2.slope * dth))});
          if (dev > options.max_join_radius_dev * std::max(p1.r, p2.r) + chord_min_px) return;
        }
        const double cost = JoinCost(d, Rad2Deg(std::abs(gap)), th1, th2, lambda,
                                     options.theta_m_deg, options.p_weight);
        if (cost < 1.0 && d < best_d) {
          best_d = d;
          best_seg = k;
          best_side = side;
          best_shift = shift;
        }
      };
      // Closing join: from the back end to the front end one turn later.
      {
        End f = front;
        f.theta += kTwoPi;
        consider(-1, 0, back, f, kTwoPi - coverage, 0.0, true);
      }
      for (int k : order) {
        const Segment& s = segs[k];
        if (s.used) continue;
        const double seg_cov = s.samples.back().theta - s.samples.front().theta;
        // After the back end.
        {
          const End& p2 = s.front;
          const double gap = WrapPi(p2.theta - back.theta);
          if (gap >= -overlap && coverage + gap + seg_cov <= kTwoPi + overlap) {
            const double shift = back.theta + gap - p2.theta;
            consider(k, 0, back, p2, gap, shift, true);
          }
        }
        // Before the front end.
        {
          const End& p2 = s.back;
          const double gap = WrapPi(front.theta - p2.theta);
          if (gap >= -overlap && coverage + gap + seg_cov <= kTwoPi + overlap) {
            const double shift = front.theta - gap - p2.theta;
            consider(k, 1, front, p2, gap, shift, false);
          }
        }
      }
      if (best_seg == -2) break;
      ++sum.joins;
      if (best_seg == -1) {
        End f = front;
        f.theta += kTwoPi;
        Bridge(back, f, f.theta, &chain);
        closed = true;
        break;
      }
      Segment& s = segs[best_seg];
      s.used = true;
      PolarChain add = s.samples;
      for (Polar& q : add) q.theta += best_shift;
      if (best_side == 0) {
        std::erase_if(add, [&](const Polar& q) { return q.theta <= chain.back().theta; });
        if (add.empty()) continue;
        End a = EndOf(add, false, window, o);
        Bridge(back, a, a.theta, &chain);
        chain.insert(chain.end(), add.begin(), add.end());
      } else {
        std::erase_if(add, [&](const Polar& q) { return q.theta >= chain.front().theta; });
        if (add.empty()) continue;
        End a = EndOf(add, true, window, o);
        PolarChain joined = std::move(add);
        Bridge(a, front, front.theta, &joined);
        joined.insert(joined.end(), chain.begin(), chain.end());
        chain = std::move(joined);
      }
    }
    const double coverage_deg = Rad2Deg(chain.back().theta - chain.front().theta);
    if (!closed && coverage_deg < options.min_partial_coverage_deg) continue;
    if (chain.size() < 3) continue;
    if (!closed && options.max_partial_roughness > 0.0 &&
        RadialRoughness(chain) > options.max_partial_roughness) {
      continue;
    }
    double mean_r = 0.0;
    for (const Polar& q : chain) mean_r += q.r;
    found.push_back({std::move(chain), closed, mean_r});
  }

  // 5. Output: resampled, sorted by mean distance to o.
  for (Found& f : found) {
    FoldContour2d c;
    c.closed = f.closed;
    // Start at azimuth 0 of [0, 2 pi) for a ring, so the order is by plain azimuth.
    if (f.closed) {
      for (Polar& q : f.chain) {
        q.theta = std::fmod(q.theta, kTwoPi);
        if (q.theta < 0) q.theta += kTwoPi;
      }
      std::stable_sort(f.chain.begin(), f.chain.end(),
                       [](const Polar& a, const Polar& b) { return a.theta < b.theta; });
    }
    c.points_px = Resample(f.chain, f.closed, options.resample_step_px, o);
    double mr = 0.0;
    for (const Eigen::Vector2d& p : c.points_px) mr += (p - o).norm();
    f.mean_r = mr / std::max<size_t>(1, c.points_px.size());
    result.push_back(std::move(c));
  }
  std::vector<int> idx(result.size());
  std::iota(idx.begin(), idx.end(), 0);
  std::stable_sort(idx.begin(), idx.end(),
                   [&](int a, int b) { return found[a].mean_r < found[b].mean_r; });
  std::vector<FoldContour2d> sorted;
  sorted.reserve(result.size());
  for (int i : idx) sorted.push_back(std::move(result[i]));
  return sorted;
}

}  // namespace haustra
