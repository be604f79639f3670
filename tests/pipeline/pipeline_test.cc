// Geometric stages (back-projection, brightness depth, flow, label registry, motion) on synthetic
// geometry with known truth, and the assembled pipelines on rendered phantom sequences.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/common/camera.h"
#include "core/common/geometry.h"
#include "core/pipeline/bam.h"
#include "core/pipeline/depth.h"
#include "core/pipeline/flow.h"
#include "core/pipeline/registry.h"
#include "core/pipeline/tracks.h"
#include "core/pipeline/reconstructor.h"
#include "core/eval/metrics.h"
#include "core/io/sequence.h"
#include "core/synth/phantom.h"
#include "core/synth/sequence_writer.h"
#include "core/synth/trajectory.h"

namespace haustra {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<Eigen::Vector2d> Circle(const Eigen::Vector2d& c, double r, double spacing_px = 2.0,
                                    double start_rad = 0.0, double span_rad = 2 * kPi) {
  std::vector<Eigen::Vector2d> pts;
  const int n = std::max(8, static_cast<int>(span_rad * r / spacing_px));
  for (int i = 0; i < n; ++i) {
    const double a = start_rad + span_rad * i / n;
    pts.emplace_back(c.x() + r * std::cos(a), c.y() + r * std::sin(a));
  }
  return pts;
}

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
  EXPECT_NEAR(rays.rays[1].norm(), 1.0, 1e-12);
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

TEST(EstimateDepthTest, NearLightInvertsInverseSquareWithGamma) {
  const Camera cam = EquidistantCamera(320, 320);
  LightCalibration light;
  light.known = true;
  light.c = 400.0;  // mm^2
  light.gamma = 2.2;
  const double d_true_mm = 30.0;
  const double intensity = light.c / (d_true_mm * d_true_mm);
  const double gray = 255.0 * std::pow(intensity, 1.0 / light.gamma);
  const cv::Mat img = FoldImage(320, 40, gray, 20, gray * 0.5, 8);
  const auto pts = Circle({160, 160}, 40);
  const ContourRays rays = BackProject(cam, pts);
  DepthOptions opt;
  const auto depth = EstimateDepth(img, cam.ValidMask(), pts, rays, {160, 160}, true, light, opt);
  ASSERT_TRUE(depth.ok()) << depth.status();
  ASSERT_EQ(depth->num_valid(), static_cast<int>(pts.size()));
  // Gray quantisation (0.5 / 255 in g -> gamma * 0.5 / g relative in I -> half of it in d).
  const double tol = d_true_mm * (0.5 * light.gamma * 0.5 / gray + 0.005);
  for (double d : depth->distance) EXPECT_NEAR(d, d_true_mm, tol);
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
  EXPECT_GE(t.w, 0.0);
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

// ---------------------------------------------------------------- ComputeFlow (Eq. 8-9)

cv::Mat Texture(int w, int h, uint32_t seed) {
  cv::Mat noise(h / 4, w / 4, CV_8UC1);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::Mat img;
  cv::resize(noise, img, {w, h}, 0, 0, cv::INTER_CUBIC);
  cv::GaussianBlur(img, img, {0, 0}, 1.5);
  return img;
}

cv::Mat Shift(const cv::Mat& img, double dx, double dy) {
  cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, dx, 0, 1, dy);
  cv::Mat out;
  cv::warpAffine(img, out, m, img.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  return out;
}

cv::Mat ConstantFlowField(cv::Size size, double dx, double dy) {
  return cv::Mat(size, CV_32FC2, cv::Scalar(dx, dy));
}

class FlowTest : public ::testing::TestWithParam<cv::Size> {};

TEST_P(FlowTest, RecoversASubpixelShift) {
  const cv::Size size = GetParam();
  const cv::Mat ref = Texture(size.width, size.height, 7);
  const int side = std::max(size.width, size.height);
  const double scale = static_cast<double>(side) / std::min(side, FlowOptions{}.max_side_px);
  const double dx = 3.4 * scale, dy = -2.3 * scale;
  const cv::Mat tgt = Shift(ref, dx, dy);
  const auto flow = ComputeFlow(ref, tgt, FlowOptions{});
  ASSERT_TRUE(flow.ok()) << flow.status();
  ASSERT_EQ(flow->size(), ref.size());
  ASSERT_EQ(flow->type(), CV_32FC2);
  // Interior, away from the borders that the shift uncovers. Error budget: 0.25 px at the
  // working resolution (FlowOptions::max_side_px), scaled back.
  const cv::Rect inner(size.width / 5, size.height / 5, size.width * 3 / 5, size.height * 3 / 5);
  const cv::Scalar mean = cv::mean((*flow)(inner));
  EXPECT_NEAR(mean[0], dx, 0.25 * scale);
  EXPECT_NEAR(mean[1], dy, 0.25 * scale);
  std::vector<cv::Mat> ch;
  cv::split((*flow)(inner), ch);
  cv::Mat err;
  cv::magnitude(ch[0] - dx, ch[1] - dy, err);
  cv::Mat sorted = err.reshape(1, 1).clone();
  cv::sort(sorted, sorted, cv::SORT_ASCENDING);
  EXPECT_LT(sorted.at<float>(0, sorted.cols * 9 / 10), 0.6 * scale);  // 90th percentile
}

INSTANTIATE_TEST_SUITE_P(Sizes, FlowTest, ::testing::Values(cv::Size(320, 320), cv::Size(960, 720)));

TEST(FlowTest, RejectsMismatchedImages) {
  cv::Mat a(32, 32, CV_8UC1), b(32, 40, CV_8UC1), c(32, 32, CV_8UC3);
  EXPECT_FALSE(ComputeFlow(a, b, {}).ok());
  EXPECT_FALSE(ComputeFlow(a, c, {}).ok());
  // An initial flow of another size or type.
  EXPECT_FALSE(ComputeFlow(a, a, {}, cv::Mat(16, 16, CV_32FC2, cv::Scalar(0, 0))).ok());
  EXPECT_FALSE(ComputeFlow(a, a, {}, cv::Mat(32, 32, CV_32FC1, cv::Scalar(0))).ok());
  FlowOptions bad;
  bad.dis_finest_scale = 9;
  EXPECT_FALSE(ComputeFlow(a, a, bad).ok());
}

TEST(FlowTest, AnInitialFlowNearTheTruthRecoversALargeShift) {
  // 40 px at 320 x 320: beyond what DIS's coarse-to-fine search finds from zero on a fine
  // texture; seeded with the flow of an earlier frame (36 px), it is recovered.
  const cv::Mat ref = Texture(320, 320, 11);
  const cv::Mat tgt = Shift(ref, 40.0, -28.0);
  FlowWorkspace workspace;
  const auto seeded = ComputeFlow(ref, tgt, FlowOptions{}, ConstantFlowField({320, 320}, 36.0, -25.0), &workspace);
  ASSERT_TRUE(seeded.ok()) << seeded.status();
  const cv::Rect inner(100, 100, 120, 120);
  const cv::Scalar mean = cv::mean((*seeded)(inner));
  EXPECT_NEAR(mean[0], 40.0, 0.5);
  EXPECT_NEAR(mean[1], -28.0, 0.5);
  // From zero it is not found (the initial flow is what recovers it).
  const auto unseeded = ComputeFlow(ref, tgt, FlowOptions{});
  ASSERT_TRUE(unseeded.ok());
  const cv::Scalar m0 = cv::mean((*unseeded)(inner));
  EXPECT_GT(std::hypot(m0[0] - 40.0, m0[1] + 28.0), 10.0);
}

TEST(FlowTest, ShadingNormalisationRemovesASmoothGain) {
  // The same texture under a smooth light falloff (x 0.3 .. x 1) and without: the normalised
  // images agree to a few gray levels, while the raw ones differ by up to 70 %.
  const cv::Mat tex = Texture(320, 320, 3);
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

// ---------------------------------------------------------------- Label registry

cv::Mat ConstantFlow(cv::Size size, double dx, double dy) {
  return cv::Mat(size, CV_32FC2, cv::Scalar(dx, dy));
}

TEST(RegistryTest, FlowCarriesLabelsOneToOneAndNewFoldsGetNewLabels) {
  LabelRegistry registry;
  const Eigen::Vector2d c(160, 160);
  const auto labels0 = registry.SetReference(0, {{-1, Circle(c, 30)}, {-1, Circle(c, 60)}, {-1, Circle(c, 100)}});
  EXPECT_THAT(labels0, ::testing::ElementsAre(0, 1, 2));
  // Target: camera moved: everything shifted by (6, -4) px; the inner ring is lost; a new fold
  // appears at radius 15. Contours are given in a different order.
  const Eigen::Vector2d c1 = c + Eigen::Vector2d(6, -4);
  const cv::Mat flow = ConstantFlow({320, 320}, 6, -4);
  const auto labels1 = registry.Assign(1, {Circle(c1, 100), Circle(c1, 15), Circle(c1, 60)}, flow, 320);
  EXPECT_THAT(labels1, ::testing::ElementsAre(2, 3, 1));
  // Without the flow, the shift (7 px) exceeds the 4 px threshold for the reference, but the
  // previous-frame match keeps the new fold's label 3 when it moves a little.
  const Eigen::Vector2d c2 = c1 + Eigen::Vector2d(1, 1);
  const auto labels2 = registry.Assign(2, {Circle(c2, 15.5)}, ConstantFlow({320, 320}, 7, -3), 320);
  EXPECT_THAT(labels2, ::testing::ElementsAre(3));
}

TEST(RegistryTest, PartialContourMatchesItsRing) {
  LabelRegistry registry;
  const Eigen::Vector2d c(160, 160);
  registry.SetReference(0, {{-1, Circle(c, 50)}, {-1, Circle(c, 80)}});
  // Half of the outer ring, slightly displaced (within tolerance), matches label 1.
  const auto labels = registry.Assign(1, {Circle(c + Eigen::Vector2d(2, 0), 80, 2.0, 0.2, kPi)}, cv::Mat(), 320);
  EXPECT_THAT(labels, ::testing::ElementsAre(1));
}

TEST(RegistryTest, TooFarIsNotAMatch) {
  LabelRegistry registry;
  const Eigen::Vector2d c(160, 160);
  registry.SetReference(0, {{-1, Circle(c, 50)}});
  // 12 px off with a zero flow: no match (threshold 4 px at 320 px), new label.
  const auto labels = registry.Assign(1, {Circle(c, 62)}, ConstantFlow({320, 320}, 0, 0), 320);
  EXPECT_THAT(labels, ::testing::ElementsAre(1));
}

// The distance and nearest vertex of DistanceToPolyline equal those of testing every segment in
// order (the first segment at the smallest distance wins), on rings, arcs with uneven spacing,
// repeated vertices and points near, on and far from the line.
TEST(RegistryTest, DistanceToPolylineEqualsTheSegmentBySegmentMinimum) {
  auto brute = [](const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& line, int* vertex) {
    double best = std::numeric_limits<double>::infinity();
    *vertex = -1;
    if (line.size() == 1) {
      best = (p - line[0]).norm();
      *vertex = 0;
    }
    for (size_t i = 0; i + 1 < line.size(); ++i) {
      const Eigen::Vector2d ab = line[i + 1] - line[i];
      const double len2 = ab.squaredNorm();
      const double t = len2 > 0 ? std::clamp((p - line[i]).dot(ab) / len2, 0.0, 1.0) : 0.0;
      const double d = (line[i] + t * ab - p).norm();
      if (d < best) {
        best = d;
        *vertex = static_cast<int>(t < 0.5 ? i : i + 1);
      }
    }
    return best;
  };
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    const int n = 1 + static_cast<int>(unit(rng) * 300);
    const Eigen::Vector2d centre(160 + 40 * unit(rng), 160 + 40 * unit(rng));
    const double radius = 5 + 100 * unit(rng), arc = 2 * M_PI * (0.2 + unit(rng));
    std::vector<Eigen::Vector2d> line;
    for (int i = 0; i < n; ++i) {
      const double a = arc * std::pow(static_cast<double>(i) / n, 0.5 + unit(rng));
      line.emplace_back(centre + radius * Eigen::Vector2d(std::cos(a), std::sin(a)));
      if (unit(rng) < 0.05) line.push_back(line.back());  // a repeated vertex
    }
    for (int k = 0; k < 50; ++k) {
      Eigen::Vector2d p(320 * unit(rng), 320 * unit(rng));
      if (k % 3 == 0) p = line[static_cast<size_t>(unit(rng) * line.size()) % line.size()];
      if (k % 3 == 1) p += Eigen::Vector2d(unit(rng) - 0.5, unit(rng) - 0.5);
      int expected_vertex = -2, vertex = -3;
      const double expected = brute(p, line, &expected_vertex);
      ASSERT_EQ(DistanceToPolyline(p, line, &vertex), expected) << "trial " << trial << " point " << k;
      ASSERT_EQ(vertex, expected_vertex) << "trial " << trial << " point " << k;
    }
  }
}

}  // namespace
}  // namespace haustra
