// Fold contour extraction (BAM step 2, Eq. 3) on drawn images with known geometry, on rendered
// phantom frames (where the lumen found first is checked against the tube's far axis too: the
// contours need those frames and that lumen, and rendering them twice would double the test's
// time) and on real frames.
#include "core/pipeline/contours.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "core/pipeline/lumen.h"
#include "core/synth/phantom.h"
#include "core/synth/render_sequence.h"
#include "core/synth/trajectory.h"
#include "tests/pipeline/drawn_scene.h"
#include "tests/pipeline/real_frames.h"

namespace haustra {
namespace {

using drawn::DefaultScene;
using drawn::DrawScene;
using drawn::kPi;
using drawn::Ring;
using drawn::Scene;
using real_frames::MaybeDumpPng;

// Mean |r - R(phi)| of a contour against a ring, around the scene centre, px.
double MeanRadialError(const FoldContour2d& c, const Ring& ring, const Eigen::Vector2d& centre) {
  double e = 0.0;
  for (const Eigen::Vector2d& p : c.points_px) {
    const Eigen::Vector2d d = p - centre;
    e += std::abs(d.norm() - ring.RadiusAt(std::atan2(d.y(), d.x())));
  }
  return e / std::max<size_t>(1, c.points_px.size());
}

// Azimuth covered by a contour around centre, deg (360 - the largest gap between points).
double CoverageDeg(const FoldContour2d& c, const Eigen::Vector2d& centre) {
  std::vector<double> a;
  for (const Eigen::Vector2d& p : c.points_px) {
    a.push_back(std::atan2(p.y() - centre.y(), p.x() - centre.x()));
  }
  if (a.size() < 2) return 0.0;
  std::sort(a.begin(), a.end());
  double largest = a.front() + 2 * kPi - a.back();
  for (size_t i = 1; i < a.size(); ++i) largest = std::max(largest, a[i] - a[i - 1]);
  return (2 * kPi - largest) * 180.0 / kPi;
}

// Index of the contour closest to a ring (least mean radial error), -1 if none.
int BestMatch(const std::vector<FoldContour2d>& cs, const Ring& ring, const Eigen::Vector2d& o,
              double* error) {
  int best = -1;
  *error = 1e9;
  for (size_t i = 0; i < cs.size(); ++i) {
    const double e = MeanRadialError(cs[i], ring, o);
    if (e < *error) {
      *error = e;
      best = static_cast<int>(i);
    }
  }
  return best;
}

TEST(ContourOptions, ValidateRejectsBadValues) {
  EXPECT_TRUE(ContourOptions().Validate().ok());
  auto bad = [](auto mutate) {
    ContourOptions o;
    mutate(o);
    return !o.Validate().ok();
  };
  EXPECT_TRUE(bad([](ContourOptions& o) { o.canny_high_quantile = 1.0; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.canny_low_ratio = 0.0; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.canny_low = 50, o.canny_high = 20; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.theta_m_deg = 0; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.theta_m_deg = 200; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.p_weight = 1.5; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.lambda_px = -3; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.resample_step_px = 0; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.min_partial_coverage_deg = 400; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.max_edge_radial_angle_deg = 0; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.max_join_radius_dev = -0.1; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.max_partial_roughness = 2; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.level_delta_gray = 0; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.level_max_variation = 0; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.level_min_radius_fraction = 0.5; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.level_min_support = 1.5; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.level_duplicate_px = -1; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.level_spill_gray = 65; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.level_min_spill = 0.9; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.doubled_edge_max_gap_fraction = 1.0; }));
  EXPECT_TRUE(bad([](ContourOptions& o) { o.doubled_edge_min_dip_gray = -1.0; }));
}

// Step 6 does not take the wall's shading for a fold: a wall that brightens towards the rim
// with a steeper stretch (a shading step of 40 gray over ~12 px at r = 110 px, on the near
// light's ramp) holds the level-set region back for a while, but the region never spills past
// it as it does past a fold's crest: no ring there. Without the spill test it was one.
TEST(ExtractFoldContours, WallShadingStepIsNoLevelSetRing) {
  const cv::Point2d o(160, 160);
  cv::Mat img(320, 320, CV_8UC1);
  cv::RNG rng(7);
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      const double r = std::hypot(x - o.x, y - o.y);
      const double g = 30.0 + 120.0 * std::min(1.0, r / 150.0) +
                       40.0 / (1.0 + std::exp(-(r - 110.0) / 3.0)) + rng.gaussian(1.0);
      img.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(g);
    }
  }
  Lumen lumen;
  lumen.found = true;
  lumen.centre_px = {o.x, o.y};
  ContourOptions options;
  ContourSummary summary;
  ASSERT_TRUE(ExtractFoldContours(img, cv::Mat(), lumen, options, &summary).ok());
  EXPECT_EQ(summary.level_rings, 0);
  options.level_spill_gray = 0;  // the spill test off
  ASSERT_TRUE(ExtractFoldContours(img, cv::Mat(), lumen, options, &summary).ok());
  EXPECT_GE(summary.level_rings, 1);
}

// Step 6 alone: soft folds, each a smooth rise of the gray 12 px wide (no step edge) around the
// centre, nested as a tube's folds are, each a closed ring at its radius; without step 6 the
// chains do not close them all.
TEST(ExtractFoldContours, SoftNestedFoldsAreClosedLevelSetRings) {
  const cv::Point2d o(160, 160);
  const std::vector<double> radii = {30.0, 60.0, 100.0};
  cv::Mat img(320, 320, CV_8UC1);
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      const double r = std::hypot(x - o.x, y - o.y);
      double g = 20.0;  // the lumen
      for (size_t k = 0; k < radii.size(); ++k) {
        g += 55.0 / (1.0 + std::exp(-(r - radii[k]) / 3.0));  // a soft rise at each fold
      }
      img.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(g);
    }
  }
  Lumen lumen;
  lumen.found = true;
  lumen.centre_px = {o.x, o.y};
  ContourSummary summary;
  auto contours = ExtractFoldContours(img, cv::Mat(), lumen, ContourOptions(), &summary);
  ASSERT_TRUE(contours.ok()) << contours.status();
  EXPECT_GE(summary.level_rings, 1);
  for (const double radius : radii) {
    int rings_at_radius = 0;
    for (const FoldContour2d& c : *contours) {
      if (!c.closed) continue;
      double mean = 0.0;
      for (const Eigen::Vector2d& p : c.points_px) mean += (p - lumen.centre_px).norm();
      mean /= c.points_px.size();
      rings_at_radius += std::abs(mean - radius) < 3.0;
    }
    EXPECT_EQ(rings_at_radius, 1) << "fold at " << radius << " px";
  }
}

// Step 6 on a far, three-lobed fold around an off-centre lumen (a colon that turns): the fold's
// outline passes within 1 px of o at a concave side, where one px along the outline sweeps
// more than one bin of azimuth. The ring must still be found, closed and on the fold: the
// outline's steps cover every bin they cross (read as single points, o was "not inside" it).
TEST(ExtractFoldContours, LobedFarFoldAroundAnOffCentreLumenIsALevelSetRing) {
  const Eigen::Vector2d centre(160, 160);
  const Eigen::Vector2d o = centre + Eigen::Vector2d(7.5, 0.0);  // 0.75 px inside a concave side
  auto lobed_radius = [](double phi) { return 15.0 * (1.0 + 0.45 * std::cos(3.0 * phi + kPi)); };
  cv::Mat img(320, 320, CV_8UC1);
  cv::RNG rng(5);
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      const double dx = x - centre.x(), dy = y - centre.y();
      const double r = std::hypot(dx, dy), phi = std::atan2(dy, dx);
      double g = 15.0;  // the lumen
      g += 30.0 / (1.0 + std::exp(-(r - lobed_radius(phi)) / 1.5));  // the far, lobed fold
      g += 50.0 / (1.0 + std::exp(-(r - 50.0) / 3.0));                // nearer, round folds
      g += 60.0 / (1.0 + std::exp(-(r - 95.0) / 3.0));
      img.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(g + rng.gaussian(1.0));
    }
  }
  Lumen lumen;
  lumen.found = true;
  lumen.centre_px = o;
  auto contours = ExtractFoldContours(img, cv::Mat(), lumen, ContourOptions());
  ASSERT_TRUE(contours.ok()) << contours.status();
  int on_the_lobed_fold = 0;
  for (const FoldContour2d& c : *contours) {
    if (!c.closed) continue;
    double error = 0.0;
    for (const Eigen::Vector2d& p : c.points_px) {
      const Eigen::Vector2d d = p - centre;
      error += std::abs(d.norm() - lobed_radius(std::atan2(d.y(), d.x())));
    }
    on_the_lobed_fold += error / c.points_px.size() < 2.0;
  }
  EXPECT_EQ(on_the_lobed_fold, 1);
}

// Step 7. A fold's ridge (a sharp rise of 60 gray at r = 90 px, all round) with, over half of
// the azimuths, a weaker rise of 25 gray at r = 76 px. Drawn as a ramp climbing on into the
// ridge, that rise is the ridge's second edge and the partial contour on it is dropped; drawn as
// a crest that falls back before the ridge (another fold), it stays. Without step 7 the ramp's
// partial is found too, so the first case tests the step.
cv::Mat DrawRidgeWithInnerEdge(bool falls_before_ridge) {
  const cv::Point2d o(160, 160);
  cv::Mat img(320, 320, CV_8UC1);
  cv::RNG rng(11);
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      const double r = std::hypot(x - o.x, y - o.y);
      double g = 30.0 + 40.0 * std::min(1.0, r / 150.0);
      g += 60.0 / (1.0 + std::exp(-(r - 90.0) / 1.0));
      if (y > o.y) {
        const double rise = 25.0 / (1.0 + std::exp(-(r - 76.0) / 1.0));
        g += falls_before_ridge ? rise * std::exp(-std::max(0.0, r - 78.0) / 2.0) : rise;
      }
      img.at<uint8_t>(y, x) = cv::saturate_cast<uint8_t>(g + rng.gaussian(1.0));
    }
  }
  return img;
}

int PartialsNearRadius(const std::vector<FoldContour2d>& contours, double radius_px) {
  int n = 0;
  for (const FoldContour2d& c : contours) {
    if (c.closed) continue;
    double mean = 0.0;
    for (const Eigen::Vector2d& p : c.points_px) mean += (p - Eigen::Vector2d(160, 160)).norm();
    n += std::abs(mean / c.points_px.size() - radius_px) < 4.0;
  }
  return n;
}

TEST(ExtractFoldContours, PartialOnARidgesRampIsDroppedButAFoldBeforeItIsKept) {
  Lumen lumen;
  lumen.found = true;
  lumen.centre_px = {160.0, 160.0};
  ContourOptions off;
  off.doubled_edge_max_gap_fraction = 0.0;
  for (const bool falls : {false, true}) {
    SCOPED_TRACE(falls ? "a crest before the ridge" : "a ramp into the ridge");
    const cv::Mat img = DrawRidgeWithInnerEdge(falls);
    auto with = ExtractFoldContours(img, cv::Mat(), lumen, ContourOptions());
    auto without = ExtractFoldContours(img, cv::Mat(), lumen, off);
    ASSERT_TRUE(with.ok() && without.ok());
    int rings = 0;
    for (const FoldContour2d& c : *with) rings += c.closed;
    EXPECT_EQ(rings, 1);
    EXPECT_EQ(PartialsNearRadius(*without, 76.0), 1);
    EXPECT_EQ(PartialsNearRadius(*with, 76.0), falls ? 1 : 0);
  }
}

TEST(ExtractFoldContours, RejectsUnusableInput) {
  Lumen lumen;
  lumen.found = true;
  lumen.centre_px = {32, 32};
  EXPECT_FALSE(
      ExtractFoldContours(cv::Mat(64, 64, CV_32F), cv::Mat(), lumen, ContourOptions()).ok());
  ContourOptions bad;
  bad.theta_m_deg = 0;
  EXPECT_FALSE(
      ExtractFoldContours(cv::Mat(64, 64, CV_8UC1, cv::Scalar(0)), cv::Mat(), lumen, bad).ok());
}

TEST(ExtractFoldContours, NoLumenGivesNoContours) {
  cv::Mat mask;
  const cv::Mat img = DrawScene(DefaultScene(320, 320), &mask);
  Lumen lumen;  // found = false
  for (const cv::Mat& m : {cv::Mat(), mask}) {
    auto contours = ExtractFoldContours(img, m, lumen, ContourOptions());
    ASSERT_TRUE(contours.ok()) << contours.status();
    EXPECT_TRUE(contours->empty());
  }
}

class ContoursOnDrawnScene : public ::testing::TestWithParam<cv::Size> {};

TEST_P(ContoursOnDrawnScene, FoldRingsRecovered) {
  const Scene s = DefaultScene(GetParam().width, GetParam().height);
  cv::Mat mask;
  const cv::Mat img = DrawScene(s, &mask);
  auto lumen = DetectLumen(img, mask, LumenOptions());
  ASSERT_TRUE(lumen.ok() && lumen->found);
  ContourSummary summary;
  auto contours = ExtractFoldContours(img, mask, *lumen, ContourOptions(), &summary);
  ASSERT_TRUE(contours.ok()) << contours.status();
  std::vector<int> matched;
  for (size_t k = 0; k < s.rings.size(); ++k) {
    const Ring& ring = s.rings[k];
    double err = 0;
    const int i = BestMatch(*contours, ring, s.centre_px, &err);
    ASSERT_GE(i, 0) << "ring " << k;
    const FoldContour2d& c = (*contours)[i];
    EXPECT_LT(err, 2.0) << "ring " << k;
    const double cov = CoverageDeg(c, s.centre_px);
    if (ring.gap_deg < 60) {
      EXPECT_TRUE(c.closed) << "ring " << k << " coverage " << cov;
      EXPECT_GT(cov, 355.0) << "ring " << k;
    } else {
      EXPECT_FALSE(c.closed) << "ring " << k << " has a " << ring.gap_deg << " deg gap";
      EXPECT_GT(cov, 360.0 - ring.gap_deg - 25.0) << "ring " << k;
      EXPECT_LT(cov, 360.0 - ring.gap_deg + 15.0) << "ring " << k;
    }
    matched.push_back(i);
  }
  // One contour per ring, no spurious extra fold, sorted innermost first.
  EXPECT_EQ(contours->size(), s.rings.size());
  for (size_t k = 1; k < matched.size(); ++k) EXPECT_LT(matched[k - 1], matched[k]);
  // Points ordered by azimuth and regularly spaced.
  for (const FoldContour2d& c : *contours) {
    for (size_t i = 1; i < c.points_px.size(); ++i) {
      const double step = (c.points_px[i] - c.points_px[i - 1]).norm();
      EXPECT_LT(step, 2.0 * ContourOptions().resample_step_px);
      const Eigen::Vector2d a = c.points_px[i - 1] - lumen->centre_px;
      const Eigen::Vector2d b = c.points_px[i] - lumen->centre_px;
      EXPECT_GT(a.x() * b.y() - a.y() * b.x(), 0.0) << "azimuth must increase";
    }
  }
}

TEST_P(ContoursOnDrawnScene, ContoursAreDeterministic) {
  const Scene s = DefaultScene(GetParam().width, GetParam().height);
  cv::Mat mask;
  const cv::Mat img = DrawScene(s, &mask);
  auto lumen = DetectLumen(img, mask, LumenOptions());
  ASSERT_TRUE(lumen.ok() && lumen->found);
  auto c1 = ExtractFoldContours(img, mask, *lumen, ContourOptions());
  auto c2 = ExtractFoldContours(img, mask, *lumen, ContourOptions());
  ASSERT_TRUE(c1.ok() && c2.ok());
  ASSERT_EQ(c1->size(), c2->size());
  for (size_t i = 0; i < c1->size(); ++i) {
    EXPECT_EQ((*c1)[i].closed, (*c2)[i].closed);
    EXPECT_EQ((*c1)[i].points_px, (*c2)[i].points_px);
  }
}

// ---------------------------------------------------------------------------------------------
// Soft folds: a fold drawn as a shading ramp (no step edge), a specular crest on it, and a
// textured wall with no fold, around a known centre (issue 13, item 2). DISABLED: the detector
// of today fails them. On the ramp's first seed it finds the ring and four more contours (two
// tiny rings 4-15 px from the centre, from the noise of its dark gray, and two partials); with
// the crest, the same four and two rings, one on the rise and one on the crest; on the textured
// wall, six to nine contours, closed rings among them, each chained from 5-24 texture segments. They are the target of the fold detector's rework; what
// was tried is in docs/experiments.md (a higher Canny floor clears the ramp, not the rest).
namespace soft_folds {

constexpr int kSize = 320;
const Eigen::Vector2d kCentre(160.0, 160.0);
constexpr double kFoldRadiusPx = 80.0;

// Near-light wall: brighter away from the centre (nearer tissue), with Gaussian noise.
// fold_rise_gray > 0 adds a fold: going outward, a smooth rise of that height over
// ramp_width_px centred on kFoldRadiusPx (a smoothstep: no step anywhere), decaying back over
// the fold's face; crest_gray > 0 adds a specular crest, a thin (1.5 px) bright line on the
// top of the rise. texture_gray > 0 adds blotchy texture (noise smoothed at 3 px).
cv::Mat DrawWall(double fold_rise_gray, double ramp_width_px, double crest_gray,
                 double texture_gray, uint64_t seed) {
  cv::Mat wall(kSize, kSize, CV_32F);
  for (int y = 0; y < kSize; ++y) {
    for (int x = 0; x < kSize; ++x) {
      const double r = (Eigen::Vector2d(x, y) - kCentre).norm();
      double g = 30.0 + 120.0 * std::min(1.0, r / 150.0);
      if (fold_rise_gray > 0.0) {
        const double t = std::clamp((r - kFoldRadiusPx) / ramp_width_px + 0.5, 0.0, 1.0);
        const double rise = t * t * (3.0 - 2.0 * t);
        const double beyond = std::max(0.0, r - kFoldRadiusPx - 0.5 * ramp_width_px);
        g += fold_rise_gray * rise * std::exp(-beyond / (2.0 * ramp_width_px));
      }
      if (crest_gray > 0.0) {
        const double d = r - (kFoldRadiusPx + 0.5 * ramp_width_px);
        g += crest_gray * std::exp(-0.5 * d * d / (0.75 * 0.75));
      }
      wall.at<float>(y, x) = static_cast<float>(g);
    }
  }
  cv::RNG rng(seed);
  if (texture_gray > 0.0) {
    cv::Mat blotches(kSize, kSize, CV_32F);
    rng.fill(blotches, cv::RNG::NORMAL, 0.0, 1.0);
    cv::GaussianBlur(blotches, blotches, cv::Size(0, 0), 3.0);
    double lo = 0, hi = 0;
    cv::minMaxLoc(blotches, &lo, &hi);
    wall += blotches * (texture_gray / std::max(1e-6, hi - lo));
  }
  cv::Mat noise(kSize, kSize, CV_32F);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 3.0);
  wall += noise;
  cv::Mat out;
  wall.convertTo(out, CV_8U);
  return out;
}

Lumen CentreLumen() {
  Lumen lumen;
  lumen.found = true;
  lumen.centre_px = kCentre;
  return lumen;
}

double MeanRadiusError(const FoldContour2d& c, double radius_px) {
  double e = 0.0;
  for (const Eigen::Vector2d& p : c.points_px) e += std::abs((p - kCentre).norm() - radius_px);
  return e / std::max<size_t>(1, c.points_px.size());
}

}  // namespace soft_folds

// A 40 gray fold ramp over 24 px (crest_gray > 0: with a specular crest on its top), for
// three noise seeds: exactly one ring, closed, within max_error_px of radius_px on average.
void ExpectOneClosedRing(double crest_gray, double radius_px, double max_error_px) {
  using namespace soft_folds;
  for (uint64_t seed : {1u, 2u, 3u}) {
    const cv::Mat img = DrawWall(40.0, 24.0, crest_gray, 0.0, seed);
    auto contours = ExtractFoldContours(img, cv::Mat(), CentreLumen(), ContourOptions());
    ASSERT_TRUE(contours.ok()) << contours.status();
    ASSERT_EQ(contours->size(), 1u) << "seed " << seed;
    EXPECT_TRUE(contours->front().closed) << "seed " << seed;
    EXPECT_GT(CoverageDeg(contours->front(), kCentre), 355.0) << "seed " << seed;
    EXPECT_LT(MeanRadiusError(contours->front(), radius_px), max_error_px) << "seed " << seed;
  }
}

TEST(ContoursOnSoftFolds, DISABLED_ShadingRampFoundAsClosedRingAtItsRadius) {
  ExpectOneClosedRing(0.0, soft_folds::kFoldRadiusPx, 3.0);
}

// On the rise (its middle at kFoldRadiusPx) or on the crest at its top, not elsewhere.
TEST(ContoursOnSoftFolds, DISABLED_SpecularCrestStillGivesOneRing) {
  ExpectOneClosedRing(90.0, soft_folds::kFoldRadiusPx + 6.0, 8.0);
}

TEST(ContoursOnSoftFolds, DISABLED_TexturedWallWithoutFoldGivesNoRing) {
  using namespace soft_folds;
  for (uint64_t seed : {1u, 2u, 3u}) {
    const cv::Mat img = DrawWall(0.0, 24.0, 0.0, 30.0, seed);
    auto contours = ExtractFoldContours(img, cv::Mat(), CentreLumen(), ContourOptions());
    ASSERT_TRUE(contours.ok()) << contours.status();
    EXPECT_TRUE(contours->empty()) << "seed " << seed << ": " << contours->size() << " contours";
  }
}

// Speed is measured by tests/bench (pipeline_bench), not asserted here.

// Above ContourOptions::working_max_side_px the steps run on the downsampled image: the rings
// come back in input pixels, where the full-resolution detector puts them.
TEST(ExtractFoldContours, WorkingResolutionFindsTheFullResolutionRings) {
  const Scene s = DefaultScene(960, 720);
  cv::Mat mask;
  const cv::Mat img = DrawScene(s, &mask);
  auto lumen = DetectLumen(img, mask, LumenOptions());
  ASSERT_TRUE(lumen.ok() && lumen->found);
  ContourOptions full_options;
  full_options.working_max_side_px = 0;
  ContourOptions working_options;
  ASSERT_EQ(working_options.working_max_side_px, 480);
  auto full = ExtractFoldContours(img, mask, *lumen, full_options);
  auto working = ExtractFoldContours(img, mask, *lumen, working_options);
  ASSERT_TRUE(full.ok() && working.ok());
  ASSERT_EQ(working->size(), full->size());
  auto mean_radius = [&](const FoldContour2d& c) {
    double sum = 0.0;
    for (const auto& p : c.points_px) sum += (p - s.centre_px).norm();
    return sum / std::max<size_t>(1, c.points_px.size());
  };
  for (size_t i = 0; i < full->size(); ++i) {
    const FoldContour2d& a = (*full)[i];
    const FoldContour2d& b = (*working)[i];
    EXPECT_EQ(b.closed, a.closed) << "contour " << i;
    EXPECT_NEAR(mean_radius(b), mean_radius(a), 1.5) << "contour " << i;
    // Resampled at resample_step_px input pixels: about as many points.
    EXPECT_NEAR(static_cast<double>(b.points_px.size()), static_cast<double>(a.points_px.size()),
                0.1 * a.points_px.size()) << "contour " << i;
    for (const auto& p : b.points_px) {
      EXPECT_TRUE(p.x() >= 0.0 && p.y() >= 0.0 && p.x() <= img.cols - 1.0 && p.y() <= img.rows - 1.0);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Resolutions, ContoursOnDrawnScene,
                         ::testing::Values(cv::Size(320, 320), cv::Size(960, 720), cv::Size(1920, 1080)),
                         [](const auto& info) {
                           return std::to_string(info.param.width) + "x" +
                                  std::to_string(info.param.height);
                         });

// ---------------------------------------------------------------------------------------------
// Rendered phantom frames.
namespace phantom_frames {

struct VisibleRing {
  int id = 0;
  std::vector<Eigen::Vector2d> px;  // projected ridge points that the camera sees
  int total = 0;                    // points of the ring
};

// Projects each GT ridge ring; a point counts as visible when it projects into the valid image
// and the rendered depth at its pixel is not much nearer than the point (not hidden by a fold).
std::vector<VisibleRing> VisibleRings(const synth::Phantom& phantom, const Camera& camera,
                                      const Eigen::Isometry3d& world_from_cam,
                                      const cv::Mat& depth_mm) {
  std::vector<VisibleRing> out;
  const Eigen::Isometry3d cam_from_world = world_from_cam.inverse();
  for (const FoldRing& fold : phantom.FoldRings(360).folds) {
    VisibleRing ring;
    ring.id = fold.label;
    ring.total = static_cast<int>(fold.points_world_mm.size());
    for (const Eigen::Vector3d& pw : fold.points_world_mm) {
      const Eigen::Vector3d pc = cam_from_world * pw;
      const auto px = camera.Project(pc);
      if (!px || !camera.IsValidPixel(*px)) continue;
      const int u = static_cast<int>(std::lround(px->x())),
                v = static_cast<int>(std::lround(px->y()));
      double nearest = 1e9;
      for (int dv = -1; dv <= 1; ++dv) {
        for (int du = -1; du <= 1; ++du) {
          const int uu = std::clamp(u + du, 0, depth_mm.cols - 1);
          const int vv = std::clamp(v + dv, 0, depth_mm.rows - 1);
          const double d = depth_mm.at<float>(vv, uu);
          if (d > 0) nearest = std::min(nearest, d);
        }
      }
      if (nearest < 0.9 * pc.norm()) continue;  // hidden
      ring.px.push_back(*px);
    }
    out.push_back(std::move(ring));
  }
  return out;
}

// Mean distance from the ring's points to the contour's polyline, px.
double MeanDistanceToContour(const std::vector<Eigen::Vector2d>& ring, const FoldContour2d& c) {
  double sum = 0.0;
  for (const Eigen::Vector2d& p : ring) {
    double best = 1e18;
    const size_t n = c.points_px.size();
    for (size_t i = 0; i + 1 < n + (c.closed ? 1 : 0); ++i) {
      const Eigen::Vector2d a = c.points_px[i], b = c.points_px[(i + 1) % n];
      const Eigen::Vector2d ab = b - a;
      const double t = std::clamp((p - a).dot(ab) / std::max(1e-12, ab.squaredNorm()), 0.0, 1.0);
      best = std::min(best, (a + t * ab - p).squaredNorm());
    }
    sum += std::sqrt(best);
  }
  return sum / std::max<size_t>(1, ring.size());
}

}  // namespace phantom_frames

// Distance from a point to a polyline, px.
double DistanceToPolyline(const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& line) {
  double best = 1e18;
  for (size_t i = 0; i + 1 < line.size(); ++i) {
    const Eigen::Vector2d ab = line[i + 1] - line[i];
    const double t =
        std::clamp((p - line[i]).dot(ab) / std::max(1e-12, ab.squaredNorm()), 0.0, 1.0);
    best = std::min(best, (line[i] + t * ab - p).norm());
  }
  if (line.size() == 1) best = (p - line[0]).norm();
  return best;
}

// Re-encodes a gray frame as JPEG (the compression of real endoscopy video).
cv::Mat JpegRoundTrip(const cv::Mat& gray, int quality) {
  std::vector<uint8_t> buf;
  cv::imencode(".jpg", gray, buf, {cv::IMWRITE_JPEG_QUALITY, quality});
  return cv::imdecode(buf, cv::IMREAD_GRAYSCALE);
}

// Frames of the default phantom along the default trajectory (motion "1"), rendered with the
// default camera of each size: noise (read + shot), texture, specular highlights, a bent tube,
// tilted and uneven folds; optionally JPEG-compressed (quality 80) as real video is.
struct PhantomCase {
  cv::Size size;
  bool jpeg = false;
};
void PrintTo(const PhantomCase& c, std::ostream* os) {
  *os << c.size.width << "x" << c.size.height << (c.jpeg ? " jpeg" : "");
}
class PhantomFrames : public ::testing::TestWithParam<PhantomCase> {};

TEST_P(PhantomFrames, LumenOnTheFarAxisAndFoldRingsMatched) {
  using namespace phantom_frames;
  const bool jpeg = GetParam().jpeg;
  synth::PhantomOptions po;
  po.color = false;
  po.parallel = true;  // same frames as serial rendering, sooner
  auto phantom = synth::Phantom::Create(po);
  ASSERT_TRUE(phantom.ok()) << phantom.status();
  auto camera = synth::DefaultCamera(GetParam().size.width, GetParam().size.height);
  ASSERT_TRUE(camera.ok()) << camera.status();
  auto rays = synth::CameraRays::Create(*camera);
  ASSERT_TRUE(rays.ok()) << rays.status();
  auto traj = synth::MakeTrajectory(synth::TrajectoryOptions(), phantom->centreline());
  ASSERT_TRUE(traj.ok()) << traj.status();
  const cv::Mat mask = camera->ValidMask();
  const double min_side = std::min(camera->width_px(), camera->height_px());
  // The radial checks (max_join_radius_dev, max_partial_roughness) off: printed for comparison.
  ContourOptions plain;
  plain.max_join_radius_dev = 0.0;
  plain.max_partial_roughness = 0.0;
  int rings_tested = 0, rings_matched = 0, plain_matched = 0;
  int contours_total = 0, contours_spurious = 0, plain_total = 0, plain_spurious = 0;
  for (int f : {0, 20, 45}) {
    const Eigen::Isometry3d world_from_cam = traj->world_from_cam[f];
    const Eigen::Isometry3d cam_from_world = world_from_cam.inverse();
    auto frame = phantom->Render(*rays, world_from_cam, f);
    ASSERT_TRUE(frame.ok()) << frame.status();
    const cv::Mat image = jpeg ? JpegRoundTrip(frame->image, 80) : frame->image;
    ASSERT_EQ(image.size(), frame->image.size());
    auto lumen = DetectLumen(image, mask, LumenOptions());
    ASSERT_TRUE(lumen.ok()) << lumen.status();
    ASSERT_TRUE(lumen->found) << "frame " << f;

    // The lumen centre lies on the projection of the tube's axis far ahead (80 .. 200 mm).
    const double s_cam = phantom->centreline().ToTube(world_from_cam.translation()).s_mm;
    std::vector<Eigen::Vector2d> axis;
    for (double ahead = 80.0; ahead <= 200.0; ahead += 10.0) {
      const auto px =
          camera->Project(cam_from_world * phantom->centreline().PointAt(s_cam + ahead));
      if (px) axis.push_back(*px);
    }
    ASSERT_FALSE(axis.empty());
    EXPECT_LT(DistanceToPolyline(lumen->centre_px, axis), 0.04 * min_side)
        << "frame " << f << " lumen at " << lumen->centre_px.transpose() << ", axis from "
        << axis.front().transpose() << " to " << axis.back().transpose();

    auto contours = ExtractFoldContours(image, mask, *lumen, ContourOptions());
    ASSERT_TRUE(contours.ok()) << contours.status();
    auto plain_contours = ExtractFoldContours(image, mask, *lumen, plain);
    ASSERT_TRUE(plain_contours.ok()) << plain_contours.status();
    MaybeDumpPng("phantom_" + std::to_string(camera->width_px()) + (jpeg ? "_jpeg_" : "_") +
                     std::to_string(f),
                 image, *lumen, *contours);
    const std::vector<VisibleRing> visible =
        VisibleRings(*phantom, *camera, world_from_cam, frame->depth_mm);
    // Spurious: a contour whose points lie on average more than 3 px from every visible GT
    // ridge (printed, not asserted: a fold's other, shadow edge counts as spurious too).
    auto count_spurious = [&](const std::vector<FoldContour2d>& cs) {
      int n = 0;
      for (const FoldContour2d& c : cs) {
        double best = 1e9;
        for (const VisibleRing& ring : visible) {
          if (ring.px.size() < 2) continue;
          double d = 0.0;
          for (const Eigen::Vector2d& p : c.points_px) d += DistanceToPolyline(p, ring.px);
          best = std::min(best, d / std::max<size_t>(1, c.points_px.size()));
        }
        n += best > 3.0;
      }
      return n;
    };
    contours_total += static_cast<int>(contours->size());
    contours_spurious += count_spurious(*contours);
    plain_total += static_cast<int>(plain_contours->size());
    plain_spurious += count_spurious(*plain_contours);
    // Every GT ridge ring that is fully in view and not tiny (mean radius around the lumen of
    // at least 5 % of the image) should be matched by a contour within 2 px on average.
    bool nearest_fold_checked = false;
    for (const VisibleRing& ring : visible) {
      if (ring.px.size() < 0.95 * ring.total) continue;
      double radius = 0.0;
      for (const Eigen::Vector2d& q : ring.px) radius += (q - lumen->centre_px).norm();
      radius /= ring.px.size();
      if (radius < 0.05 * min_side) continue;
      ++rings_tested;
      double best = 1e9;
      int best_i = -1;
      for (size_t i = 0; i < contours->size(); ++i) {
        const double d = MeanDistanceToContour(ring.px, (*contours)[i]);
        if (d < best) best = d, best_i = static_cast<int>(i);
      }
      double plain_best = 1e9;
      for (const FoldContour2d& c : *plain_contours) {
        plain_best = std::min(plain_best, MeanDistanceToContour(ring.px, c));
      }
      plain_matched += plain_best < 2.0;
      const bool matched = best_i >= 0 && best < 2.0;
      rings_matched += matched;
      std::cout << "[phantom] " << camera->width_px() << "x" << camera->height_px()
                << (jpeg ? " jpeg" : "") << " frame " << f << " fold " << ring.id << " radius "
                << radius << " px: "
                << (best_i < 0 ? std::string("no contour")
                               : std::to_string(best) + " px" +
                                     ((*contours)[best_i].closed ? " closed" : " partial"))
                << "\n";
      if (!nearest_fold_checked) {
        // The nearest fold (the first in view, the largest ring) is always found, closed.
        nearest_fold_checked = true;
        ASSERT_GE(best_i, 0);
        EXPECT_LT(best, 2.0) << "frame " << f << " fold " << ring.id;
        EXPECT_TRUE((*contours)[best_i].closed) << "frame " << f << " fold " << ring.id;
      }
    }
    EXPECT_TRUE(nearest_fold_checked) << "frame " << f;
  }
  const double fraction = static_cast<double>(rings_matched) / std::max(1, rings_tested);
  std::cout << "[phantom] " << camera->width_px() << "x" << camera->height_px()
            << (jpeg ? " jpeg" : "") << ": matched " << rings_matched << " of " << rings_tested
            << " rings, " << contours_spurious << " of " << contours_total
            << " contours spurious; radial checks off: matched " << plain_matched << ", "
            << plain_spurious << " of " << plain_total << " spurious\n";
  // Far folds are small and dim, and the smallest folds are shadowed by their neighbours: not
  // every ring is found. Measured (same with the radial checks off; they remove spurious
  // contours: 20 -> 19 contours, 7 spurious at 320; 15 -> 12, 8 -> 5 spurious at 960; 15 -> 13,
  // 9 -> 7 spurious at 960 JPEG): 9 of 12 at 320 x 320 (with or without JPEG), 7 of 12 at
  // 960 x 720, 5 of 12 at 960 x 720 JPEG (the far, dim folds' edges break up). Each bound
  // fails when one more ring is lost.
  const double bound = min_side <= 320 ? 0.7 : (jpeg ? 0.4 : 0.5);
  EXPECT_GE(fraction, bound);
}

INSTANTIATE_TEST_SUITE_P(Resolutions, PhantomFrames,
                         ::testing::Values(PhantomCase{cv::Size(320, 320), false},
                                           PhantomCase{cv::Size(960, 720), false},
                                           PhantomCase{cv::Size(320, 320), true},
                                           PhantomCase{cv::Size(960, 720), true}),
                         [](const auto& info) {
                           return std::to_string(info.param.size.width) + "x" +
                                  std::to_string(info.param.size.height) +
                                  (info.param.jpeg ? "Jpeg" : "");
                         });

// Real frames (skipped when the shared data is absent): no error; contours only with a lumen,
// inside the valid image, ordered by azimuth around the lumen centre.
class ContoursOnRealFrames : public ::testing::TestWithParam<real_frames::RealSet> {};

TEST_P(ContoursOnRealFrames, ContoursRunAndStayInsideTheValidImage) {
  std::string skip_reason;
  const std::vector<real_frames::RealFrame> frames =
      real_frames::LoadFrames(GetParam(), &skip_reason);
  if (!skip_reason.empty()) GTEST_SKIP() << skip_reason;
  int closed = 0, partial = 0;
  for (const real_frames::RealFrame& frame : frames) {
    const std::string& name = frame.name;
    auto lumen = DetectLumen(frame.gray, frame.mask, LumenOptions());
    ASSERT_TRUE(lumen.ok()) << name << ": " << lumen.status();
    auto contours = ExtractFoldContours(frame.gray, frame.mask, *lumen, ContourOptions());
    ASSERT_TRUE(contours.ok()) << name << ": " << contours.status();
    MaybeDumpPng("real_" + GetParam().name + "_" + name.substr(0, name.rfind('.')), frame.gray,
                 *lumen, *contours);
    if (!lumen->found) {
      EXPECT_TRUE(contours->empty()) << name << ": contours without a lumen";
    }
    for (const FoldContour2d& c : *contours) {
      EXPECT_GE(c.points_px.size(), 3u) << name;
      int outside = 0;
      for (const Eigen::Vector2d& p : c.points_px) {
        outside += !real_frames::InsideValid(p, frame.gray, frame.mask);
      }
      // Bridged gaps are interpolated, but the edges they join are inside the eroded valid
      // area: a ring may not leave the image.
      EXPECT_EQ(outside, 0) << name << ": contour points outside the valid mask";
      for (size_t i = 1; i < c.points_px.size(); ++i) {
        const Eigen::Vector2d a = c.points_px[i - 1] - lumen->centre_px;
        const Eigen::Vector2d b = c.points_px[i] - lumen->centre_px;
        EXPECT_GT(a.x() * b.y() - a.y() * b.x(), 0.0) << name << ": azimuth must increase";
      }
      (c.closed ? closed : partial) += 1;
    }
  }
  std::cout << "[real] " << GetParam().name << ": " << frames.size() << " frames, " << closed
            << " closed and " << partial << " partial folds\n";
}

INSTANTIATE_TEST_SUITE_P(Sets, ContoursOnRealFrames, ::testing::ValuesIn(real_frames::SharedSets()),
                         [](const auto& info) { return info.param.name; });

}  // namespace
}  // namespace haustra
