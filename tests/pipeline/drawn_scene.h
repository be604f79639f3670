// Drawn colon-like frames with known geometry for the image stages' tests (lumen_test,
// contours_test): a dark lumen, fold rings as bright ridges against dark shadow bands, noise, a
// specular highlight and the fisheye's black corners.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

namespace haustra::drawn {

inline constexpr double kPi = 3.14159265358979323846;

// A fold ring drawn around the scene centre: radius(phi) = radius + amp sin(lobes phi + phase),
// with an optional missing sector [gap_start, gap_start + gap] (deg, image azimuth).
struct Ring {
  double radius_px;
  double amp_px = 0.0;
  int lobes = 3;
  double phase = 0.0;
  double gap_start_deg = 0.0;
  double gap_deg = 0.0;

  double RadiusAt(double phi) const { return radius_px + amp_px * std::sin(lobes * phi + phase); }
  bool InGap(double phi) const {
    if (gap_deg <= 0.0) return false;
    double a = phi * 180.0 / kPi - gap_start_deg;
    a = std::fmod(a, 360.0);
    if (a < 0) a += 360.0;
    return a < gap_deg;
  }
};

struct Scene {
  int width = 320;
  int height = 320;
  Eigen::Vector2d centre_px{170.0, 152.0};
  double lumen_radius_px = 18.0;
  std::vector<Ring> rings;
  double noise_gray = 4.0;
  bool specular = true;
  bool fisheye_mask = true;
  uint64_t seed = 7;
};

// Draws a colon-like frame: dark lumen at centre_px, brightness rising away from it, each fold
// a bright ridge just outside its radius against a dark shadow band just inside (toward the
// lumen), blur, Gaussian noise, a saturated specular blob, black corners outside the image
// circle. The ridge edge of a fold lies at Ring::RadiusAt.
inline cv::Mat DrawScene(const Scene& s, cv::Mat* mask) {
  const double unit = std::min(s.width, s.height) / 320.0;
  const double ridge_w = 7.0 * unit, shadow_w = 9.0 * unit, falloff = 80.0 * unit;
  cv::Mat img(s.height, s.width, CV_32F);
  for (int y = 0; y < s.height; ++y) {
    for (int x = 0; x < s.width; ++x) {
      const double dx = x - s.centre_px.x(), dy = y - s.centre_px.y();
      const double r = std::hypot(dx, dy), phi = std::atan2(dy, dx);
      double v = 14.0 + 190.0 * (1.0 - std::exp(-std::max(0.0, r - s.lumen_radius_px) / falloff));
      for (const Ring& ring : s.rings) {
        if (ring.InGap(phi)) continue;
        const double rr = ring.RadiusAt(phi);
        if (r >= rr && r < rr + ridge_w) v *= 1.35;
        if (r < rr && r >= rr - shadow_w) v *= 0.45;
      }
      img.at<float>(y, x) = static_cast<float>(v);
    }
  }
  cv::GaussianBlur(img, img, cv::Size(0, 0), 1.0 * unit);
  if (s.specular) {
    const cv::Point c(static_cast<int>(s.centre_px.x() + 55 * unit),
                      static_cast<int>(s.centre_px.y() - 40 * unit));
    cv::ellipse(img, c, cv::Size(static_cast<int>(7 * unit), static_cast<int>(4 * unit)), 30, 0,
                360, cv::Scalar(255), cv::FILLED);
  }
  cv::RNG rng(s.seed);
  cv::Mat noise(img.size(), CV_32F);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, s.noise_gray);
  img += noise;
  cv::Mat out;
  img.convertTo(out, CV_8U);
  cv::Mat m(img.size(), CV_8UC1, cv::Scalar(255));
  if (s.fisheye_mask) {
    m.setTo(0);
    cv::circle(m, cv::Point(s.width / 2, s.height / 2),
               static_cast<int>(0.52 * std::min(s.width, s.height)), cv::Scalar(255), cv::FILLED);
    out.setTo(0, m == 0);
  }
  if (mask != nullptr) *mask = m;
  return out;
}

inline Scene DefaultScene(int width, int height) {
  Scene s;
  s.width = width;
  s.height = height;
  const double unit = std::min(width, height) / 320.0;
  s.centre_px = Eigen::Vector2d(width / 2.0 + 10 * unit, height / 2.0 - 8 * unit);
  s.lumen_radius_px = 18 * unit;
  // Ring 1 and 2: small gaps (to be bridged); ring 3: a 120 deg missing sector (partial).
  s.rings = {
      Ring{36 * unit, 1.5 * unit, 3, 0.3, 200, 20}, Ring{64 * unit, 3.0 * unit, 4, 1.0, 30, 25},
      Ring{96 * unit, 3.0 * unit, 3, 2.0, 100, 120}, Ring{128 * unit, 2.0 * unit, 5, 0.5, 0, 0}};
  return s;
}

}  // namespace haustra::drawn
