// Lumen detection (BAM step 1, Eq. 1-2) on drawn images with known geometry and on real frames.
// Its check on rendered phantom frames (the lumen on the tube's far axis) runs with the fold
// contours on the same frames, in contours_test.
#include "core/pipeline/lumen.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "tests/pipeline/drawn_scene.h"
#include "tests/pipeline/real_frames.h"

namespace haustra {
namespace {

using drawn::DefaultScene;
using drawn::DrawScene;
using drawn::kPi;
using drawn::Scene;

TEST(LumenOptions, ValidateRejectsBadValues) {
  EXPECT_TRUE(LumenOptions().Validate().ok());
  auto bad = [](auto mutate) {
    LumenOptions o;
    mutate(o);
    return !o.Validate().ok();
  };
  EXPECT_TRUE(bad([](LumenOptions& o) { o.working_side_px = 8; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.specular_size_fraction = -0.1; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.smoothing_fraction = 0; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.levels = 1; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.max_level_quantile = o.min_level_quantile; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.min_area_fraction = 0.5; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.max_area_fraction = 1.5; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.band_fraction = 0; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.min_solidity = 2; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.min_score = std::nan(""); }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.prior_weight = -1; }));
  EXPECT_TRUE(bad([](LumenOptions& o) { o.prior_sigma_fraction = 0; }));
}

TEST(DetectLumen, RejectsUnusableInput) {
  EXPECT_FALSE(DetectLumen(cv::Mat(), cv::Mat(), LumenOptions()).ok());
  EXPECT_FALSE(
      DetectLumen(cv::Mat(64, 64, CV_8UC3, cv::Scalar(0)), cv::Mat(), LumenOptions()).ok());
  EXPECT_FALSE(DetectLumen(cv::Mat(64, 64, CV_8UC1, cv::Scalar(0)),
                           cv::Mat(32, 32, CV_8UC1, cv::Scalar(255)), LumenOptions())
                   .ok());
  LumenOptions bad;
  bad.levels = 0;
  EXPECT_FALSE(DetectLumen(cv::Mat(64, 64, CV_8UC1, cv::Scalar(0)), cv::Mat(), bad).ok());
}

TEST(DetectLumen, NoLumenInBlackSaturatedUniformNoiseOrWallFrames) {
  cv::Mat mask;
  DrawScene(DefaultScene(320, 320), &mask);
  cv::Mat noise(320, 320, CV_8UC1);
  cv::RNG rng(3);
  rng.fill(noise, cv::RNG::NORMAL, 120, 10);
  cv::Mat wall(320, 320, CV_8UC1);  // facing the wall: a brightness ramp, dark at one side
  for (int y = 0; y < 320; ++y) {
    for (int x = 0; x < 320; ++x) wall.at<uint8_t>(y, x) = static_cast<uint8_t>(30 + 0.6 * x);
  }
  const std::vector<cv::Mat> frames = {cv::Mat(320, 320, CV_8UC1, cv::Scalar(0)),
                                       cv::Mat(320, 320, CV_8UC1, cv::Scalar(255)),
                                       cv::Mat(320, 320, CV_8UC1, cv::Scalar(128)), noise, wall};
  for (size_t i = 0; i < frames.size(); ++i) {
    for (const cv::Mat& m : {cv::Mat(), mask}) {
      auto lumen = DetectLumen(frames[i], m, LumenOptions());
      ASSERT_TRUE(lumen.ok()) << lumen.status();
      EXPECT_FALSE(lumen->found) << "frame " << i << " at " << lumen->centre_px.transpose();
    }
  }
}

class LumenOnDrawnScene : public ::testing::TestWithParam<cv::Size> {};

TEST_P(LumenOnDrawnScene, LumenCentreFound) {
  const Scene s = DefaultScene(GetParam().width, GetParam().height);
  cv::Mat mask;
  const cv::Mat img = DrawScene(s, &mask);
  LumenSummary summary;
  auto lumen = DetectLumen(img, mask, LumenOptions(), nullptr, &summary);
  ASSERT_TRUE(lumen.ok()) << lumen.status();
  ASSERT_TRUE(lumen->found);
  const double unit = std::min(s.width, s.height) / 320.0;
  EXPECT_LT((lumen->centre_px - s.centre_px).norm(), 3.0 * unit) << lumen->centre_px.transpose();
  EXPECT_LT(lumen->mean_gray, 40.0);
  // The dark region is the lumen proper out to the first fold's crest.
  const double r_eq = std::sqrt(lumen->area_px / kPi);
  EXPECT_GT(r_eq, s.lumen_radius_px * 0.8);
  EXPECT_LT(r_eq, s.rings[0].radius_px + 3 * unit);
  EXPECT_GT(lumen->outline_px.size(), 20u);
}

TEST_P(LumenOnDrawnScene, LumenIsDeterministic) {
  const Scene s = DefaultScene(GetParam().width, GetParam().height);
  cv::Mat mask;
  const cv::Mat img = DrawScene(s, &mask);
  auto l1 = DetectLumen(img, mask, LumenOptions());
  auto l2 = DetectLumen(img, mask, LumenOptions());
  ASSERT_TRUE(l1.ok() && l2.ok());
  EXPECT_EQ(l1->centre_px, l2->centre_px);
  EXPECT_EQ(l1->area_px, l2->area_px);
  EXPECT_EQ(l1->outline_px, l2->outline_px);
}

// Speed is measured by tests/bench (pipeline_bench), not asserted here.

INSTANTIATE_TEST_SUITE_P(Resolutions, LumenOnDrawnScene,
                         ::testing::Values(cv::Size(320, 320), cv::Size(960, 720)),
                         [](const auto& info) {
                           return std::to_string(info.param.width) + "x" +
                                  std::to_string(info.param.height);
                         });

// Real frames (skipped when the shared data is absent): no error, and a lumen found lies inside
// the image.
class LumenOnRealFrames : public ::testing::TestWithParam<real_frames::RealSet> {};

TEST_P(LumenOnRealFrames, LumenRunsAndStaysInsideTheImage) {
  std::string skip_reason;
  const std::vector<real_frames::RealFrame> frames =
      real_frames::LoadFrames(GetParam(), &skip_reason);
  if (!skip_reason.empty()) GTEST_SKIP() << skip_reason;
  int lumens = 0;
  for (const real_frames::RealFrame& frame : frames) {
    auto lumen = DetectLumen(frame.gray, frame.mask, LumenOptions());
    ASSERT_TRUE(lumen.ok()) << frame.name << ": " << lumen.status();
    if (!lumen->found) continue;
    ++lumens;
    EXPECT_TRUE(lumen->centre_px.allFinite()) << frame.name;
    EXPECT_GE(lumen->centre_px.x(), 0.0) << frame.name;
    EXPECT_GE(lumen->centre_px.y(), 0.0) << frame.name;
    EXPECT_LT(lumen->centre_px.x(), frame.gray.cols) << frame.name;
    EXPECT_LT(lumen->centre_px.y(), frame.gray.rows) << frame.name;
    for (const Eigen::Vector2d& p : lumen->outline_px) {
      EXPECT_TRUE(real_frames::InsideValid(p, frame.gray, cv::Mat())) << frame.name;
    }
  }
  std::cout << "[real] " << GetParam().name << ": " << frames.size() << " frames, lumen in "
            << lumens << "\n";
}

INSTANTIATE_TEST_SUITE_P(Sets, LumenOnRealFrames, ::testing::ValuesIn(real_frames::SharedSets()),
                         [](const auto& info) { return info.param.name; });

}  // namespace
}  // namespace haustra
