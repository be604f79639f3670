#include "core/pipeline/flow_field.h"

#include <algorithm>

#include <opencv2/imgproc.hpp>

namespace haustra {

Eigen::Vector2d FlowField::At(const Eigen::Vector2d& p) const {
  if (field.empty()) return Eigen::Vector2d::Zero();
  double x = p.x(), y = p.y();
  if (field.cols != input_size.width || field.rows != input_size.height) {
    x = (x + 0.5) * field.cols / input_size.width - 0.5;
    y = (y + 0.5) * field.rows / input_size.height - 0.5;
  }
  x = std::clamp(x, 0.0, field.cols - 1.0);
  y = std::clamp(y, 0.0, field.rows - 1.0);
  const int x0 = std::min(static_cast<int>(x), std::max(0, field.cols - 2));
  const int y0 = std::min(static_cast<int>(y), std::max(0, field.rows - 2));
  const int x1 = std::min(x0 + 1, field.cols - 1), y1 = std::min(y0 + 1, field.rows - 1);
  const double ax = x - x0, ay = y - y0;
  const auto& f00 = field.at<cv::Vec2f>(y0, x0);
  const auto& f01 = field.at<cv::Vec2f>(y0, x1);
  const auto& f10 = field.at<cv::Vec2f>(y1, x0);
  const auto& f11 = field.at<cv::Vec2f>(y1, x1);
  Eigen::Vector2d out;
  for (int c = 0; c < 2; ++c)
    out[c] = (1 - ay) * ((1 - ax) * f00[c] + ax * f01[c]) + ay * ((1 - ax) * f10[c] + ax * f11[c]);
  return out;
}

cv::Mat FlowField::AtInputResolution() const {
  if (field.empty() || field.size() == input_size) return field;
  cv::Mat full;
  cv::resize(field, full, input_size, 0, 0, cv::INTER_LINEAR);
  return full;
}

}  // namespace haustra
