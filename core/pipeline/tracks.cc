#include "core/pipeline/tracks.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

namespace haustra {

cv::Mat NormaliseShading(const cv::Mat& gray, double sigma_fraction) {
  if (!(sigma_fraction > 0.0) || gray.empty()) return gray;
  const double sigma = sigma_fraction * std::min(gray.cols, gray.rows);
  cv::Mat f, mean, out;
  gray.convertTo(f, CV_32F, 1.0, 1.0);
  const int factor = std::max(1, static_cast<int>(sigma / 6.0));
  if (factor > 1) {
    cv::Mat small;
    cv::resize(f, small, cv::Size((f.cols + factor - 1) / factor, (f.rows + factor - 1) / factor), 0, 0,
               cv::INTER_AREA);
    cv::GaussianBlur(small, small, cv::Size(), sigma / factor);
    cv::resize(small, mean, f.size(), 0, 0, cv::INTER_LINEAR);
  } else {
    cv::GaussianBlur(f, mean, cv::Size(), sigma);
  }
  cv::divide(f, mean, f);
  f.convertTo(out, CV_8U, 128.0, 0.0);
  return out;
}

absl::Status TrackOptions::Validate() const {
  if (max_features < 5) return absl::InvalidArgumentError("max_features must be >= 5");
  if (!(quality_level > 0.0 && quality_level < 1.0)) return absl::InvalidArgumentError("quality_level must be in (0, 1)");
  if (!(min_distance_fraction >= 0.0)) return absl::InvalidArgumentError("min_distance_fraction must be >= 0");
  if (!(border_fraction >= 0.0)) return absl::InvalidArgumentError("border_fraction must be >= 0");
  if (!(window_fraction > 0.0)) return absl::InvalidArgumentError("window_fraction must be > 0");
  if (pyramid_levels < 0) return absl::InvalidArgumentError("pyramid_levels must be >= 0");
  if (!(max_forward_backward_px > 0.0)) return absl::InvalidArgumentError("max_forward_backward_px must be > 0");
  return absl::OkStatus();
}

cv::Mat FeatureTracks::TrackingImage(const cv::Mat& gray) const {
  return NormaliseShading(gray, options_.shading_sigma_fraction);
}

void FeatureTracks::Reset(const cv::Mat& gray_in, const cv::Mat& valid_mask) {
  const cv::Mat gray = TrackingImage(gray_in);
  const int min_side = std::min(gray.cols, gray.rows);
  const int border = static_cast<int>(std::lround(options_.border_fraction * min_side));
  if (mask_.size() != valid_mask.size()) {
    // The valid image shrunk by the border, once per session.
    if (border > 0) {
      cv::erode(valid_mask, mask_, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * border + 1, 2 * border + 1)));
    } else {
      mask_ = valid_mask.clone();
    }
  }
  cv::Mat mask = mask_;
  if (options_.saturation_level < 256) {
    cv::Mat bright;
    cv::threshold(gray_in, bright, options_.saturation_level - 1, 255, cv::THRESH_BINARY);
    if (cv::countNonZero(bright) > 0) {
      const int grow = std::max(2, border);
      cv::dilate(bright, bright, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * grow + 1, 2 * grow + 1)));
      mask = mask_.clone();
      mask.setTo(0, bright);
    }
  }
  std::vector<cv::Point2f> corners;
  cv::goodFeaturesToTrack(gray, corners, options_.max_features, options_.quality_level,
                          std::max(1.0, options_.min_distance_fraction * min_side), mask);
  reference_px_ = corners;
  current_px_ = corners;
  previous_gray_ = gray.clone();
  reference_gray_ = previous_gray_;
}

void FeatureTracks::Track(const cv::Mat& gray_in) {
  const cv::Mat gray = TrackingImage(gray_in);
  if (current_px_.empty() || previous_gray_.empty() || gray.size() != previous_gray_.size()) return;
  const int min_side = std::min(gray.cols, gray.rows);
  const int w = std::max(9, static_cast<int>(std::lround(options_.window_fraction * min_side)) | 1);
  const cv::Size window(w, w);
  const cv::TermCriteria criteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
  std::vector<cv::Point2f> next, back;
  std::vector<uint8_t> status, status_back;
  std::vector<float> err;
  cv::calcOpticalFlowPyrLK(previous_gray_, gray, current_px_, next, status, err, window,
                           options_.pyramid_levels, criteria);
  back = current_px_;  // start of the backward search: the forward start (small steps)
  cv::calcOpticalFlowPyrLK(gray, previous_gray_, next, back, status_back, err, window,
                           options_.pyramid_levels, criteria, cv::OPTFLOW_USE_INITIAL_FLOW);
  const double max_fb2 = options_.max_forward_backward_px * options_.max_forward_backward_px;
  size_t kept = 0;
  for (size_t i = 0; i < next.size(); ++i) {
    if (!status[i] || !status_back[i]) continue;
    const cv::Point2f d = back[i] - current_px_[i];
    if (d.dot(d) > max_fb2) continue;
    const int x = static_cast<int>(std::lround(next[i].x)), y = static_cast<int>(std::lround(next[i].y));
    if (x < 0 || y < 0 || x >= gray.cols || y >= gray.rows || mask_.at<uint8_t>(y, x) == 0) continue;
    reference_px_[kept] = reference_px_[i];
    current_px_[kept] = next[i];
    ++kept;
  }
  reference_px_.resize(kept);
  current_px_.resize(kept);
  if (options_.reference_refine_levels >= 0 && !current_px_.empty()) {
    std::vector<cv::Point2f> refined = current_px_;
    std::vector<uint8_t> ok;
    cv::calcOpticalFlowPyrLK(reference_gray_, gray, reference_px_, refined, ok, err, window,
                             options_.reference_refine_levels, criteria, cv::OPTFLOW_USE_INITIAL_FLOW);
    for (size_t i = 0; i < refined.size(); ++i) {
      const cv::Point2f d = refined[i] - current_px_[i];
      if (ok[i] && d.dot(d) < 4.0) current_px_[i] = refined[i];
    }
  }
  previous_gray_ = gray.clone();
}

void FeatureTracks::Rays(const Camera& camera, Points3d* reference_rays, Points3d* current_rays) const {
  reference_rays->clear();
  current_rays->clear();
  for (size_t i = 0; i < current_px_.size(); ++i) {
    const auto a = camera.Unproject(Eigen::Vector2d(reference_px_[i].x, reference_px_[i].y));
    const auto b = camera.Unproject(Eigen::Vector2d(current_px_[i].x, current_px_[i].y));
    if (!a || !b) continue;
    reference_rays->push_back(*a);
    current_rays->push_back(*b);
  }
}

}  // namespace haustra
