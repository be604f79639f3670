// Lumen detection (BAM step 1: the dark basin over many thresholds, lumen.h) on drawn images
// with known geometry and on real frames.
// Its check on rendered phantom frames (the lumen on the tube's far axis) runs with the fold
// contours on the same frames, in contours_test.
#include "core/pipeline/lumen.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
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

// Shapes a person still calls the lumen, drawn on a textured, vignetted wall: a dark basin
// whose gray falls towards its bottom at `bottom`, its outline `inside` (a function of the
// pixel: true inside the basin), with specular speckles in it.
cv::Mat DrawBasin(cv::Size size, const std::function<bool(int, int)>& inside, cv::Point2d bottom,
                  uint64_t seed) {
  cv::Mat img(size, CV_8UC1);
  cv::RNG rng(seed);
  const cv::Point2d c(size.width / 2.0, size.height / 2.0);
  const double half = std::min(size.width, size.height) / 2.0;
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      const double r = std::hypot(x - c.x, y - c.y) / half;
      double g = 170.0 - 40.0 * r * r + rng.gaussian(6.0);  // vignetted wall with texture
      if (inside(x, y)) g = 20.0 + 0.15 * std::hypot(x - bottom.x, y - bottom.y) + rng.gaussian(3.0);
      img.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(g);
    }
  }
  for (int k = 0; k < 6; ++k) {  // specular speckles inside the basin
    const cv::Point p(static_cast<int>(bottom.x + rng.uniform(-8, 8)),
                      static_cast<int>(bottom.y + rng.uniform(-8, 8)));
    if (inside(p.x, p.y)) cv::circle(img, p, 2, cv::Scalar(255), cv::FILLED);
  }
  return img;
}

TEST(DetectLumen, ThreeLobedLumenFoundAtItsBottom) {
  const cv::Point2d o(150, 170);
  auto inside = [&](int x, int y) {
    const double t = std::atan2(y - o.y, x - o.x), r = std::hypot(x - o.x, y - o.y);
    return r < 38.0 * (1.0 + 0.45 * std::cos(3.0 * t));
  };
  const cv::Mat img = DrawBasin({320, 320}, inside, o, 1);
  auto lumen = DetectLumen(img, cv::Mat(), LumenOptions());
  ASSERT_TRUE(lumen.ok()) << lumen.status();
  ASSERT_TRUE(lumen->found);
  EXPECT_LT((lumen->centre_px - Eigen::Vector2d(o.x, o.y)).norm(), 0.05 * 320);
  EXPECT_GT(lumen->confidence, LumenOptions().min_score);
  EXPECT_LE(lumen->confidence, 1.0);
}

TEST(DetectLumen, LumenCutByTheImageBorderIsFound) {
  // A large round lumen whose lower third lies below the image (C3VD's descending colon).
  const cv::Point2d o(190, 300);
  auto inside = [&](int x, int y) { return std::hypot(x - o.x, y - o.y) < 90.0; };
  const cv::Mat img = DrawBasin({338, 270}, inside, o, 2);
  auto lumen = DetectLumen(img, cv::Mat(), LumenOptions());
  ASSERT_TRUE(lumen.ok()) << lumen.status();
  ASSERT_TRUE(lumen->found);
  EXPECT_LT(std::abs(lumen->centre_px.x() - o.x), 0.1 * 270);
  EXPECT_GT(lumen->centre_px.y(), 200.0);  // near the border, where the basin is darkest
}

TEST(DetectLumen, DarkSlitBetweenTwoWallsIsNoLumen) {
  // A cleft 12 px wide across the view (the sinus frames): dark and closed, but a slit.
  auto inside = [](int x, int y) { return std::abs(x - 160) < 6 && y > 40 && y < 280; };
  const cv::Mat img = DrawBasin({320, 320}, inside, {160, 160}, 3);
  LumenSummary summary;
  auto lumen = DetectLumen(img, cv::Mat(), LumenOptions(), nullptr, &summary);
  ASSERT_TRUE(lumen.ok()) << lumen.status();
  EXPECT_FALSE(lumen->found) << "at " << lumen->centre_px.transpose() << ", aspect "
                             << summary.aspect;
}

TEST(DetectLumen, PreviousLumenDecidesBetweenTwoEqualBasins) {
  const cv::Point2d left(90, 160), right(230, 160);
  auto inside = [&](int x, int y) {
    return std::hypot(x - left.x, y - left.y) < 30.0 || std::hypot(x - right.x, y - right.y) < 30.0;
  };
  // The same darkness at both bottoms: the gray rises from each basin's own centre.
  cv::Mat img = DrawBasin({320, 320}, inside, left, 4);
  const cv::Mat mirrored = DrawBasin({320, 320}, inside, right, 4);
  mirrored(cv::Rect(160, 0, 160, 320)).copyTo(img(cv::Rect(160, 0, 160, 320)));
  for (const cv::Point2d& near : {left, right}) {
    Lumen prior;
    prior.found = true;
    prior.centre_px = Eigen::Vector2d(near.x + 10.0, near.y - 5.0);
    auto lumen = DetectLumen(img, cv::Mat(), LumenOptions(), &prior);
    ASSERT_TRUE(lumen.ok()) << lumen.status();
    ASSERT_TRUE(lumen->found);
    EXPECT_LT((lumen->centre_px - Eigen::Vector2d(near.x, near.y)).norm(), 12.0)
        << "prior near " << near << ", lumen at " << lumen->centre_px.transpose();
  }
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
