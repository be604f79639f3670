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

TEST(NormaliseShadingTest, RemovesASmoothGain) {
  // The same texture under a smooth light falloff (x 0.3 .. x 1) and without: the normalised
  // images agree to a few gray levels, while the raw ones differ by up to 70 %.
  cv::Mat noise(80, 80, CV_8UC1);
  cv::RNG rng(3);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::Mat tex;
  cv::resize(noise, tex, {320, 320}, 0, 0, cv::INTER_CUBIC);
  cv::GaussianBlur(tex, tex, {0, 0}, 1.5);
  cv::Mat lit(tex.size(), CV_8UC1);
  for (int y = 0; y < tex.rows; ++y)
    for (int x = 0; x < tex.cols; ++x) {
      const double r2 = (std::pow(x - 160.0, 2) + std::pow(y - 160.0, 2)) / (2 * 160.0 * 160.0);
      lit.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(tex.at<uint8_t>(y, x) * (1.0 - 0.7 * r2));
    }
  const cv::Mat a = NormaliseShading(tex, 0.05), b = NormaliseShading(lit, 0.05);
  ASSERT_EQ(a.type(), CV_8UC1);
  const cv::Rect inner(40, 40, 240, 240);
  cv::Mat diff;
  cv::absdiff(a(inner), b(inner), diff);
  EXPECT_LT(cv::mean(diff)[0], 4.0);
  cv::absdiff(tex(inner), lit(inner), diff);
  EXPECT_GT(cv::mean(diff)[0], 10.0);
  // 0 = the image itself.
  EXPECT_EQ(NormaliseShading(tex, 0.0).data, tex.data);
}

}  // namespace
}  // namespace haustra
