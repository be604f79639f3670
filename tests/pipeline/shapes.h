// Synthetic geometry for the geometric stages' tests (depth_test, flow_test, registry_test):
// contour points on a circle, a constant flow field.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <vector>

namespace haustra::shapes {

inline constexpr double kPi = 3.14159265358979323846;

// Points on a circle of radius r_px around c, about spacing_px apart, from start_rad over
// span_rad (increasing azimuth, image coordinates), at least 8.
inline std::vector<Eigen::Vector2d> Circle(const Eigen::Vector2d& c, double r,
                                           double spacing_px = 2.0, double start_rad = 0.0,
                                           double span_rad = 2 * kPi) {
  std::vector<Eigen::Vector2d> pts;
  const int n = std::max(8, static_cast<int>(span_rad * r / spacing_px));
  for (int i = 0; i < n; ++i) {
    const double a = start_rad + span_rad * i / n;
    pts.emplace_back(c.x() + r * std::cos(a), c.y() + r * std::sin(a));
  }
  return pts;
}

// A CV_32FC2 flow of the given size, (dx, dy) px everywhere.
inline cv::Mat ConstantFlow(cv::Size size, double dx, double dy) {
  return cv::Mat(size, CV_32FC2, cv::Scalar(dx, dy));
}

}  // namespace haustra::shapes
