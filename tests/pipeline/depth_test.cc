// Back-projection (BAM step 3, Eq. 4-6) and depth from brightness (step 4: Eq. 7 as written and
// the near-light model) on drawn folds with known distance.
#include "core/pipeline/depth.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "core/common/camera.h"
#include "core/common/light.h"
#include "tests/pipeline/shapes.h"

namespace haustra {
namespace {

using shapes::Circle;
using shapes::kPi;

Camera EquidistantCamera(int w, int h) {
  return *Camera::Equidistant(w, h, 156.0, std::min(w, h) / 2.0);
}

// ---------------------------------------------------------------- BackProject (Eq. 4-6)

TEST(BackProjectTest, EquidistantRayAngleIsRadiusOverFocalLength) {
  const Camera cam = EquidistantCamera(320, 320);
  const double f = cam.fx_px();
  // f = 2 R0 / psi (Eq. 6).
  EXPECT_NEAR(f, 2 * 160.0 / (156.0 * kPi / 180.0), 1e-9);
  const double cx = cam.cx_px(), cy = cam.cy_px();
  const std::vector<Eigen::Vector2d> px{{cx, cy}, {cx + 50, cy}, {cx, cy - 120}, {1000, 1000}};
  const ContourRays rays = BackProject(cam, px);
  ASSERT_EQ(rays.rays.size(), 4u);
  EXPECT_TRUE(rays.valid[0] && rays.valid[1] && rays.valid[2]);
  EXPECT_FALSE(rays.valid[3]);  // beyond the field of view
  EXPECT_NEAR(Camera::RayAngle(rays.rays[1]), 50.0 / f, 1e-9);
  EXPECT_NEAR(Camera::RayAngle(rays.rays[2]), 120.0 / f, 1e-9);
  EXPECT_GT(rays.rays[1].x(), 0.0);
  EXPECT_LT(rays.rays[2].y(), 0.0);  // image up = camera -y
}

// ---------------------------------------------------------------- EstimateDepth (Eq. 7 / near light)

// A fold seen head-on: a dark lumen inside radius r_px, a bright flank band outside it whose gray
// encodes I = C albedo / d^2 through the sensor gamma, then a darker wall.
cv::Mat FoldImage(int size, double r_px, double flank_gray, double inside_gray, double wall_gray,
                  double band_px) {
  cv::Mat img(size, size, CV_8UC1, cv::Scalar(wall_gray));
  cv::circle(img, {size / 2, size / 2}, static_cast<int>(r_px + band_px), cv::Scalar(flank_gray), -1, cv::LINE_AA);
  cv::circle(img, {size / 2, size / 2}, static_cast<int>(r_px), cv::Scalar(inside_gray), -1, cv::LINE_AA);
  return img;
}

// A fold ring of radius 40 px seen head-on by the 320 x 320 equidistant camera (FoldImage), its
// flank of one gray all around: tissue of albedo 1 facing a calibrated light (C = 400 mm^2,
// sensor gamma 2.2, at light_offset_mm from the lens) at light_distance_mm from it. depth holds
// EstimateDepth's near-light distances of the ring's points.
struct FacingRing {
  LightCalibration light;
  double flank_gray = 0.0;
  ContourRays rays;
  absl::StatusOr<ContourDepth> depth;
};

FacingRing DepthOfFacingRing(const Eigen::Vector3d& light_offset_mm, double light_distance_mm) {
  const Camera cam = EquidistantCamera(320, 320);
  FacingRing ring;
  ring.light.known = true;
  ring.light.c = 400.0;
  ring.light.gamma = 2.2;
  ring.light.light_offset_mm = light_offset_mm;
  const double intensity = ring.light.c / (light_distance_mm * light_distance_mm);
  ring.flank_gray = 255.0 * std::pow(intensity, 1.0 / ring.light.gamma);
  const cv::Mat img = FoldImage(320, 40, ring.flank_gray, 20, ring.flank_gray * 0.5, 8);
  const auto pts = Circle({160, 160}, 40);
  ring.rays = BackProject(cam, pts);
  ring.depth = EstimateDepth(img, cam.ValidMask(), pts, ring.rays, {160, 160}, true, ring.light,
                             DepthOptions());
  return ring;
}

// The tolerance of a distance from the light read from the flank's gray: its quantisation
// (0.5 / 255 in g -> gamma * 0.5 / g relative in I -> half of it in the distance) + 0.5 %.
double GrayQuantisationTolerance(const FacingRing& ring, double light_distance_mm) {
  return light_distance_mm * (0.5 * ring.light.gamma * 0.5 / ring.flank_gray + 0.005);
}

TEST(EstimateDepthTest, NearLightInvertsInverseSquareWithGamma) {
  const double d_true_mm = 30.0;
  const FacingRing ring = DepthOfFacingRing(Eigen::Vector3d::Zero(), d_true_mm);
  ASSERT_TRUE(ring.depth.ok()) << ring.depth.status();
  ASSERT_EQ(ring.depth->num_valid(), static_cast<int>(ring.rays.rays.size()));
  const double tol = GrayQuantisationTolerance(ring, d_true_mm);
  for (double d : ring.depth->distance) EXPECT_NEAR(d, d_true_mm, tol);
}

// With the light off the lens (LightCalibration::light_offset_mm = L), a flank of one gray all
// around the fold is at one distance R from the light: |L - d v|^2 = R^2 = C albedo / I. Along
// each unit ray v the distance is the root in front of the light,
// d = v.L + sqrt((v.L)^2 - |L|^2 + R^2): here about R + 4.2 mm, and R - 4.2 mm were L's sign
// flipped.
TEST(EstimateDepthTest, NearLightWithALightOffsetMeasuresFromTheLight) {
  const Eigen::Vector3d offset_mm(1.5, -1.0, 4.0);
  const double light_distance_mm = 30.0;
  const FacingRing ring = DepthOfFacingRing(offset_mm, light_distance_mm);
  ASSERT_TRUE(ring.depth.ok()) << ring.depth.status();
  ASSERT_EQ(ring.depth->num_valid(), static_cast<int>(ring.rays.rays.size()));
  // dd / dR = R / (d - v.L), about 1 here.
  const double tol = GrayQuantisationTolerance(ring, light_distance_mm);
  for (size_t i = 0; i < ring.rays.rays.size(); ++i) {
    const double along = ring.rays.rays[i].dot(offset_mm);
    const double expected_mm =
        along + std::sqrt(along * along - offset_mm.squaredNorm() +
                          light_distance_mm * light_distance_mm);
    EXPECT_NEAR(ring.depth->distance[i], expected_mm, tol) << "point " << i;
  }
}

TEST(EstimateDepthTest, NearLightIgnoresSpecularHighlights) {
  const Camera cam = EquidistantCamera(320, 320);
  LightCalibration light;
  light.known = true;
  light.c = 400.0;
  light.gamma = 1.0;
  const double d_true_mm = 40.0;
  const double gray = 255.0 * light.c / (d_true_mm * d_true_mm);
  cv::Mat img = FoldImage(320, 50, gray, 10, gray * 0.4, 8);
  // Two saturated highlights on the flank.
  cv::circle(img, {160 + 54, 160}, 3, cv::Scalar(255), -1);
  cv::circle(img, {160, 160 - 54}, 3, cv::Scalar(255), -1);
  const auto pts = Circle({160, 160}, 50);
  const auto depth = EstimateDepth(img, cv::Mat(), pts, BackProject(cam, pts), {160, 160}, true, light, DepthOptions{});
  ASSERT_TRUE(depth.ok());
  std::vector<double> d = depth->distance;
  for (double v : d) EXPECT_NEAR(v, d_true_mm, 0.02 * d_true_mm);
}

TEST(EstimateDepthTest, NearLightRelativeDepthFollowsInverseSquare) {
  // Uncalibrated: C = 1, but two folds at different distances keep their ratio.
  const Camera cam = EquidistantCamera(320, 320);
  DepthOptions opt;
  opt.uncalibrated_gamma = 1.0;
  LightCalibration unknown;  // known = false
  const double g_near = 200, g_far = 50;  // I ratio 4 -> distance ratio 2
  cv::Mat img(320, 320, CV_8UC1, cv::Scalar(30));
  cv::circle(img, {160, 160}, 98, cv::Scalar(g_near), -1);
  cv::circle(img, {160, 160}, 90, cv::Scalar(30), -1);
  cv::circle(img, {160, 160}, 38, cv::Scalar(g_far), -1);
  cv::circle(img, {160, 160}, 30, cv::Scalar(5), -1);
  const auto near_pts = Circle({160, 160}, 90), far_pts = Circle({160, 160}, 30);
  const auto dn = EstimateDepth(img, cv::Mat(), near_pts, BackProject(cam, near_pts), {160, 160}, true, unknown, opt);
  const auto df = EstimateDepth(img, cv::Mat(), far_pts, BackProject(cam, far_pts), {160, 160}, true, unknown, opt);
  ASSERT_TRUE(dn.ok() && df.ok());
  EXPECT_NEAR(df->distance[5] / dn->distance[5], 2.0, 0.02);
}

TEST(EstimateDepthTest, PaperModelIsEquation7AsWritten) {
  PaperTerms t{.w = 0.3, .h = 0.2, .i = 0.5};
  const double delta = 0.6;
  EXPECT_NEAR(PaperDistance(t, delta, 2.0),
              2.0 * (1 - 0.3 + 0.3 * std::cos(std::asin(0.6) * 0.8)) / 0.5, 1e-12);
  // Beyond the arcsin's domain the angle is clamped to 1 rad.
  EXPECT_NEAR(PaperDistance(t, 1.3, 1.0), (1 - 0.3 + 0.3 * std::cos(kPi / 2 * 0.8)) / 0.5, 1e-12);
  // Brighter is nearer.
  PaperTerms brighter = t;
  brighter.i = 0.8;
  EXPECT_LT(PaperDistance(brighter, delta, 1.0), PaperDistance(t, delta, 1.0));
}

TEST(EstimateDepthTest, PaperTermsComeFromTheImage) {
  const Camera cam = EquidistantCamera(320, 320);
  // Inside (towards the lumen) gray 40, outside 140; brightest spot on the outside.
  cv::Mat img = FoldImage(320, 60, 140, 40, 140, 30);
  const auto pts = Circle({160, 160}, 60);
  DepthOptions opt;
  opt.model = DepthModel::kPaper;
  opt.smoothing_sigma_px = 0.0;
  std::vector<PaperTerms> terms;
  const auto depth = EstimateDepth(img, cv::Mat(), pts, BackProject(cam, pts), {160, 160}, true, LightCalibration{}, opt, &terms);
  ASSERT_TRUE(depth.ok());
  ASSERT_EQ(terms.size(), pts.size());
  const auto& t = terms[pts.size() / 3];
  EXPECT_NEAR(t.h, 100.0 / 255.0, 0.06);  // |40 - 140| / 255 (the edge pixel is in between)
  EXPECT_LE(t.w, 0.35);  // the flank starts right at the contour
  EXPECT_GT(t.i, 40.0 / 255.0 - 1e-9);
  EXPECT_LT(t.i, 140.0 / 255.0 + 1e-9);
}

TEST(EstimateDepthTest, RejectsBadInput) {
  const Camera cam = EquidistantCamera(64, 64);
  const auto pts = Circle({32, 32}, 10);
  cv::Mat color(64, 64, CV_8UC3, cv::Scalar::all(100));
  EXPECT_FALSE(EstimateDepth(color, cv::Mat(), pts, BackProject(cam, pts), {32, 32}, true, {}, {}).ok());
  DepthOptions bad;
  bad.normal_search_px = 0;
  cv::Mat gray(64, 64, CV_8UC1, cv::Scalar(100));
  EXPECT_FALSE(EstimateDepth(gray, cv::Mat(), pts, BackProject(cam, pts), {32, 32}, true, {}, bad).ok());
  EXPECT_TRUE(ParseDepthModel("paper").ok());
  EXPECT_FALSE(ParseDepthModel("sfs").ok());
}

// ---------------------------------------------------------------- SmoothAlongContour

// The definition, point by point: the median (the element at size / 2 of the sorted valid
// values) of each window, then the mean of the window's medians.
void SmoothByDefinition(bool closed, int hw, std::vector<double>* values, std::vector<bool>* valid) {
  const int n = static_cast<int>(values->size());
  auto index = [&](int j) { return closed ? ((j % n) + n) % n : (j < 0 || j >= n ? -1 : j); };
  std::vector<double> median(n, 0.0);
  std::vector<bool> median_valid(n, false);
  for (int i = 0; i < n; ++i) {
    std::vector<double> window;
    for (int k = -hw; k <= hw; ++k)
      if (const int j = index(i + k); j >= 0 && (*valid)[j]) window.push_back((*values)[j]);
    if (window.empty()) continue;
    std::sort(window.begin(), window.end());
    median[i] = window[window.size() / 2];
    median_valid[i] = true;
  }
  for (int i = 0; i < n; ++i) {
    double sum = 0.0;
    int count = 0;
    for (int k = -hw; k <= hw; ++k)
      if (const int j = index(i + k); j >= 0 && median_valid[j]) { sum += median[j]; ++count; }
    (*valid)[i] = count > 0;
    (*values)[i] = count > 0 ? sum / count : 0.0;
  }
}

TEST(SmoothAlongContourTest, IsTheRunningMedianThenMeanOfItsDefinition) {
  uint32_t state = 12345;
  auto next = [&] { return (state = state * 1664525u + 1013904223u) >> 8; };
  for (const bool closed : {true, false}) {
    for (const int n : {1, 2, 3, 7, 40, 301}) {
      for (const int min_half : {0, 1, 4}) {
        std::vector<double> values(n);
        std::vector<bool> valid(n);
        for (int i = 0; i < n; ++i) {
          values[i] = static_cast<double>(next() % 50);  // repeated values: ties in the windows
          valid[i] = next() % 4 != 0;
        }
        if (n >= 40) std::fill(valid.begin() + 10, valid.begin() + 30, false);  // a gap wider than a window
        std::vector<double> got = values, want = values;
        std::vector<bool> got_valid = valid, want_valid = valid;
        SmoothAlongContour(closed, 0.06, min_half, &got, &got_valid);
        const int hw = std::min((n - 1) / 2, std::max(min_half, static_cast<int>(std::lround(0.06 * n))));
        SmoothByDefinition(closed, hw, &want, &want_valid);
        EXPECT_EQ(got_valid, want_valid) << "closed " << closed << " n " << n << " min_half " << min_half;
        EXPECT_EQ(got, want) << "closed " << closed << " n " << n << " min_half " << min_half;
      }
    }
  }
}

TEST(SmoothAlongContourTest, RemovesAnOutlierAndFillsAGap) {
  std::vector<double> values(60, 50.0);
  std::vector<bool> valid(60, true);
  values[20] = 500.0;  // a specular spike
  valid[40] = false;
  SmoothAlongContour(true, 0.06, 4, &values, &valid);
  for (int i = 0; i < 60; ++i) {
    EXPECT_TRUE(valid[i]) << i;
    EXPECT_DOUBLE_EQ(values[i], 50.0) << i;
  }
}

}  // namespace
}  // namespace haustra
