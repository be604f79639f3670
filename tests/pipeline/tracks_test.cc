// Sparse feature tracks: corners carried frame to frame by pyramidal Lucas-Kanade with a
// forward-backward check, on the shading-normalised image.
#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/pipeline/tracks.h"

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;

// A textured image (blurred noise, as the faint vessels of the mucosa) shifted by a sub-pixel
// amount per frame.
cv::Mat ShiftedTexture(const cv::Mat& base, double dx, double dy) {
  cv::Mat out;
  const cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, dx, 0, 1, dy);
  cv::warpAffine(base, out, m, base.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  return out;
}

TEST(FeatureTracksTest, CarriesCornersAlongAShiftedTextureFrameByFrame) {
  cv::Mat noise(200, 200, CV_8UC1);
  cv::RNG rng(3);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::Mat base;
  cv::GaussianBlur(noise, base, cv::Size(), 2.0);
  cv::normalize(base, base, 30, 220, cv::NORM_MINMAX);
  const cv::Mat mask(base.size(), CV_8UC1, cv::Scalar(255));
  TrackOptions options;
  options.max_features = 100;
  FeatureTracks tracks(options);
  tracks.Reset(base, mask);
  const int detected = tracks.size();
  EXPECT_GT(detected, 50);
  const double step_x = 0.7, step_y = -0.4;  // px per frame
  for (int k = 1; k <= 12; ++k) tracks.Track(ShiftedTexture(base, k * step_x, k * step_y));
  EXPECT_GT(tracks.size(), detected * 8 / 10);  // few lost (those shifted off the border)
  std::vector<double> err;
  for (int i = 0; i < tracks.size(); ++i) {
    const cv::Point2f d = tracks.current_px()[i] - tracks.reference_px()[i];
    err.push_back(std::hypot(d.x - 12 * step_x, d.y - 12 * step_y));
  }
  std::nth_element(err.begin(), err.begin() + err.size() / 2, err.end());
  EXPECT_LT(err[err.size() / 2], 0.1);  // 8.4 px in all, tracked to a tenth of a pixel
  // A frame that is not the texture (the view lost) loses the tracks instead of inventing them.
  tracks.Track(cv::Mat(base.size(), CV_8UC1, cv::Scalar(128)));
  EXPECT_LT(tracks.size(), detected / 2);
}

TEST(FeatureTracksTest, OptionsAreValidated) {
  EXPECT_TRUE(TrackOptions{}.Validate().ok());
  TrackOptions bad;
  bad.max_features = 2;
  EXPECT_FALSE(bad.Validate().ok());
  bad = TrackOptions{};
  bad.max_forward_backward_px = 0.0;
  EXPECT_FALSE(bad.Validate().ok());
}

}  // namespace
}  // namespace haustra
