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
#include "core/pipeline/motion.h"
#include "core/pipeline/registry.h"
#include "core/pipeline/tracks.h"
#include "core/pipeline/reconstructor.h"
#include "core/eval/metrics.h"
#include "core/io/sequence_reader.h"
#include "core/synth/phantom.h"
#include "core/synth/render_sequence.h"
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

// ---------------------------------------------------------------- EstimateMotion (Eq. 10-12)

Points3d Ring(const Eigen::Vector3d& centre, double radius, int n, double wobble = 0.0) {
  Points3d pts;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * kPi * i / n;
    const double r = radius * (1.0 + wobble * std::sin(3 * a));
    pts.emplace_back(centre.x() + r * std::cos(a), centre.y() + r * std::sin(a), centre.z() + 2.0 * std::cos(2 * a));
  }
  return pts;
}

TEST(MotionTest, RecoversAKnownRigidMotionDespiteNoiseAndOutliers) {
  // Three folds ahead of the camera (mm), target camera moved 5 mm forward, 1 mm sideways, and
  // rotated 3 degrees about y and 1 about x.
  Points3d q;
  for (const auto& ring : {Ring({2, 1, 40}, 14, 120, 0.1), Ring({3, 0, 60}, 12, 120, 0.15), Ring({4, -1, 85}, 10, 120, 0.1)})
    q.insert(q.end(), ring.begin(), ring.end());
  const Eigen::Isometry3d ref_from_target =
      MakeIsometry(Eigen::Vector3d(1.0, 3.0, 0.0) * kPi / 180.0, Eigen::Vector3d(1.0, 0.0, 5.0));
  std::mt19937 noise_rng(3);
  std::normal_distribution<double> noise(0.0, 0.3);
  Points3d p;
  for (const auto& x : q) p.push_back(ref_from_target.inverse() * x + Eigen::Vector3d(noise(noise_rng), noise(noise_rng), noise(noise_rng)));
  // 20 % gross outliers (wrong correspondences).
  std::uniform_int_distribution<int> any(0, static_cast<int>(q.size()) - 1);
  for (size_t i = 0; i < p.size(); i += 5) p[i] = p[any(noise_rng)] + Eigen::Vector3d(0, 0, 8);
  std::mt19937 rng(1);
  const auto est = EstimateMotion(q, p, MotionOptions{}, rng);
  ASSERT_TRUE(est.ok()) << est.status();
  const Eigen::Isometry3d err = ref_from_target.inverse() * est->ref_from_target;
  EXPECT_LT(err.translation().norm(), 0.25);         // mm; 0.3 mm noise over 288 inliers
  EXPECT_LT(RotationAngleDeg(err.linear()), 0.25);   // deg
  EXPECT_NEAR(est->inliers, static_cast<int>(q.size() * 4 / 5), q.size() / 20);
  EXPECT_LT(est->rms_residual, 0.3 * std::sqrt(3.0) * 1.2);
  // Same seed, same result.
  std::mt19937 rng2(1);
  const auto again = EstimateMotion(q, p, MotionOptions{}, rng2);
  EXPECT_TRUE(again->ref_from_target.isApprox(est->ref_from_target));
}

TEST(MotionTest, TooFewPointsIsAnError) {
  std::mt19937 rng(1);
  Points3d q = Ring({0, 0, 50}, 10, 5);
  EXPECT_FALSE(EstimateMotion(q, q, MotionOptions{}, rng).ok());
  EXPECT_FALSE(EstimateMotion(q, Points3d(3), MotionOptions{}, rng).ok());
}

TEST(MotionTest, FlowGivesThePointCorrespondence) {
  // A ring and its image; target = same ring shifted 5 px in the image, reordered (starts elsewhere).
  const auto ref_px = Circle({160, 160}, 50);
  Points3d ref_3d;
  for (size_t i = 0; i < ref_px.size(); ++i) ref_3d.emplace_back(static_cast<double>(i), 0, 0);
  std::vector<Eigen::Vector2d> tgt_px;
  Points3d tgt_3d;
  const size_t n = ref_px.size();
  for (size_t k = 0; k < n; ++k) {
    const size_t i = (k + 17) % n;
    tgt_px.push_back(ref_px[i] + Eigen::Vector2d(5, 0));
    tgt_3d.emplace_back(static_cast<double>(i), 0, 0);
  }
  Points3d q, p;
  FoldCorrespondences(ref_px, ref_3d, std::vector<bool>(n, true), tgt_px, tgt_3d,
                      std::vector<bool>(n, true), ConstantFlow({320, 320}, 5, 0),
                      CorrespondenceOptions{.max_distance_px = 2.0, .flow_offset_px = 2.0, .lumen_px = {160, 160}}, &q, &p);
  ASSERT_EQ(q.size(), n);
  for (size_t i = 0; i < n; ++i) EXPECT_NEAR(q[i].x(), p[i].x(), 1e-9);
}

TEST(MotionTest, BestOmegaKeepsTheLeastResidual) {
  BestOmega best;
  MotionEstimate a, b, c;
  a.rms_residual = 2.0;
  b.rms_residual = 1.0;
  b.ref_from_target.translation() = Eigen::Vector3d(1, 2, 3);
  c.rms_residual = 1.5;
  EXPECT_TRUE(best.Offer(1, a));
  EXPECT_TRUE(best.Offer(2, b));
  EXPECT_FALSE(best.Offer(3, c));
  EXPECT_EQ(best.frame_index, 2);
  EXPECT_TRUE(best.ref_from_target.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
}


// Unit rays of points on a tube wall (radius 15 mm, 20-150 mm ahead, as in a colon) seen from
// the reference camera and from a target camera at ref_from_target, with angular noise (rad)
// and a fraction of gross outliers (wrong flow).
// Outliers: the target ray moved by (0.05, -0.04, 0) (one systematic mismatch), or with
// random_outliers by a random offset of 0.02-0.1 rad in a random direction (gross flow errors).
void TubeRays(const Eigen::Isometry3d& ref_from_target, double noise_rad, double outlier_fraction,
              Points3d* ref_rays, Points3d* target_rays, bool random_outliers = false) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> z(20.0, 150.0), az(0.0, 2 * kPi), u(0.0, 1.0), size(0.02, 0.1);
  std::normal_distribution<double> noise(0.0, noise_rad);
  auto jitter = [&](const Eigen::Vector3d& r) {
    return (r + Eigen::Vector3d(noise(rng), noise(rng), noise(rng))).normalized();
  };
  for (int i = 0; i < 400; ++i) {
    const double a = az(rng);
    const Eigen::Vector3d x(15.0 * std::cos(a), 15.0 * std::sin(a), z(rng));
    Eigen::Vector3d b = (ref_from_target.inverse() * x).normalized();
    if (u(rng) < outlier_fraction) {
      if (random_outliers) {
        const double d = az(rng), len = size(rng);
        b = (b + len * Eigen::Vector3d(std::cos(d), std::sin(d), 0.0)).normalized();
      } else {
        b = (b + Eigen::Vector3d(0.05, -0.04, 0.0)).normalized();
      }
    }
    ref_rays->push_back(jitter(x.normalized()));
    target_rays->push_back(jitter(b));
  }
}

TEST(EpipolarMotionTest, RecoversRotationAndTranslationDirectionFromNoisyRays) {
  // Xu et al.'s motion 3 over a few frames: (0.4, 0.8, 0) deg and 2 mm forward, 0.2 mm sideways.
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.4, 0.8, 0.0) * kPi / 180.0, Eigen::Vector3d(0.2, 0.0, 2.0));
  Points3d a, b;
  TubeRays(truth, 0.0005, 0.1, &a, &b);  // 0.06 px at f = 117 px; 10 % outliers
  EpipolarOptions refined;
  const auto est = EstimateEpipolarMotion(a, b, refined);
  ASSERT_TRUE(est.ok()) << est.status();
  const Eigen::Matrix3d r_err = truth.linear().transpose() * est->ref_from_target_unit.linear();
  EXPECT_LT(RotationAngleDeg(r_err), 0.03);  // 7.5 % of the 0.9 deg
  const double dir_err_deg = std::acos(std::clamp(
      est->ref_from_target_unit.translation().dot(truth.translation().normalized()), -1.0, 1.0)) * 180.0 / kPi;
  EXPECT_LT(dir_err_deg, 3.0);
  EXPECT_NEAR(est->ref_from_target_unit.translation().norm(), 1.0, 1e-9);
  EXPECT_GT(est->inliers, 300);
  EXPECT_LT(est->rms_error_rad, 0.002);
  // The refinement on the unit sphere is at least as good as the RANSAC model alone.
  EpipolarOptions ransac_only;
  ransac_only.refine_iterations = 0;
  const auto raw = EstimateEpipolarMotion(a, b, ransac_only);
  ASSERT_TRUE(raw.ok()) << raw.status();
  EXPECT_LE(RotationAngleDeg(r_err),
            RotationAngleDeg(truth.linear().transpose() * raw->ref_from_target_unit.linear()) + 1e-3);
}

TEST(EpipolarMotionTest, EpipolarErrorIsZeroOnTheTruthAndTooLittleParallaxIsAnError) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.0, 1.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 2.0));
  Points3d a, b;
  TubeRays(truth, 0.0, 0.0, &a, &b);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(EpipolarAngleError(a[i], b[i], truth), 0.0, 1e-9);
  // A pure rotation: no translation direction, no epipolar motion.
  Points3d c, d;
  TubeRays(MakeIsometry(Eigen::Vector3d(0.0, 1.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 1e-4)),
           0.0002, 0.0, &c, &d);
  EXPECT_FALSE(EstimateEpipolarMotion(c, d, EpipolarOptions{}).ok());
  // Refined from a start, the rays fit the rotation but give no direction: OutOfRange, so that
  // the pipeline does not retry with a RANSAC that would fail too, after 70-200 ms.
  const Eigen::Isometry3d start =
      MakeIsometry(Eigen::Vector3d(0.0, 1.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 1.0));
  const auto warm = RefineEpipolarFromStarts(c, d, {start}, EpipolarOptions{});
  ASSERT_FALSE(warm.ok());
  EXPECT_EQ(warm.status().code(), absl::StatusCode::kOutOfRange) << warm.status();
}


// A ring of radius r (mm) around the z axis at depth z, n points; open rings cover 3/4 of it.
RegisteredFold RingFold(int label, double z, double r, bool closed) {
  RegisteredFold f;
  f.label = label;
  f.closed = closed;
  const int n = 90;
  const double span = closed ? 2 * kPi : 1.5 * kPi;
  for (int i = 0; i < n; ++i) {
    const double a = span * i / n;
    f.points_world_mm.emplace_back(r * std::cos(a), r * std::sin(a), z);
  }
  return f;
}

TEST(EpipolarMotionTest, RefinementFromAPerturbedStartRecoversTheTruth) {
  // The start (e.g. the 3D-3D Omega) is 0.1 deg and 3 deg of translation direction off.
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.0, 2.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 5.0));
  Points3d a, b;
  TubeRays(truth, 0.0003, 0.0, &a, &b);  // no outliers: a least-squares refinement, not RANSAC
  const Eigen::Isometry3d start =
      MakeIsometry(Eigen::Vector3d(0.06, 2.06, -0.05) * kPi / 180.0, Eigen::Vector3d(0.26, 0.0, 5.0));
  EpipolarOptions options;
  options.refine_iterations = 10;
  options.refine_inlier_rad = 0.01;
  const Eigen::Isometry3d est = RefineEpipolarMotion(a, b, start, options);
  EXPECT_LT(RotationAngleDeg(truth.linear().transpose() * est.linear()), 0.02);  // reaches 0.007
  EXPECT_NEAR(est.translation().norm(), 1.0, 1e-9);
  EXPECT_GT(est.translation().dot(truth.translation().normalized()), std::cos(1.0 * kPi / 180.0));
}

// The epipolar error is the same for t and -t: a refinement started forwards on a backward
// motion ends at -t (the mirror minimum), and the cheirality check of RefineEpipolarFromStarts
// gives back the sign that puts the points in front of both cameras.
TEST(EpipolarMotionTest, BackwardMotionFromAForwardStartGetsTheTranslationSign) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(0.0, 0.3, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, -5.0));
  Points3d a, b;
  TubeRays(truth, 0.0003, 0.0, &a, &b);
  const Eigen::Isometry3d forward = MakeIsometry(Eigen::Vector3d::Zero(), Eigen::Vector3d(0.0, 0.0, 1.0));
  EpipolarOptions options;
  options.refine_iterations = 10;
  options.refine_inlier_rad = 0.01;
  const Eigen::Vector3d truth_dir = truth.translation().normalized();
  EXPECT_LT(RefineEpipolarMotion(a, b, forward, options).translation().dot(truth_dir), -0.99);  // mirrored
  const auto est = RefineEpipolarFromStarts(a, b, {forward}, options);
  ASSERT_TRUE(est.ok()) << est.status();
  EXPECT_GT(est->ref_from_target_unit.translation().dot(truth_dir), std::cos(1.0 * kPi / 180.0));
  EXPECT_LT(RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()), 0.02);
}

TEST(EpipolarMotionTest, CauchyRefinementFromStartsPicksTheBestStartAndResistsOutliers) {
  const Eigen::Isometry3d truth =
      MakeIsometry(Eigen::Vector3d(1.0, 2.0, 0.0) * kPi / 180.0, Eigen::Vector3d(0.0, 0.0, 5.0));
  Points3d a, b;
  TubeRays(truth, 0.0003, 0.2, &a, &b, /*random_outliers=*/true);  // 20 % gross outliers
  EpipolarOptions options;
  options.cauchy_rounds = 2;
  options.refine_iterations = 5;
  // A close start (the previous frame's motion) and a poor one (1 deg and 20 deg off): the close
  // one wins, and the outliers are not among the inliers.
  const Eigen::Isometry3d close =
      MakeIsometry(Eigen::Vector3d(1.1, 1.9, 0.05) * kPi / 180.0, Eigen::Vector3d(0.3, 0.0, 5.0));
  const Eigen::Isometry3d poor =
      MakeIsometry(Eigen::Vector3d(0.0, 2.5, 0.8) * kPi / 180.0, Eigen::Vector3d(1.8, 0.0, 5.0));
  const auto est = RefineEpipolarFromStarts(a, b, {poor, close}, options);
  ASSERT_TRUE(est.ok()) << est.status();
  // As good as the RANSAC on the same rays (0.049 deg here; this reaches 0.051), at a few LM
  // runs' cost.
  const auto ransac = EstimateEpipolarMotion(a, b, options);
  ASSERT_TRUE(ransac.ok()) << ransac.status();
  EXPECT_LT(RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()),
            RotationAngleDeg(truth.linear().transpose() * ransac->ref_from_target_unit.linear()) + 0.01);
  EXPECT_GT(est->ref_from_target_unit.translation().dot(truth.translation().normalized()),
            std::cos(2.0 * kPi / 180.0));
  EXPECT_GT(est->inliers, 280);  // of the ~320 true correspondences
  EXPECT_LT(est->inliers, 340);  // the ~80 outliers (0.02-0.1 rad off) are mostly not inliers
  // The hard-threshold refinement from the poor start alone stays far from the truth: only a
  // few rays are within 0.23 deg of it.
  EpipolarOptions hard;
  hard.refine_iterations = 5;
  const Eigen::Isometry3d from_poor = RefineEpipolarMotion(a, b, poor, hard);
  EXPECT_GT(RotationAngleDeg(truth.linear().transpose() * from_poor.linear()),
            RotationAngleDeg(truth.linear().transpose() * est->ref_from_target_unit.linear()));
  // No start, or ones that are not poses: an error, not a motion.
  EXPECT_FALSE(RefineEpipolarFromStarts(a, b, {}, options).ok());
  Eigen::Isometry3d no_direction = Eigen::Isometry3d::Identity();
  no_direction.translation().setZero();
  EXPECT_FALSE(RefineEpipolarFromStarts(a, b, {no_direction}, options).ok());
  EpipolarOptions bad = options;
  bad.start_inlier_factor = 0.5;
  EXPECT_FALSE(RefineEpipolarFromStarts(a, b, {close}, bad).ok());
}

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
  BamOptions bam;
  bam.tracks.window_fraction = 0.0;
  EXPECT_FALSE(bam.Validate().ok());
}

// A ring of radius 20 mm at 80 mm seen from the origin by 10 frames whose brightness depth
// errs around the ring (x (1 + 0.12 sin(2 az + phase)), a slant error that differs per frame,
// plus noise), each point kept on its ray.
std::vector<FoldObservation> RingObservationsWithDepthError() {
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.02);
  std::vector<FoldObservation> out;
  for (int k = 0; k < 10; ++k) {
    FoldObservation o;
    o.frame_index = k;
    o.closed = true;
    for (int i = 0; i < 180; ++i) {
      const double az = 2 * kPi * i / 180;
      const Eigen::Vector3d p(20.0 * std::cos(az), 20.0 * std::sin(az), 80.0);
      o.points_world_mm.push_back(p * (1.0 + 0.12 * std::sin(2 * az + 0.3 * k) + noise(rng)));
    }
    out.push_back(std::move(o));
  }
  return out;
}

TEST(FuseFoldTest, PlanarRingsTakeTheRaysOfTheRidgeAndTheDepthOfItsPlane) {
  const auto observations = RingObservationsWithDepthError();
  const double truth_mm = 2 * kPi * 20.0;
  FusionOptions planar;
  ASSERT_TRUE(planar.planar_rings);  // the default
  const RegisteredFold a = FuseFold(3, observations, planar);
  ASSERT_TRUE(a.closed);
  EXPECT_EQ(a.label, 3);
  EXPECT_EQ(a.observations, 10);
  // On the plane z = const, at the true rays: the true circumference (the plane's depth is the
  // median, here within ~1 % of 80 mm).
  for (const auto& p : a.points_world_mm) EXPECT_NEAR(p.z(), 80.0, 1.5);
  EXPECT_NEAR(a.circumference_mm, truth_mm, 0.02 * truth_mm);
  // The same observations without: the depth error around the ring makes it wavy and long.
  FusionOptions as_observed;
  as_observed.planar_rings = false;
  const RegisteredFold b = FuseFold(3, observations, as_observed);
  EXPECT_GT(b.circumference_mm, 1.05 * truth_mm);
}

TEST(DropDoubledRingsTest, KeepsOneRingPerFoldAndFoldsThatStandApart) {
  // Folds 25 mm apart at a 17 mm radius (1.5 radii), and a second, open edge 5 mm in front of
  // the second fold (0.3 radii): one fold seen twice.
  std::vector<RegisteredFold> folds = {RingFold(1, 35, 17, true), RingFold(2, 60, 17, true),
                                       RingFold(3, 55, 17.5, false), RingFold(4, 85, 17, true)};
  const auto kept = DropDoubledRings(folds, {0.05, 0.05, 0.02, 0.05}, 0.4);
  ASSERT_EQ(kept.size(), 3u);
  EXPECT_EQ(kept[0].label, 1);
  EXPECT_EQ(kept[1].label, 2);  // the closed ring wins over the open one
  EXPECT_EQ(kept[2].label, 4);
  // Among closed rings the one whose observations agree best (least residual) stays.
  const auto closed = DropDoubledRings({RingFold(5, 60, 17, true), RingFold(6, 57, 17, true)}, {0.08, 0.03}, 0.4);
  ASSERT_EQ(closed.size(), 1u);
  EXPECT_EQ(closed[0].label, 6);
  // 0 disables the test.
  EXPECT_EQ(DropDoubledRings(folds, {}, 0.0).size(), folds.size());
}


// ---------------------------------------------------------------- Reconstructor API

Camera PhantomCamera() { return *synth::DefaultCamera(320, 320); }

TEST(ReconstructorTest, KnowsItsPipelinesAndRejectsOthers) {
  EXPECT_THAT(PipelineNames(), ::testing::UnorderedElementsAre("bam", "single-frame"));
  for (const auto& name : PipelineNames()) {
    auto rec = MakeReconstructor(name, PhantomCamera(), LightCalibration{}, PipelineOptions{});
    ASSERT_TRUE(rec.ok()) << name << ": " << rec.status();
    EXPECT_EQ((*rec)->pipeline_name(), name);
  }
  auto bad = MakeReconstructor("sfm", PhantomCamera(), LightCalibration{}, PipelineOptions{});
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  PipelineOptions wrong_depth;
  wrong_depth.depth_model = "shading";
  EXPECT_EQ(MakeReconstructor("bam", PhantomCamera(), {}, wrong_depth).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ReconstructorTest, BadFramesGiveAStatusAndTheSessionGoesOn) {
  for (const auto& name : PipelineNames()) {
    auto rec = *MakeReconstructor(name, PhantomCamera(), LightCalibration{}, PipelineOptions{});
    // Wrong size or type: an error, not a result.
    EXPECT_EQ(rec->ProcessFrame({cv::Mat(100, 100, CV_8UC1, cv::Scalar(80)), 0, 0.0}).status().code(),
              absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(rec->ProcessFrame({cv::Mat(320, 320, CV_16UC1, cv::Scalar(80)), 0, 0.0}).status().code(),
              absl::StatusCode::kInvalidArgument);
    // Black, saturated and featureless frames: a result that says so.
    int64_t index = 0;
    for (const cv::Scalar& value : {cv::Scalar(0), cv::Scalar(255), cv::Scalar(90)}) {
      auto r = rec->ProcessFrame({cv::Mat(320, 320, CV_8UC1, value), index, index * 0.2});
      ASSERT_TRUE(r.ok()) << r.status();
      EXPECT_TRUE(r->status == FrameStatus::kBadImage || r->status == FrameStatus::kNoLumen) << FrameStatusName(r->status);
      EXPECT_FALSE(r->has_pose);
      EXPECT_TRUE(r->contours.empty());
      ++index;
    }
    // Noise without structure.
    cv::Mat noise(320, 320, CV_8UC3);
    cv::randu(noise, 0, 255);
    auto r = rec->ProcessFrame({noise, index++, 1.0});
    ASSERT_TRUE(r.ok());
    EXPECT_NE(r->status, FrameStatus::kOk);
    // Out of order.
    EXPECT_EQ(rec->ProcessFrame({noise, 0, 0.0}).status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_TRUE(rec->Model().trajectory.empty());
  }
}

// ---------------------------------------------------------------- Pipelines on the phantom

// The phantom (default options) along a trajectory, seen by PhantomCamera(), noise on and
// JPEG 85: the frames (frame seeds frame_seed_base + i), the trajectory and the true fold rings.
struct RenderedPhantom {
  std::vector<cv::Mat> frames;
  synth::Trajectory trajectory;
  io::FoldSet folds;
};
absl::StatusOr<RenderedPhantom> RenderPhantom(const synth::TrajectoryOptions& to, int frame_seed_base) {
  synth::PhantomOptions po;
  po.parallel = true;
  auto phantom = synth::Phantom::Create(po);
  if (!phantom.ok()) return phantom.status();
  auto traj = synth::MakeTrajectory(to, phantom->centreline());
  if (!traj.ok()) return traj.status();
  const auto rays = synth::CameraRays::Create(PhantomCamera());
  if (!rays.ok()) return rays.status();
  RenderedPhantom out;
  for (size_t i = 0; i < traj->world_from_cam.size(); ++i) {
    auto f = phantom->Render(*rays, traj->world_from_cam[i], frame_seed_base + static_cast<int>(i));
    if (!f.ok()) return f.status();
    out.frames.push_back(synth::JpegRoundTrip(f->image, 85));
  }
  out.trajectory = *std::move(traj);
  out.folds = phantom->FoldRings(360);
  return out;
}

// A small version of the evaluation suite (tests/eval_suite.sh): 320 x 320, Xu et al.'s motion 1
// (5 mm forward, 2 deg yaw) over 20 frames, noise and JPEG on, scored by core/eval with the
// scale fitted on fold 0#. The bounds sit just above what the pipeline reaches today (each
// commented), so that a real regression (lost registration, broken depth, lost folds) fails.
class PhantomSessionTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    synth::TrajectoryOptions to;
    to.motion = "1";
    to.num_frames = 20;
    auto phantom = RenderPhantom(to, 1000);
    ASSERT_TRUE(phantom.ok()) << phantom.status();
    seq_ = new io::Sequence();
    seq_->camera = PhantomCamera();
    seq_->info.name = "phantom-m1-320";
    seq_->gt_poses.emplace();
    frames_ = new std::vector<cv::Mat>(std::move(phantom->frames));
    for (int i = 0; i < to.num_frames; ++i) {
      seq_->frames.push_back({i, phantom->trajectory.timestamps_s[i], ""});
      seq_->gt_poses->push_back({phantom->trajectory.timestamps_s[i], phantom->trajectory.world_from_cam[i]});
    }
    seq_->gt_folds = std::move(phantom->folds);
  }
  static void TearDownTestSuite() {
    delete seq_;
    delete frames_;
  }
  static eval::EvalReport Run(const std::string& pipeline, const std::string& depth_model,
                              const BamOptions* bam = nullptr) {
    PipelineOptions options;
    options.depth_model = depth_model;
    auto rec = bam != nullptr ? *MakeBamReconstructor(seq_->camera, LightCalibration{}, *bam)
                              : *MakeReconstructor(pipeline, seq_->camera, LightCalibration{}, options);
    for (size_t i = 0; i < frames_->size(); ++i) {
      auto r = rec->ProcessFrame({(*frames_)[i], static_cast<int64_t>(i), seq_->frames[i].timestamp_s});
      EXPECT_TRUE(r.ok()) << r.status();
    }
    const ReconstructionModel model = rec->Model();
    eval::Reconstruction out;
    out.metric_scale = model.metric_scale;
    for (const auto& p : model.trajectory) out.trajectory.push_back({p.timestamp_s, p.world_from_frame});
    out.folds.scale = "relative";
    for (const auto& f : model.folds) {
      io::Fold fold;
      fold.id = f.label;
      fold.points_world_mm = f.points_world_mm;
      fold.closed = f.closed;
      out.folds.folds.push_back(fold);
    }
    auto report = eval::Evaluate(*seq_, out);
    EXPECT_TRUE(report.ok()) << report.status();
    if (report.ok()) {
      // The figures the bounds below are set against.
      std::printf("%s %s: matched %d scored %d depth %.1f %% circ %.1f %% trans %.3f mm rot %.3f deg\n",
                  pipeline.c_str(), depth_model.c_str(), report->folds.matched, report->folds.scored_depth,
                  report->folds.depth_error_pct_mean, report->folds.circumference_error_pct_mean,
                  report->motion.translation_error_mm, report->motion.rotation_error_deg);
    }
    return report.ok() ? *report : eval::EvalReport{};
  }
  static io::Sequence* seq_;
  static std::vector<cv::Mat>* frames_;
};
io::Sequence* PhantomSessionTest::seq_ = nullptr;
std::vector<cv::Mat>* PhantomSessionTest::frames_ = nullptr;

TEST_F(PhantomSessionTest, BamRegistersEveryFrameAndMeasuresFoldsAndMotion) {
  const eval::EvalReport report = Run("bam", "near_light");
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  // The near folds are found (the far ones crowd within the matching angle near the lumen).
  EXPECT_GE(report.folds.matched, 4);
  EXPECT_GE(report.folds.scored_depth, 3);
  EXPECT_LT(report.folds.depth_error_pct_mean, 10.0);            // reaches 8.4
  EXPECT_LT(report.folds.circumference_error_pct_mean, 7.0);     // reaches 4.9 (18.3 with
                                                                 // the rings as observed)
  // Motion over the 20 frames; absolute bounds.
  ASSERT_TRUE(report.motion.available);
  // Epipolar motion (the default): reaches 0.096 mm / 0.074 deg (the translation's length from
  // the matched contour rays, 0.27 mm from the flow rays: the test below; 12-frame pose
  // smoothing, 0.18 mm / 0.110 deg with 8). With the contour points and the whole grid in the
  // fit it reaches 0.15 / 0.061 (the test below): on this short, small motion (0.8 deg) the
  // fewer rays are noisier, while over the eval suite's 50 frames and on other phantoms leaving
  // out the rim and the ridges lowers the rotation error (BamOptions::epipolar_from_contours).
  // The 3D-3D Omega alone reached 0.71 mm / 0.49 deg.
  EXPECT_LT(report.motion.translation_error_mm, 0.13);
  EXPECT_LT(report.motion.rotation_error_deg, 0.09);
  EXPECT_GT(report.motion.t_est_mm.z(), 1.0);  // forward
}

// The translation's length triangulated on the flow rays (BamOptions::
// scale_from_matched_contours = false): DIS's short flow at the rim, where the near fold lies,
// shortens it; the same rotation.
TEST_F(PhantomSessionTest, BamTranslationLengthFromTheFlowRaysIsShorter) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  options.scale_from_matched_contours = false;
  const eval::EvalReport report = Run("bam", "near_light", &options);
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  ASSERT_TRUE(report.motion.available);
  EXPECT_GT(report.motion.translation_error_mm, 0.2);   // reaches 0.27 (0.096 matched)
  EXPECT_LT(report.motion.t_est_mm.norm(), report.motion.t_gt_mm.norm());  // too short
  EXPECT_LT(report.motion.rotation_error_deg, 0.09);    // reaches 0.074, as with the default
}

// A session's results depend on its own frames only, not on what other sessions ran before on
// the same thread (the server's workers interleave sessions): OpenCV's DIS keeps state from call
// to call, so each session owns its flow instances (FlowWorkspace).
TEST_F(PhantomSessionTest, BamResultsDoNotDependOnOtherSessions) {
  PipelineOptions options;
  auto alone = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, options);
  auto a = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, options);
  auto b = *MakeReconstructor("bam", seq_->camera, LightCalibration{}, options);
  const int n = 8;
  for (int i = 0; i < n; ++i) ASSERT_TRUE(alone->ProcessFrame({(*frames_)[i], i, i * 0.2}).ok());
  for (int i = 0; i < n; ++i) {
    // b sees the frames in reverse: other images and other flows between a's calls.
    ASSERT_TRUE(b->ProcessFrame({(*frames_)[frames_->size() - 1 - i], i, i * 0.2}).ok());
    ASSERT_TRUE(a->ProcessFrame({(*frames_)[i], i, i * 0.2}).ok());
  }
  const auto ta = a->Model().trajectory, tb = alone->Model().trajectory;
  ASSERT_EQ(ta.size(), tb.size());
  for (size_t i = 0; i < ta.size(); ++i)
    EXPECT_TRUE(ta[i].world_from_frame.matrix() == tb[i].world_from_frame.matrix()) << "frame " << i;
}

TEST_F(PhantomSessionTest, BamWithCornerEpipolarPointsRegistersEveryFrame) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  options.epipolar_corners = 300;
  options.epipolar_grid_fraction = 0.03;
  options.epipolar_from_contours = true;  // as measured in bam.h
  const eval::EvalReport report = Run("bam", "near_light", &options);
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  ASSERT_TRUE(report.motion.available);
  EXPECT_LT(report.motion.translation_error_mm, 0.18);  // reaches 0.146
  EXPECT_LT(report.motion.rotation_error_deg, 0.065);   // reaches 0.054
  options.epipolar_corners = -1;
  EXPECT_FALSE(MakeBamReconstructor(seq_->camera, LightCalibration{}, options).ok());
}

// The epipolar fit as before the rim and the ridges were left out (BamOptions::
// epipolar_grid_max_off_axis_deg, epipolar_from_contours): still registers every frame.
TEST_F(PhantomSessionTest, BamWithContourPointsAndTheWholeGridRegistersEveryFrame) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  options.epipolar_from_contours = true;
  options.epipolar_grid_max_off_axis_deg = 180.0;
  const eval::EvalReport report = Run("bam", "near_light", &options);
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  ASSERT_TRUE(report.motion.available);
  EXPECT_LT(report.motion.translation_error_mm, 0.18);  // reaches 0.150
  EXPECT_LT(report.motion.rotation_error_deg, 0.075);   // reaches 0.061
  options.epipolar_grid_max_off_axis_deg = 0.0;
  EXPECT_FALSE(MakeBamReconstructor(seq_->camera, LightCalibration{}, options).ok());
}

// Grid rays only within 5 deg of the axis and no contour points: too few rays for the epipolar
// motion, so every frame falls back to the 3D-3D Omega (the option reaches the fit).
TEST_F(PhantomSessionTest, BamFallsBackTo3d3dWhenTooFewEpipolarRays) {
  BamOptions options = *BamOptionsFrom(PipelineOptions{});
  options.epipolar_grid_max_off_axis_deg = 5.0;
  options.epipolar_from_contours = false;
  auto rec = MakeBamReconstructor(seq_->camera, LightCalibration{}, options);
  ASSERT_TRUE(rec.ok()) << rec.status();
  int registered = 0;
  for (int i = 0; i < 6; ++i) {
    auto r = (*rec)->ProcessFrame({(*frames_)[i], i, seq_->frames[i].timestamp_s});
    ASSERT_TRUE(r.ok()) << r.status();
    if (i == 0 || r->status != FrameStatus::kOk) continue;
    ++registered;
    EXPECT_NE(r->message.find("3D-3D motion"), std::string::npos) << r->message;
  }
  EXPECT_EQ(registered, 5);
}

// A fast forward motion (24 mm in 30 frames, 3x the suite's speed): the flow from a reference
// left far behind loses the epipolar motion. With BamOptions::new_reference_when_tracking_lost
// the frame where it is lost becomes the next reference, and no frame falls back to the 3D-3D
// Omega after the epipolar motion has worked; without it the later frames do.
TEST(PhantomLongTest, LostEpipolarMotionStartsANewReference) {
  synth::TrajectoryOptions to;
  to.motion = "custom";
  to.num_frames = 30;
  to.translation_mm = Eigen::Vector3d(0.0, 0.0, 24.0);
  to.rotation_deg = Eigen::Vector3d(0.0, 2.0, 0.0);
  auto phantom = RenderPhantom(to, 2000);
  ASSERT_TRUE(phantom.ok()) << phantom.status();
  const Camera camera = PhantomCamera();
  const std::vector<cv::Mat>& frames = phantom->frames;
  const synth::Trajectory& traj = phantom->trajectory;
  auto run = [&](bool switch_when_lost, int* fallbacks, int* switches) {
    BamOptions options = *BamOptionsFrom(PipelineOptions{});
    options.new_reference_when_tracking_lost = switch_when_lost;
    auto rec = MakeBamReconstructor(camera, LightCalibration{}, options);
    ASSERT_TRUE(rec.ok()) << rec.status();
    bool tracked = false;
    *fallbacks = *switches = 0;
    for (int i = 0; i < to.num_frames; ++i) {
      auto r = (*rec)->ProcessFrame({frames[i], i, traj.timestamps_s[i]});
      ASSERT_TRUE(r.ok()) << r.status();
      EXPECT_TRUE(r->has_pose) << "frame " << i << ": " << r->message;
      if (r->message.find("epipolar motion") != std::string::npos && r->message.find("3D-3D") == std::string::npos) tracked = true;
      if (r->message.find("new reference") != std::string::npos) ++*switches;
      if (tracked && r->message.find("3D-3D motion (epipolar") != std::string::npos) ++*fallbacks;
    }
  };
  int fallbacks = 0, switches = 0;
  run(true, &fallbacks, &switches);
  EXPECT_EQ(fallbacks, 0);
  EXPECT_GE(switches, 1);  // reaches 2 (frames 14 and 27)
  run(false, &fallbacks, &switches);
  EXPECT_GE(fallbacks, 5);
}

// SimCol3D (another renderer, a pinhole camera; ../shared/data/real/simcol3d-10, with true
// poses): the first target's lumen start (BamOptions::epipolar_lumen_start) keeps the motion out
// of the rotation-for-translation valley its 3D-3D start led into.
TEST(SharedData, BamOnSimCol3dFollowsTheTrueRotation) {
  const std::string dir = std::string(HAUSTRA_SHARED_DATA_DIR) + "/real/simcol3d-10";
  if (!std::filesystem::exists(dir + "/camera.yaml")) GTEST_SKIP() << "shared data not found at " << dir;
  auto seq = io::ReadSequence(dir);
  ASSERT_TRUE(seq.ok()) << seq.status();
  auto run = [&](int lumen_start) {
    BamOptions options = *BamOptionsFrom(PipelineOptions{});
    options.epipolar_lumen_start = lumen_start;
    auto rec = MakeBamReconstructor(seq->camera, LightCalibration{}, options);
    EXPECT_TRUE(rec.ok()) << rec.status();
    for (size_t i = 0; i < seq->frames.size(); ++i) {
      auto image = io::ReadFrame(*seq, static_cast<int>(i));
      EXPECT_TRUE(image.ok()) << image.status();
      auto r = (*rec)->ProcessFrame({*image, static_cast<int64_t>(i), seq->frames[i].timestamp_s});
      EXPECT_TRUE(r.ok()) << r.status();
    }
    eval::Reconstruction out;
    for (const auto& p : (*rec)->Model().trajectory) out.trajectory.push_back({p.timestamp_s, p.world_from_frame});
    auto report = eval::Evaluate(*seq, out);
    EXPECT_TRUE(report.ok()) << report.status();
    std::printf("simcol3d-10, lumen start %d: %d frames, rotation error %.3f deg, translation %.1f %%\n", lumen_start,
                report->trajectory.frames_reconstructed, report->motion.rotation_error_deg,
                report->motion.translation_error_pct.value_or(-1.0));
    return *report;
  };
  const eval::EvalReport report = run(BamOptions().epipolar_lumen_start);
  EXPECT_GE(report.trajectory.frames_reconstructed, 9);
  ASSERT_TRUE(report.motion.available);
  EXPECT_LT(report.motion.rotation_error_deg, 1.0);      // reaches 0.80 (1.02 deg true)
  ASSERT_TRUE(report.motion.translation_error_pct.has_value());
  EXPECT_LT(*report.motion.translation_error_pct, 6.0);  // reaches 4.1
  // Without the lumen start the first target's start leads astray (2.28 deg, 12.9 %).
  EXPECT_GT(run(0).motion.rotation_error_deg, 1.5);
}

TEST_F(PhantomSessionTest, SingleFrameModelIsTheReferenceFrame) {
  const eval::EvalReport report = Run("single-frame", "near_light");
  EXPECT_EQ(report.trajectory.frames_reconstructed, 1);
  EXPECT_GE(report.folds.matched, 3);
  EXPECT_GE(report.folds.scored_depth, 2);
  EXPECT_LT(report.folds.depth_error_pct_mean, 13.0);  // reaches 11.3
}

TEST_F(PhantomSessionTest, PaperDepthModelRuns) {
  const eval::EvalReport report = Run("bam", "paper");
  EXPECT_EQ(report.trajectory.frames_reconstructed, 20);
  EXPECT_GE(report.folds.matched, 5);
  EXPECT_LT(report.folds.depth_error_pct_mean, 30.0);          // reaches 26.4
  EXPECT_LT(report.folds.circumference_error_pct_mean, 6.0);   // reaches 4.1 (11.9 as observed)
  ASSERT_TRUE(report.motion.available);
  // The rotation is the flow's (no depth in it); the translation's length comes from the depth.
  // The 3D-3D Omega reached 0.10: over these 20 frames the paper model's depth errs by 25 %.
  EXPECT_LT(report.motion.translation_error_mm, 0.18);  // reaches 0.146 (0.41 with the length
                                                        // from the flow rays and 8-frame
                                                        // smoothing)
  EXPECT_LT(report.motion.rotation_error_deg, 0.09);   // reaches 0.074 (0.33 with the 3D-3D Omega)
}

}  // namespace
}  // namespace haustra
